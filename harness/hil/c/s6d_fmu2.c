/* The FMI 2.0 side of s6d_fmu.h: fmi2Instantiate … fmi2FreeInstance through dlsym. */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2FunctionTypes.h"
#include "s6d_fmu.h"

enum { SET_REAL, GET_REAL, SET_INT, SET_BOOL, SET_STR, SETUP, ENTER, EXIT_, DO_STEP, GET_ST, SET_ST, FREE_ST, TERM, FREE };
static const char *const names[] = {"fmi2SetReal",          "fmi2GetReal",        "fmi2SetInteger",
                                    "fmi2SetBoolean",       "fmi2SetString",      "fmi2SetupExperiment",
                                    "fmi2EnterInitializationMode", "fmi2ExitInitializationMode",
                                    "fmi2DoStep",           "fmi2GetFMUstate",    "fmi2SetFMUstate",
                                    "fmi2FreeFMUstate",     "fmi2Terminate",      "fmi2FreeInstance"};

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)name;
    (void)status;
    char text[S6D_LOG_LEN];
    va_list ap;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message ? message : "", ap);
    va_end(ap);
    s6d_fmu_log((s6d_fmu *)env, category, text);
}

static int ok(s6d_fmu *f, fmi2Status st, const char *call) {
    if (st == fmi2OK || st == fmi2Warning) return 0;
    snprintf(f->err, sizeof f->err, "%s returned status %d", call, (int)st);
    return -1;
}

#define FN(T, i) ((T *)f->fn[i])

static int set_real(s6d_fmu *f, const unsigned *vr, size_t nvr, const double *v, size_t nv) {
    (void)nv;
    return ok(f, FN(fmi2SetRealTYPE, SET_REAL)(f->inst, vr, nvr, v), "fmi2SetReal");
}

static int get_real(s6d_fmu *f, const unsigned *vr, size_t nvr, double *v, size_t nv) {
    (void)nv;
    return ok(f, FN(fmi2GetRealTYPE, GET_REAL)(f->inst, vr, nvr, v), "fmi2GetReal");
}

static int set_param(s6d_fmu *f, char type, unsigned vr, const char *text) {
    const fmi2ValueReference r[1] = {vr};
    if (type == 'r') {
        fmi2Real x = strtod(text, NULL);
        return ok(f, FN(fmi2SetRealTYPE, SET_REAL)(f->inst, r, 1, &x), "fmi2SetReal");
    }
    if (type == 'i' || type == 'b') {
        fmi2Integer x = (fmi2Integer)strtol(text, NULL, 10);
        if (type == 'i') return ok(f, FN(fmi2SetIntegerTYPE, SET_INT)(f->inst, r, 1, &x), "fmi2SetInteger");
        fmi2Boolean b = x ? fmi2True : fmi2False;
        return ok(f, FN(fmi2SetBooleanTYPE, SET_BOOL)(f->inst, r, 1, &b), "fmi2SetBoolean");
    }
    fmi2String s = text;
    return ok(f, FN(fmi2SetStringTYPE, SET_STR)(f->inst, r, 1, &s), "fmi2SetString");
}

static int init(s6d_fmu *f, int stop_defined, double stop_s) {
    if (ok(f, FN(fmi2SetupExperimentTYPE, SETUP)(f->inst, fmi2False, 0.0, 0.0, stop_defined ? fmi2True : fmi2False,
                                                 stop_s),
           "fmi2SetupExperiment"))
        return -1;
    if (ok(f, FN(fmi2EnterInitializationModeTYPE, ENTER)(f->inst), "fmi2EnterInitializationMode")) return -1;
    return ok(f, FN(fmi2ExitInitializationModeTYPE, EXIT_)(f->inst), "fmi2ExitInitializationMode");
}

static int do_step(s6d_fmu *f, double t_s, double h_s) {
    return ok(f, FN(fmi2DoStepTYPE, DO_STEP)(f->inst, t_s, h_s, fmi2True), "fmi2DoStep");
}

static int save(s6d_fmu *f) {
    fmi2FMUstate s = NULL;
    if (ok(f, FN(fmi2GetFMUstateTYPE, GET_ST)(f->inst, &s), "fmi2GetFMUstate")) return -1;
    f->state = s;
    return 0;
}

static int restore(s6d_fmu *f) {
    fmi2FMUstate s = f->state;
    int r = ok(f, FN(fmi2SetFMUstateTYPE, SET_ST)(f->inst, s), "fmi2SetFMUstate");
    FN(fmi2FreeFMUstateTYPE, FREE_ST)(f->inst, &s);
    f->state = NULL;
    return r;
}

static void terminate(s6d_fmu *f) { FN(fmi2TerminateTYPE, TERM)(f->inst); }

static void release(s6d_fmu *f) {
    if (f->inst) FN(fmi2FreeInstanceTYPE, FREE)(f->inst);
    f->inst = NULL;
}

static const s6d_fmu_ops ops2 = {set_real, get_real, set_param, init, do_step, save, restore, terminate, release};

static fmi2CallbackFunctions callbacks;

int s6d_fmu2_open(s6d_fmu *f, const char *model_identifier, const char *token, const char *resources) {
    for (int i = 0; i <= FREE; i++)
        if (!(f->fn[i] = s6d_fmu_sym(f, names[i]))) return -1;
    fmi2InstantiateTYPE *inst = (fmi2InstantiateTYPE *)s6d_fmu_sym(f, "fmi2Instantiate");
    if (!inst) return -1;
    callbacks.logger = logger;
    callbacks.allocateMemory = calloc;
    callbacks.freeMemory = free;
    callbacks.componentEnvironment = f;
    f->inst = inst(model_identifier, fmi2CoSimulation, token, resources, &callbacks, fmi2False, fmi2False);
    if (!f->inst) {
        snprintf(f->err, sizeof f->err, "fmi2Instantiate returned NULL%s%s", f->log_n ? ": " : "",
                 f->log_n ? f->log[(f->log_n - 1) % S6D_LOG_LINES] : "");
        return -1;
    }
    f->ops = &ops2;
    return 0;
}
