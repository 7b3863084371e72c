/* The FMI 3.0 side of s6d_fmu.h: fmi3InstantiateCoSimulation … fmi3FreeInstance through dlsym. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"
#include "s6d_fmu.h"

enum { SET_F64, GET_F64, SET_I32, SET_BOOL, SET_STR, ENTER, EXIT_, DO_STEP, GET_ST, SET_ST, FREE_ST, TERM, FREE };
static const char *const names[] = {"fmi3SetFloat64",   "fmi3GetFloat64",   "fmi3SetInt32",
                                    "fmi3SetBoolean",   "fmi3SetString",    "fmi3EnterInitializationMode",
                                    "fmi3ExitInitializationMode", "fmi3DoStep", "fmi3GetFMUState",
                                    "fmi3SetFMUState",  "fmi3FreeFMUState", "fmi3Terminate",
                                    "fmi3FreeInstance"};

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message) {
    (void)status;
    s6d_fmu_log((s6d_fmu *)env, category, message);
}

static int ok(s6d_fmu *f, fmi3Status st, const char *call) {
    if (st == fmi3OK || st == fmi3Warning) return 0;
    snprintf(f->err, sizeof f->err, "%s returned status %d", call, (int)st);
    return -1;
}

#define FN(T, i) ((T *)f->fn[i])

static int set_real(s6d_fmu *f, const unsigned *vr, size_t nvr, const double *v, size_t nv) {
    return ok(f, FN(fmi3SetFloat64TYPE, SET_F64)(f->inst, vr, nvr, v, nv), "fmi3SetFloat64");
}

static int get_real(s6d_fmu *f, const unsigned *vr, size_t nvr, double *v, size_t nv) {
    return ok(f, FN(fmi3GetFloat64TYPE, GET_F64)(f->inst, vr, nvr, v, nv), "fmi3GetFloat64");
}

static int set_param(s6d_fmu *f, char type, unsigned vr, const char *text) {
    const fmi3ValueReference r[1] = {vr};
    if (type == 'r') {
        fmi3Float64 x = strtod(text, NULL);
        return ok(f, FN(fmi3SetFloat64TYPE, SET_F64)(f->inst, r, 1, &x, 1), "fmi3SetFloat64");
    }
    if (type == 'i') {
        fmi3Int32 x = (fmi3Int32)strtol(text, NULL, 10);
        return ok(f, FN(fmi3SetInt32TYPE, SET_I32)(f->inst, r, 1, &x, 1), "fmi3SetInt32");
    }
    if (type == 'b') {
        fmi3Boolean b = strtol(text, NULL, 10) != 0;
        return ok(f, FN(fmi3SetBooleanTYPE, SET_BOOL)(f->inst, r, 1, &b, 1), "fmi3SetBoolean");
    }
    fmi3String s = text;
    return ok(f, FN(fmi3SetStringTYPE, SET_STR)(f->inst, r, 1, &s, 1), "fmi3SetString");
}

static int init(s6d_fmu *f, int stop_defined, double stop_s) {
    if (ok(f, FN(fmi3EnterInitializationModeTYPE, ENTER)(f->inst, fmi3False, 0.0, 0.0, stop_defined != 0, stop_s),
           "fmi3EnterInitializationMode"))
        return -1;
    return ok(f, FN(fmi3ExitInitializationModeTYPE, EXIT_)(f->inst), "fmi3ExitInitializationMode");
}

static int do_step(s6d_fmu *f, double t_s, double h_s) {
    fmi3Boolean event = fmi3False, terminate = fmi3False, early = fmi3False;
    fmi3Float64 last = t_s;
    if (ok(f, FN(fmi3DoStepTYPE, DO_STEP)(f->inst, t_s, h_s, fmi3True, &event, &terminate, &early, &last),
           "fmi3DoStep"))
        return -1;
    if (terminate) {
        snprintf(f->err, sizeof f->err, "fmi3DoStep at t = %.9g s asked to terminate the simulation", t_s);
        return -1;
    }
    return 0;
}

static int save(s6d_fmu *f) {
    fmi3FMUState s = NULL;
    if (ok(f, FN(fmi3GetFMUStateTYPE, GET_ST)(f->inst, &s), "fmi3GetFMUState")) return -1;
    f->state = s;
    return 0;
}

static int restore(s6d_fmu *f) {
    fmi3FMUState s = f->state;
    int r = ok(f, FN(fmi3SetFMUStateTYPE, SET_ST)(f->inst, s), "fmi3SetFMUState");
    FN(fmi3FreeFMUStateTYPE, FREE_ST)(f->inst, &s);
    f->state = NULL;
    return r;
}

static void terminate(s6d_fmu *f) { FN(fmi3TerminateTYPE, TERM)(f->inst); }

static void release(s6d_fmu *f) {
    if (f->inst) FN(fmi3FreeInstanceTYPE, FREE)(f->inst);
    f->inst = NULL;
}

static const s6d_fmu_ops ops3 = {set_real, get_real, set_param, init, do_step, save, restore, terminate, release};

int s6d_fmu3_open(s6d_fmu *f, const char *model_identifier, const char *token, const char *resources) {
    for (int i = 0; i <= FREE; i++)
        if (!(f->fn[i] = s6d_fmu_sym(f, names[i]))) return -1;
    fmi3InstantiateCoSimulationTYPE *inst =
        (fmi3InstantiateCoSimulationTYPE *)s6d_fmu_sym(f, "fmi3InstantiateCoSimulation");
    if (!inst) return -1;
    f->inst = inst(model_identifier, token, resources, fmi3False, fmi3False, fmi3False, fmi3False, NULL, 0, f,
                   logger, NULL);
    if (!f->inst) {
        snprintf(f->err, sizeof f->err, "fmi3InstantiateCoSimulation returned NULL%s%s", f->log_n ? ": " : "",
                 f->log_n ? f->log[(f->log_n - 1) % S6D_LOG_LINES] : "");
        return -1;
    }
    f->ops = &ops3;
    return 0;
}
