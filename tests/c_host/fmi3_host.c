/*
 * fmi3_host.c - a small FMI 3.0 co-simulation host (C, dlopen) for one FMU with array variables.
 *
 * Usage:  fmi3_host [-s K] [-i VR=VALUE]... DIR MODEL H IN_VR:N OUT_VR:N [OUT_VR:N ...] < INPUTS
 *
 *   DIR     the unpacked FMU; its instantiationToken is read from DIR/modelDescription.xml,
 *           the binary is DIR/binaries/x86_64-linux/MODEL.so, the resource path DIR/resources/
 *   H       the communication step (s)
 *   IN_VR:N the Float64 input (N >= 1 values) set before each step
 *   OUT_VR:N the Float64 outputs read after each step
 *   -i VR=VALUE  an Int32 parameter set in Instantiated (any number)
 *   -s K    after the run: the FMU state saved before step K (serialised into bytes) is
 *           deserialised into a second, fresh instance, which steps K … end again
 *
 * INPUTS holds one line per step with N values. The host instantiates (eventModeUsed and
 * earlyReturnAllowed false), sets the parameters, enters and exits initialisation (start 0,
 * no stop time), then for step k: fmi3SetFloat64(IN, N values), fmi3DoStep(k·H, H) — whose
 * output arguments must say no event, no termination, no early return and
 * lastSuccessfulTime = k·H + H — and fmi3GetFloat64 of the outputs, printed as
 *
 *     <k> <value> <value> ...          (%.17g; the rerun of -s prints "R <k> ...")
 *
 * then fmi3Terminate, fmi3Reset, fmi3FreeInstance and dlclose. Exit status: 0 on success,
 * 1 if an FMI call failed or a step's output arguments were wrong, 2 on usage errors. The
 * FMU's log goes to stderr as "[<status>] <category>: <message>".
 *
 * Build: gcc -std=c99 -O2 -Wall -Wextra -I<dir with fmi3Functions.h> fmi3_host.c -o fmi3_host -ldl
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

#define MAX_OUT 64
#define MAX_VALUES 1024
#define MAX_PARAMS 32

typedef struct {
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3TerminateTYPE *terminate;
    fmi3ResetTYPE *reset;
    fmi3SetInt32TYPE *set_int32;
    fmi3SetFloat64TYPE *set_float64;
    fmi3GetFloat64TYPE *get_float64;
    fmi3DoStepTYPE *do_step;
    fmi3GetFMUStateTYPE *get_state;
    fmi3SetFMUStateTYPE *set_state;
    fmi3FreeFMUStateTYPE *free_state;
    fmi3SerializedFMUStateSizeTYPE *state_size;
    fmi3SerializeFMUStateTYPE *serialize;
    fmi3DeserializeFMUStateTYPE *deserialize;
} Api;

typedef struct {
    char dir[PATH_MAX], model[256], token[256], resources[PATH_MAX + 16];
    double h;
    fmi3ValueReference in_vr, out_vr[MAX_OUT];
    size_t n_in, n_out_vars, n_out;
    fmi3ValueReference param_vr[MAX_PARAMS];
    fmi3Int32 param_value[MAX_PARAMS];
    size_t nparams;
    long save_at; /* -1: no state round trip */
    double *inputs;
    long nsteps;
} Run;

static const char *status_name(fmi3Status s)
{
    static const char *names[] = {"OK", "WARNING", "DISCARD", "ERROR", "FATAL"};
    return (s >= fmi3OK && s <= fmi3Fatal) ? names[s] : "?";
}

static void log_message(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%s] %s: %s\n", status_name(status), category ? category : "", message ? message : "");
}

static int check(fmi3Status st, const char *call)
{
    if (st > fmi3Warning) {
        fprintf(stderr, "fmi3_host: %s returned %s\n", call, status_name(st));
        return -1;
    }
    return 0;
}

/* The instantiationToken="…" attribute of DIR/modelDescription.xml. */
static int read_token(Run *r)
{
    char path[PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/modelDescription.xml", r->dir);
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        fprintf(stderr, "fmi3_host: cannot open %s\n", path);
        return -1;
    }
    static char xml[1 << 20];
    size_t n = fread(xml, 1, sizeof xml - 1, f);
    fclose(f);
    xml[n] = '\0';
    const char *key = "instantiationToken=\"", *at = strstr(xml, key), *end;
    if (at == NULL || (end = strchr(at + strlen(key), '"')) == NULL || (size_t)(end - at) >= sizeof r->token) {
        fprintf(stderr, "fmi3_host: no instantiationToken in %s\n", path);
        return -1;
    }
    at += strlen(key);
    memcpy(r->token, at, (size_t)(end - at));
    r->token[end - at] = '\0';
    return 0;
}

static int parse_ref(const char *text, fmi3ValueReference *vr, size_t *n)
{
    unsigned a;
    size_t b;
    if (sscanf(text, "%u:%zu", &a, &b) != 2) {
        fprintf(stderr, "fmi3_host: '%s' is not VR:N\n", text);
        return -1;
    }
    *vr = a;
    *n = b;
    return 0;
}

static int read_inputs(Run *r)
{
    size_t cap = 1024, count = 0;
    r->inputs = malloc(cap * sizeof *r->inputs);
    double x;
    while (r->inputs != NULL && scanf("%lf", &x) == 1) {
        if (count == cap) {
            double *grown = realloc(r->inputs, 2 * cap * sizeof *r->inputs);
            if (grown == NULL) {
                break;
            }
            r->inputs = grown;
            cap *= 2;
        }
        r->inputs[count++] = x;
    }
    if (r->inputs == NULL || r->n_in == 0 || count % r->n_in != 0) {
        fprintf(stderr, "fmi3_host: the inputs are not rows of %zu values\n", r->n_in);
        return -1;
    }
    r->nsteps = (long)(count / r->n_in);
    return 0;
}

static int parse_args(int argc, char **argv, Run *r)
{
    int i = 1;
    r->save_at = -1;
    for (; i < argc && argv[i][0] == '-'; ++i) {
        unsigned vr;
        int value;
        if (strcmp(argv[i], "-s") == 0 && i + 1 < argc) {
            r->save_at = atol(argv[++i]);
        } else if (strcmp(argv[i], "-i") == 0 && i + 1 < argc && r->nparams < MAX_PARAMS &&
                   sscanf(argv[++i], "%u=%d", &vr, &value) == 2) {
            r->param_vr[r->nparams] = vr;
            r->param_value[r->nparams++] = value;
        } else {
            return -1;
        }
    }
    if (argc - i < 5) {
        return -1;
    }
    snprintf(r->dir, sizeof r->dir, "%s", argv[i]);
    snprintf(r->model, sizeof r->model, "%s", argv[i + 1]);
    snprintf(r->resources, sizeof r->resources, "%s/resources/", r->dir);
    r->h = atof(argv[i + 2]);
    if (parse_ref(argv[i + 3], &r->in_vr, &r->n_in) != 0) {
        return -1;
    }
    for (int k = i + 4; k < argc && r->n_out_vars < MAX_OUT; ++k) {
        size_t n;
        if (parse_ref(argv[k], &r->out_vr[r->n_out_vars++], &n) != 0) {
            return -1;
        }
        r->n_out += n;
    }
    return (r->n_out > MAX_VALUES || r->n_in > MAX_VALUES) ? -1 : read_token(r);
}

#define LOAD(field, name)                                                                                          \
    if ((api->field = (void *)dlsym(lib, name)) == NULL) {                                                         \
        fprintf(stderr, "fmi3_host: %s is missing\n", name);                                                       \
        return -1;                                                                                                 \
    }

static int load_api(void *lib, Api *api)
{
    LOAD(instantiate, "fmi3InstantiateCoSimulation")
    LOAD(free_instance, "fmi3FreeInstance")
    LOAD(enter_init, "fmi3EnterInitializationMode")
    LOAD(exit_init, "fmi3ExitInitializationMode")
    LOAD(terminate, "fmi3Terminate")
    LOAD(reset, "fmi3Reset")
    LOAD(set_int32, "fmi3SetInt32")
    LOAD(set_float64, "fmi3SetFloat64")
    LOAD(get_float64, "fmi3GetFloat64")
    LOAD(do_step, "fmi3DoStep")
    LOAD(get_state, "fmi3GetFMUState")
    LOAD(set_state, "fmi3SetFMUState")
    LOAD(free_state, "fmi3FreeFMUState")
    LOAD(state_size, "fmi3SerializedFMUStateSize")
    LOAD(serialize, "fmi3SerializeFMUState")
    LOAD(deserialize, "fmi3DeserializeFMUState")
    return 0;
}

/* A new instance in Step Mode (NULL on failure). */
static fmi3Instance start(const Api *api, const Run *r, const char *name)
{
    fmi3Instance inst = api->instantiate(name, r->token, r->resources, fmi3False, fmi3False, fmi3False, fmi3False, NULL,
                                         0, NULL, log_message, NULL);
    if (inst == NULL) {
        fprintf(stderr, "fmi3_host: fmi3InstantiateCoSimulation failed\n");
        return NULL;
    }
    for (size_t i = 0; i < r->nparams; ++i) {
        if (check(api->set_int32(inst, &r->param_vr[i], 1, &r->param_value[i], 1), "fmi3SetInt32") != 0) {
            api->free_instance(inst);
            return NULL;
        }
    }
    if (check(api->enter_init(inst, fmi3False, 0.0, 0.0, fmi3False, 0.0), "fmi3EnterInitializationMode") != 0 ||
        check(api->exit_init(inst), "fmi3ExitInitializationMode") != 0) {
        api->free_instance(inst);
        return NULL;
    }
    return inst;
}

/* Step k: set the inputs, step, check the output arguments, print the outputs. */
static int step(const Api *api, const Run *r, fmi3Instance inst, long k, const char *tag)
{
    const double t = (double)k * r->h;
    fmi3Boolean event = fmi3True, terminate = fmi3True, early = fmi3True;
    fmi3Float64 reached = -1.0, out[MAX_VALUES];
    if (r->n_in > 0 &&
        check(api->set_float64(inst, &r->in_vr, 1, r->inputs + (size_t)k * r->n_in, r->n_in), "fmi3SetFloat64") != 0) {
        return -1;
    }
    if (check(api->do_step(inst, t, r->h, fmi3True, &event, &terminate, &early, &reached), "fmi3DoStep") != 0) {
        return -1;
    }
    if (event || terminate || early || reached != t + r->h) {
        fprintf(stderr, "fmi3_host: step %ld: eventHandlingNeeded %d, terminateSimulation %d, earlyReturn %d, "
                "lastSuccessfulTime %.17g (want %.17g)\n", k, event, terminate, early, reached, t + r->h);
        return -1;
    }
    if (check(api->get_float64(inst, r->out_vr, r->n_out_vars, out, r->n_out), "fmi3GetFloat64") != 0) {
        return -1;
    }
    printf("%s%ld", tag, k);
    for (size_t i = 0; i < r->n_out; ++i) {
        printf(" %.17g", out[i]);
    }
    printf("\n");
    return 0;
}

/* The FMU state before step k as bytes (malloc'd; NULL on failure). */
static fmi3Byte *save_state(const Api *api, fmi3Instance inst, size_t *size)
{
    fmi3FMUState s = NULL;
    fmi3Byte *bytes = NULL;
    if (check(api->get_state(inst, &s), "fmi3GetFMUState") == 0 &&
        check(api->state_size(inst, s, size), "fmi3SerializedFMUStateSize") == 0 && (bytes = malloc(*size)) != NULL &&
        check(api->serialize(inst, s, bytes, *size), "fmi3SerializeFMUState") != 0) {
        free(bytes);
        bytes = NULL;
    }
    api->free_state(inst, &s);
    return bytes;
}

/* A fresh instance from the saved bytes, stepping k … end again. */
static int rerun(const Api *api, const Run *r, const fmi3Byte *bytes, size_t size)
{
    fmi3Instance inst = start(api, r, "rerun");
    fmi3FMUState s = NULL;
    int rc = inst == NULL ? -1 : 0;
    if (rc == 0 && (check(api->deserialize(inst, bytes, size, &s), "fmi3DeserializeFMUState") != 0 ||
                    check(api->set_state(inst, s), "fmi3SetFMUState") != 0)) {
        rc = -1;
    }
    for (long k = r->save_at; rc == 0 && k < r->nsteps; ++k) {
        rc = step(api, r, inst, k, "R ");
    }
    if (inst != NULL) {
        api->free_state(inst, &s);
        if (rc == 0) {
            rc = check(api->terminate(inst), "fmi3Terminate");
        }
        api->free_instance(inst);
    }
    return rc;
}

static int run(const Api *api, const Run *r)
{
    fmi3Instance inst = start(api, r, "run");
    fmi3Byte *bytes = NULL;
    size_t size = 0;
    int rc = inst == NULL ? -1 : 0;
    for (long k = 0; rc == 0 && k < r->nsteps; ++k) {
        if (k == r->save_at && (bytes = save_state(api, inst, &size)) == NULL) {
            rc = -1;
        }
        rc = rc == 0 ? step(api, r, inst, k, "") : rc;
    }
    if (inst != NULL) {
        if (rc == 0) {
            rc = check(api->terminate(inst), "fmi3Terminate") || check(api->reset(inst), "fmi3Reset") ? -1 : 0;
        }
        api->free_instance(inst);
    }
    if (rc == 0 && bytes != NULL) {
        rc = rerun(api, r, bytes, size);
    }
    free(bytes);
    return rc;
}

int main(int argc, char **argv)
{
    static Run r;
    if (parse_args(argc, argv, &r) != 0) {
        fprintf(stderr, "usage: fmi3_host [-s K] [-i VR=VALUE]... DIR MODEL H IN_VR:N OUT_VR:N... < INPUTS\n");
        return 2;
    }
    if (read_inputs(&r) != 0) {
        free(r.inputs);
        return 2;
    }
    char so[PATH_MAX + 300];
    snprintf(so, sizeof so, "%s/binaries/x86_64-linux/%s.so", r.dir, r.model);
    void *lib = dlopen(so, RTLD_NOW | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "fmi3_host: %s\n", dlerror());
        free(r.inputs);
        return 1;
    }
    Api api;
    int rc = load_api(lib, &api) == 0 ? run(&api, &r) : -1;
    dlclose(lib);
    free(r.inputs);
    return rc == 0 ? 0 : 1;
}
