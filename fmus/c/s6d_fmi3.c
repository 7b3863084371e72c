/* FMI 3.0 co-simulation glue: entry points, state machine, instantiation token, logging,
 * FMU state and array variables, over the same model hooks as the FMI 2.0 glue (s6d_model.h).
 *
 * Shaped like s6d_fmi2.c (and Reference-FMUs' src/fmi3Functions.c): every entry point begins
 * with one guard (G3_BEGIN) that checks the instance and that the call is allowed in its
 * current state — FMI 3.0 §2.3 (common states) and §4.2 (co-simulation), with
 * docs/interfaces.md §1's error state: after fmi3Error the getters, the FMU-state calls
 * fmi3Get/Set/FreeFMUState and (de)serialisation — for debugging and recovery —
 * fmi3SetDebugLogging, fmi3Reset and fmi3FreeInstance are accepted; stepping, setting
 * values and fmi3Terminate are not. A call the state forbids returns fmi3Error with a log
 * line naming the call and the state, and the instance enters the error state. This file
 * is the layer of entry points over s6d_glue.c (the instance, state machine, logging,
 * argument checks and FMU state, shared with the FMI 2.0 glue) and the variable map below.
 *
 * The states: Instantiated, Initialization Mode, Step Mode, Terminated, error, fatal. There
 * is no Event Mode (hasEventMode is false: fmi3InstantiateCoSimulation refuses
 * eventModeUsed), no Intermediate Update Mode (providesIntermediateUpdate is false: it
 * refuses requiredIntermediateVariables; fmi3DoStep never returns early), no
 * Configuration Mode (no structural parameters) and no clocks.
 *
 * Variables: the map header (s6d_fmi3_map.h, <Model>_fmi3_map.h, included before this file)
 * gives each FMI 3.0 value reference its FMI 2.0 ones, so an array V[6] is V_1 … V_6 for the
 * hooks; nValues must equal the sum of the sizes of the variables named. A set is handed to
 * the hooks in one call (up to G3_CHUNK values), which check every value before storing any.
 *
 * Compile with S6D_FMU_GUID defined (the model description's instantiationToken, compiled in
 * by the build through s6d_fmu_guid.h): fmi3InstantiateCoSimulation refuses another token
 * and resources whose fmu_guid.txt names another FMU.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "s6d_fmi3_map.h"
#include "s6d_glue.h"
#include "s6d_model.h"
#include "s6d_state.h"

#ifndef S6D_FMU_GUID
#error "S6D_FMU_GUID must be defined: the build compiles the model description's instantiationToken in"
#endif
#ifndef S6D_FMI3_NVARS
#error "the FMU's <Model>_fmi3_map.h must be included before s6d_fmi3.c"
#endif

/* Values handed to a set hook in one call (no allocation per call). */
#define G3_CHUNK 64

/* The glue's statuses are the FMI status codes (s6d_glue.h). */
typedef char g3_status_codes_agree[((int)fmi3OK == S6D_MODEL_OK && (int)fmi3Warning == S6D_MODEL_WARNING &&
                                    (int)fmi3Discard == S6D_MODEL_DISCARD && (int)fmi3Error == S6D_MODEL_ERROR &&
                                    (int)fmi3Fatal == S6D_MODEL_FATAL) ? 1 : -1];

/* The states in which each call is allowed (FMI 3.0 §2.3, §4.2; no step failed). */
#define G3_ALIVE (S6D_GLUE_INSTANTIATED | S6D_GLUE_INIT_MODE | S6D_GLUE_STEP_MODE | S6D_GLUE_TERMINATED)
#define G3_MASK_SetDebugLogging (G3_ALIVE | S6D_GLUE_ERROR_STATE)
#define G3_MASK_EnterInitializationMode S6D_GLUE_INSTANTIATED
#define G3_MASK_ExitInitializationMode S6D_GLUE_INIT_MODE
#define G3_MASK_Terminate S6D_GLUE_STEP_MODE
#define G3_MASK_Reset (G3_ALIVE | S6D_GLUE_ERROR_STATE)
/* in Instantiated: the start values (FMI 3.0 §2.3, Instantiated); after an error: for debugging */
#define G3_MASK_Get (G3_ALIVE | S6D_GLUE_ERROR_STATE)
#define G3_MASK_Set (S6D_GLUE_INSTANTIATED | S6D_GLUE_INIT_MODE | S6D_GLUE_STEP_MODE)
#define G3_MASK_Dependencies G3_ALIVE
#define G3_MASK_Derivatives (S6D_GLUE_INIT_MODE | S6D_GLUE_STEP_MODE | S6D_GLUE_TERMINATED)
#define G3_MASK_OutputDerivatives (S6D_GLUE_STEP_MODE | S6D_GLUE_TERMINATED)
#define G3_MASK_GetFMUState (G3_ALIVE | S6D_GLUE_ERROR_STATE)
#define G3_MASK_SetFMUState (G3_ALIVE | S6D_GLUE_ERROR_STATE)
#define G3_MASK_FreeFMUState (G3_ALIVE | S6D_GLUE_ERROR_STATE)
#define G3_MASK_SerializeFMUState (G3_ALIVE | S6D_GLUE_ERROR_STATE)
#define G3_MASK_DeserializeFMUState (G3_ALIVE | S6D_GLUE_ERROR_STATE)
#define G3_MASK_DoStep S6D_GLUE_STEP_MODE
#define G3_MASK_Never 0

/* The host's logger (may be NULL: then nothing is logged). */
typedef struct {
    fmi3LogMessageCallback log_message;
    fmi3InstanceEnvironment env;
} g3_logger;

/* An instance: the shared core, and the logger it calls. */
typedef struct {
    s6d_glue_core core;
    g3_logger logger;
} G3Instance;

/* FMI 3.0's logMessage reads #<vr># as a variable reference: every '#' is doubled (s6d_glue_raw_log). */
static void g3_emit(const void *ctx, const char *instance, int status, const char *category, const char *message)
{
    const g3_logger *lg = ctx;
    (void)instance;
    if (lg->log_message != NULL) {
        lg->log_message(lg->env, (fmi3Status)status, category, message);
    }
}

static const s6d_glue_fmi G3 = {0x53364733u /* "S6G3" */, "FMI 3.0",
                                "the getters, the FMU-state calls, fmi3SetDebugLogging, fmi3Reset or fmi3FreeInstance", '#', 0, g3_emit};

#define G3_BEGIN_WHY(call, mask, why) S6D_GLUE_BEGIN(g, &G3, instance, call, mask, why, fmi3Error)
#define G3_BEGIN(call, mask) G3_BEGIN_WHY(call, mask, NULL)
#define G3_NEED(cond, call, what) S6D_GLUE_NEED(g, cond, call, what)

/* A call this FMU never accepts (its model description declares none of what it needs). */
#define G3_NEVER(call, why)                                                                                        \
    G3_BEGIN_WHY(call, G3_MASK_Never, why)                                                                         \
    return fmi3Error;

/* Before an instance: log through the host's logger. */
static void g3_raw_log(fmi3LogMessageCallback log_message, fmi3InstanceEnvironment env, const char *msg)
{
    g3_logger lg = {log_message, env};
    s6d_glue_raw_log(&G3, &lg, "", fmi3Error, "logStatusError", msg);
}

/* --- instantiation -------------------------------------------------------------------- */

static const char *g3_check_instantiate(fmi3String token, fmi3String resourcePath, fmi3Boolean eventModeUsed,
                                        size_t nRequiredIntermediateVariables)
{
    (void)resourcePath; /* NULL or empty: the model has no resources folder (s6d_model.h) */
    if (token == NULL || strcmp(token, S6D_FMU_GUID) != 0) {
        return "the instantiationToken is not this binary's";
    }
    if (eventModeUsed) {
        return "eventModeUsed is true, but this FMU has no Event Mode (hasEventMode is false)";
    }
    if (nRequiredIntermediateVariables > 0) {
        return "requiredIntermediateVariables is not empty, but this FMU has no intermediate update "
               "(providesIntermediateUpdate is false)";
    }
    return NULL;
}

/* A new instance in state Instantiated, or NULL after logging why. */
static G3Instance *g3_new_instance(const char *name, const char *resourcePath, int visible, int loggingOn,
                                   fmi3InstanceEnvironment env, fmi3LogMessageCallback log_message)
{
    s6d_mem_host mem = {NULL, NULL}; /* FMI 3.0 has no memory callbacks */
    s6d_mem_use(&mem);
    char *resources;
    G3Instance *g = s6d_mem_calloc(1, sizeof *g);
    if (g == NULL || s6d_glue_resource_location(resourcePath, 0, &resources) != 0) {
        s6d_mem_free(g);
        g3_raw_log(log_message, env, "fmi3InstantiateCoSimulation: out of memory");
        return NULL;
    }
    g->logger = (g3_logger){log_message, env};
    if (s6d_glue_open(&g->core, &G3, &g->logger, &mem, "fmi3InstantiateCoSimulation", name, resources, S6D_FMU_GUID,
                      visible, loggingOn) != 0) {
        s6d_mem_free(g);
        return NULL;
    }
    return g;
}

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                         fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate)
{
    /* earlyReturnAllowed only permits an early return, which this FMU never makes. */
    (void)earlyReturnAllowed, (void)requiredIntermediateVariables, (void)intermediateUpdate;
    const char *bad = g3_check_instantiate(instantiationToken, resourcePath, eventModeUsed,
                                           nRequiredIntermediateVariables);
    if (bad != NULL) {
        char msg[768];
        snprintf(msg, sizeof msg, "fmi3InstantiateCoSimulation: %s (instantiationToken given %s, this binary %s)",
                 bad, instantiationToken ? instantiationToken : "(null)", S6D_FMU_GUID);
        g3_raw_log(logMessage, instanceEnvironment, msg);
        return NULL;
    }
    return g3_new_instance(instanceName ? instanceName : "", resourcePath, visible ? 1 : 0, loggingOn ? 1 : 0,
                           instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    g3_raw_log(logMessage, instanceEnvironment, "fmi3InstantiateModelExchange: this FMU supports co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(fmi3String instanceName, fmi3String instantiationToken,
                                               fmi3String resourcePath, fmi3Boolean visible, fmi3Boolean loggingOn,
                                               fmi3InstanceEnvironment instanceEnvironment,
                                               fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
                                               fmi3LockPreemptionCallback lockPreemption,
                                               fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)instanceName, (void)instantiationToken, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    g3_raw_log(logMessage, instanceEnvironment, "fmi3InstantiateScheduledExecution: this FMU supports co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance)
{
    s6d_glue_core *g = s6d_glue_core_of(instance, &G3);
    if (g != NULL) {
        s6d_mem_use(&g->mem);
        s6d_glue_close(g);
        s6d_mem_free(g); /* the G3Instance: its core is its first member */
    }
}

/* --- version, logging ----------------------------------------------------------------- */

const char *fmi3GetVersion(void)
{
    return fmi3Version;
}

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[])
{
    G3_BEGIN("fmi3SetDebugLogging", G3_MASK_SetDebugLogging)
    return s6d_glue_set_logging(g, "fmi3SetDebugLogging", loggingOn, nCategories, categories);
}

/* --- initialisation, termination, reset ----------------------------------------------- */

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined, fmi3Float64 tolerance,
                                       fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)
{
    G3_BEGIN("fmi3EnterInitializationMode", G3_MASK_EnterInitializationMode)
    fmi3Status st = s6d_glue_setup(g, "fmi3EnterInitializationMode", toleranceDefined, tolerance, startTime,
                                   stopTimeDefined, stopTime);
    if (st <= fmi3Warning) {
        fmi3Status st2 = s6d_glue_finish(g, s6d_model_enter_init(g->model));
        st = st2 > st ? st2 : st;
    }
    if (st <= fmi3Warning) {
        g->time = startTime;
        g->stop_defined = stopTimeDefined ? 1 : 0;
        g->stop_time = stopTime;
        g->mode = S6D_GLUE_INIT_MODE;
    }
    return st;
}

/* Co-simulation without Event Mode: initialisation ends in Step Mode (FMI 3.0 §2.3). */
fmi3Status fmi3ExitInitializationMode(fmi3Instance instance)
{
    G3_BEGIN("fmi3ExitInitializationMode", G3_MASK_ExitInitializationMode)
    return s6d_glue_move(g, s6d_model_exit_init(g->model), S6D_GLUE_STEP_MODE);
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance)
{
    G3_NEVER("fmi3EnterEventMode", "this FMU has no Event Mode (hasEventMode is false)")
}

fmi3Status fmi3Terminate(fmi3Instance instance)
{
    G3_BEGIN("fmi3Terminate", G3_MASK_Terminate)
    return s6d_glue_move(g, s6d_model_terminate(g->model), S6D_GLUE_TERMINATED);
}

fmi3Status fmi3Reset(fmi3Instance instance)
{
    G3_BEGIN("fmi3Reset", G3_MASK_Reset)
    return s6d_glue_reset(g);
}

/* --- values: checks --------------------------------------------------------------------- */

/* The FMI 3.0 types: ours (s6d_fmi3_type), then those no variable of ours has. */
enum { G3_FLOAT32 = 5, G3_INT8, G3_UINT8, G3_INT16, G3_UINT16, G3_UINT32, G3_INT64, G3_UINT64, G3_BINARY };
static const char *const G3_TYPE_NAMES[] = {"?", "Float64", "Int32", "Boolean", "String", "Float32", "Int8",
                                            "UInt8", "Int16", "UInt16", "UInt32", "Int64", "UInt64", "Binary"};

/* 1 when every value reference names a variable of `type` (for a set: not `time`) and the
 * variables' sizes sum to nValues; else 0 after refusing the call. */
static int g3_refs_ok(s6d_glue_core *g, const char *call, int type, int set, const fmi3ValueReference vr[], size_t nvr,
                      const void *values, size_t nValues)
{
    if ((nvr > 0 && vr == NULL) || (nValues > 0 && values == NULL)) {
        s6d_glue_refuse(g, "%s: valueReferences or values is NULL", call);
        return 0;
    }
    size_t total = 0;
    for (size_t i = 0; i < nvr; ++i) {
        if (vr[i] >= S6D_FMI3_NVARS) {
            s6d_glue_refuse(g, "%s: value reference %u is not a variable of this FMU", call, (unsigned)vr[i]);
            return 0;
        }
        const s6d_fmi3_var *v = &S6D_FMI3_VARS[vr[i]];
        if ((int)v->type != type) {
            s6d_glue_refuse(g, "%s: %s (value reference %u) has type %s, not %s", call, v->name, (unsigned)vr[i],
                      G3_TYPE_NAMES[v->type], G3_TYPE_NAMES[type]);
            return 0;
        }
        if (set && vr[i] == S6D_FMI3_TIME_VR) {
            s6d_glue_refuse(g, "%s: time (value reference %u) is the independent variable: only fmi3DoStep advances it",
                      call, (unsigned)vr[i]);
            return 0;
        }
        total += v->size;
    }
    if (total != nValues) {
        s6d_glue_refuse(g, "%s: nValues = %zu, but the %zu variable(s) given have %zu value(s)", call, nValues, nvr, total);
        return 0;
    }
    return 1;
}

#define G3_VALUES(call, mask, type, set)                                                                           \
    G3_BEGIN(call, mask)                                                                                           \
    if (!g3_refs_ok(g, (call), (type), (set), valueReferences, nValueReferences, values, nValues)) {               \
        return fmi3Error;                                                                                          \
    }

/* Where a set stands in the elements of its variables. */
typedef struct {
    size_t var, elem;
} g3_cursor;

/* The FMI 2.0 value references of the next (up to G3_CHUNK) elements; how many. */
static size_t g3_next(const fmi3ValueReference vr[], size_t nvr, g3_cursor *c, unsigned out[G3_CHUNK])
{
    size_t n = 0;
    while (n < G3_CHUNK && c->var < nvr) {
        const s6d_fmi3_var *v = &S6D_FMI3_VARS[vr[c->var]];
        if (c->elem < v->size) {
            out[n++] = S6D_FMI3_FMI2_VRS[v->first + c->elem++];
        } else {
            c->var++;
            c->elem = 0;
        }
    }
    return n;
}

/* --- values: the four types of our variables ------------------------------------------ */

/* A hook on the n elements of one type at values + at (get) or values + done (set); the
 * adapters below give each model hook (s6d_model.h) this one shape. */
typedef s6d_model_status (*g3_get_hook)(void *model, const unsigned vr[], size_t n, void *values, size_t at);
typedef s6d_model_status (*g3_set_hook)(void *model, const unsigned vr[], size_t n, const void *values, size_t done);

/* Each variable's elements through `get`, in order; `time` is the glue's. */
static fmi3Status g3_get_each(s6d_glue_core *g, const fmi3ValueReference vr[], size_t nvr, g3_get_hook get,
                              void *values)
{
    size_t at = 0;
    for (size_t i = 0; i < nvr; ++i) {
        const s6d_fmi3_var *v = &S6D_FMI3_VARS[vr[i]];
        if (vr[i] == S6D_FMI3_TIME_VR) { /* a Float64 (g3_refs_ok) */
            ((fmi3Float64 *)values)[at] = g->time;
        } else {
            s6d_model_status ms = get(g->model, &S6D_FMI3_FMI2_VRS[v->first], v->size, values, at);
            if (ms != S6D_MODEL_OK) {
                return s6d_glue_finish(g, ms);
            }
        }
        at += v->size;
    }
    return fmi3OK;
}

/* The elements through `set`, up to G3_CHUNK in one call (the hooks check every value before storing any). */
static fmi3Status g3_set_each(s6d_glue_core *g, const fmi3ValueReference vr[], size_t nvr, g3_set_hook set,
                              const void *values)
{
    g3_cursor c = {0, 0};
    unsigned vrs[G3_CHUNK];
    size_t done = 0, n;
    while ((n = g3_next(vr, nvr, &c, vrs)) > 0) {
        s6d_model_status ms = set(g->model, vrs, n, values, done);
        if (ms != S6D_MODEL_OK) {
            return s6d_glue_finish(g, ms);
        }
        done += n;
    }
    return fmi3OK;
}

static s6d_model_status g3_get_float64(void *model, const unsigned vr[], size_t n, void *values, size_t at)
{
    return s6d_model_get_float64(model, vr, n, (fmi3Float64 *)values + at);
}

static s6d_model_status g3_set_float64(void *model, const unsigned vr[], size_t n, const void *values, size_t done)
{
    return s6d_model_set_float64(model, vr, n, (const fmi3Float64 *)values + done);
}

/* Int32 and Boolean values one element at a time: the hooks take ints. */
static s6d_model_status g3_get_int32(void *model, const unsigned vr[], size_t n, void *values, size_t at)
{
    for (size_t k = 0; k < n; ++k) {
        int x = 0;
        s6d_model_status ms = s6d_model_get_int32(model, &vr[k], 1, &x);
        if (ms != S6D_MODEL_OK) {
            return ms;
        }
        ((fmi3Int32 *)values)[at + k] = (fmi3Int32)x;
    }
    return S6D_MODEL_OK;
}

static s6d_model_status g3_set_int32(void *model, const unsigned vr[], size_t n, const void *values, size_t done)
{
    int x[G3_CHUNK];
    for (size_t j = 0; j < n; ++j) {
        x[j] = (int)((const fmi3Int32 *)values)[done + j];
    }
    return s6d_model_set_int32(model, vr, n, x);
}

static s6d_model_status g3_get_boolean(void *model, const unsigned vr[], size_t n, void *values, size_t at)
{
    for (size_t k = 0; k < n; ++k) {
        int x = 0;
        s6d_model_status ms = s6d_model_get_bool(model, &vr[k], 1, &x);
        if (ms != S6D_MODEL_OK) {
            return ms;
        }
        ((fmi3Boolean *)values)[at + k] = x ? fmi3True : fmi3False;
    }
    return S6D_MODEL_OK;
}

static s6d_model_status g3_set_boolean(void *model, const unsigned vr[], size_t n, const void *values, size_t done)
{
    int x[G3_CHUNK];
    for (size_t j = 0; j < n; ++j) {
        x[j] = ((const fmi3Boolean *)values)[done + j] ? 1 : 0;
    }
    return s6d_model_set_bool(model, vr, n, x);
}

/* The strings stay valid until the next call on this instance. */
static s6d_model_status g3_get_string(void *model, const unsigned vr[], size_t n, void *values, size_t at)
{
    return s6d_model_get_string(model, vr, n, (fmi3String *)values + at);
}

static s6d_model_status g3_set_string(void *model, const unsigned vr[], size_t n, const void *values, size_t done)
{
    return s6d_model_set_string(model, vr, n, (const fmi3String *)values + done);
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues)
{
    G3_VALUES("fmi3GetFloat64", G3_MASK_Get, S6D_FMI3_FLOAT64, 0)
    return g3_get_each(g, valueReferences, nValueReferences, g3_get_float64, values);
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues)
{
    G3_VALUES("fmi3SetFloat64", G3_MASK_Set, S6D_FMI3_FLOAT64, 1)
    return g3_set_each(g, valueReferences, nValueReferences, g3_set_float64, values);
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Int32 values[], size_t nValues)
{
    G3_VALUES("fmi3GetInt32", G3_MASK_Get, S6D_FMI3_INT32, 0)
    return g3_get_each(g, valueReferences, nValueReferences, g3_get_int32, values);
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Int32 values[], size_t nValues)
{
    G3_VALUES("fmi3SetInt32", G3_MASK_Set, S6D_FMI3_INT32, 1)
    return g3_set_each(g, valueReferences, nValueReferences, g3_set_int32, values);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues)
{
    G3_VALUES("fmi3GetBoolean", G3_MASK_Get, S6D_FMI3_BOOLEAN, 0)
    return g3_get_each(g, valueReferences, nValueReferences, g3_get_boolean, values);
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues)
{
    G3_VALUES("fmi3SetBoolean", G3_MASK_Set, S6D_FMI3_BOOLEAN, 1)
    return g3_set_each(g, valueReferences, nValueReferences, g3_set_boolean, values);
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         fmi3String values[], size_t nValues)
{
    G3_VALUES("fmi3GetString", G3_MASK_Get, S6D_FMI3_STRING, 0)
    return g3_get_each(g, valueReferences, nValueReferences, g3_get_string, values);
}

fmi3Status fmi3SetString(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const fmi3String values[], size_t nValues)
{
    G3_VALUES("fmi3SetString", G3_MASK_Set, S6D_FMI3_STRING, 1)
    for (size_t i = 0; i < nValues; ++i) {
        if (values[i] == NULL) {
            return s6d_glue_refuse(g, "fmi3SetString: values[%zu] is NULL", i);
        }
    }
    return g3_set_each(g, valueReferences, nValueReferences, g3_set_string, values);
}

/* --- values: the types no variable of ours has (only an empty list is accepted) -------- */

#define G3_NO_SUCH_TYPE(get_or_set, T, ctype, mask, code)                                                          \
    fmi3Status fmi3##get_or_set##T(fmi3Instance instance, const fmi3ValueReference valueReferences[],             \
                                   size_t nValueReferences, ctype values[], size_t nValues)                        \
    {                                                                                                              \
        G3_VALUES("fmi3" #get_or_set #T, mask, code, 0)                                                            \
        return fmi3OK;                                                                                             \
    }

G3_NO_SUCH_TYPE(Get, Float32, fmi3Float32, G3_MASK_Get, G3_FLOAT32)
G3_NO_SUCH_TYPE(Get, Int8, fmi3Int8, G3_MASK_Get, G3_INT8)
G3_NO_SUCH_TYPE(Get, UInt8, fmi3UInt8, G3_MASK_Get, G3_UINT8)
G3_NO_SUCH_TYPE(Get, Int16, fmi3Int16, G3_MASK_Get, G3_INT16)
G3_NO_SUCH_TYPE(Get, UInt16, fmi3UInt16, G3_MASK_Get, G3_UINT16)
G3_NO_SUCH_TYPE(Get, UInt32, fmi3UInt32, G3_MASK_Get, G3_UINT32)
G3_NO_SUCH_TYPE(Get, Int64, fmi3Int64, G3_MASK_Get, G3_INT64)
G3_NO_SUCH_TYPE(Get, UInt64, fmi3UInt64, G3_MASK_Get, G3_UINT64)
G3_NO_SUCH_TYPE(Set, Float32, const fmi3Float32, G3_MASK_Set, G3_FLOAT32)
G3_NO_SUCH_TYPE(Set, Int8, const fmi3Int8, G3_MASK_Set, G3_INT8)
G3_NO_SUCH_TYPE(Set, UInt8, const fmi3UInt8, G3_MASK_Set, G3_UINT8)
G3_NO_SUCH_TYPE(Set, Int16, const fmi3Int16, G3_MASK_Set, G3_INT16)
G3_NO_SUCH_TYPE(Set, UInt16, const fmi3UInt16, G3_MASK_Set, G3_UINT16)
G3_NO_SUCH_TYPE(Set, UInt32, const fmi3UInt32, G3_MASK_Set, G3_UINT32)
G3_NO_SUCH_TYPE(Set, Int64, const fmi3Int64, G3_MASK_Set, G3_INT64)
G3_NO_SUCH_TYPE(Set, UInt64, const fmi3UInt64, G3_MASK_Set, G3_UINT64)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    G3_VALUES("fmi3GetBinary", G3_MASK_Get, G3_BINARY, 0)
    return fmi3OK;
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues)
{
    (void)valueSizes;
    G3_VALUES("fmi3SetBinary", G3_MASK_Set, G3_BINARY, 1)
    return fmi3OK;
}

/* --- stepping ------------------------------------------------------------------------- */

/* One communication step. No events (eventModeUsed is false), no early return: the output
 * arguments say so, and lastSuccessfulTime is t + h after a step made (FMI 3.0 §4.2.1). */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation, fmi3Boolean *earlyReturn,
                      fmi3Float64 *lastSuccessfulTime)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    G3_BEGIN("fmi3DoStep", G3_MASK_DoStep)
    G3_NEED(eventHandlingNeeded != NULL && terminateSimulation != NULL && earlyReturn != NULL &&
                lastSuccessfulTime != NULL, "fmi3DoStep",
            "eventHandlingNeeded, terminateSimulation, earlyReturn or lastSuccessfulTime is NULL");
    *eventHandlingNeeded = fmi3False;
    *terminateSimulation = fmi3False;
    *earlyReturn = fmi3False;
    *lastSuccessfulTime = g->time;
    fmi3Status st = s6d_glue_step(g, "fmi3DoStep", currentCommunicationPoint, communicationStepSize);
    if (st == fmi3Discard) {
        *terminateSimulation = fmi3True; /* the model cannot go on from here */
    }
    *lastSuccessfulTime = g->time;
    return st;
}

/* --- FMU state ------------------------------------------------------------------------ */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    G3_BEGIN("fmi3GetFMUState", G3_MASK_GetFMUState)
    return s6d_glue_get_state(g, "fmi3GetFMUState", "FMUState", FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState)
{
    G3_BEGIN("fmi3SetFMUState", G3_MASK_SetFMUState)
    return s6d_glue_set_state(g, "fmi3SetFMUState", "FMUState", FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState)
{
    G3_BEGIN("fmi3FreeFMUState", G3_MASK_FreeFMUState)
    return s6d_glue_free_fmu_state(g, "fmi3FreeFMUState", FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size)
{
    G3_BEGIN("fmi3SerializedFMUStateSize", G3_MASK_SerializeFMUState)
    return s6d_glue_state_size(g, "fmi3SerializedFMUStateSize", "FMUState", FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState, fmi3Byte serializedState[],
                                 size_t size)
{
    G3_BEGIN("fmi3SerializeFMUState", G3_MASK_SerializeFMUState)
    return s6d_glue_serialize(g, "fmi3SerializeFMUState", "FMUState", FMUState, serializedState, size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[], size_t size,
                                   fmi3FMUState *FMUState)
{
    G3_BEGIN("fmi3DeserializeFMUState", G3_MASK_DeserializeFMUState)
    return s6d_glue_deserialize(g, "fmi3DeserializeFMUState", "FMUState", serializedState, size, FMUState);
}

/* --- what the model description declares absent: allowed by state, refused ----------- */

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference valueReference,
                                               size_t *nDependencies)
{
    (void)valueReference, (void)nDependencies;
    G3_BEGIN("fmi3GetNumberOfVariableDependencies", G3_MASK_Dependencies)
    return s6d_glue_refuse(g, "fmi3GetNumberOfVariableDependencies: not provided (providesPerElementDependencies is false; "
                     "the model description lists every output with dependencies=\"\")");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies)
{
    (void)dependent, (void)elementIndicesOfDependent, (void)independents, (void)elementIndicesOfIndependents;
    (void)dependencyKinds, (void)nDependencies;
    G3_BEGIN("fmi3GetVariableDependencies", G3_MASK_Dependencies)
    return s6d_glue_refuse(g, "fmi3GetVariableDependencies: not provided (providesPerElementDependencies is false)");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                        const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                        size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    G3_BEGIN("fmi3GetDirectionalDerivative", G3_MASK_Derivatives)
    return s6d_glue_refuse(g, "fmi3GetDirectionalDerivative: not provided (providesDirectionalDerivatives is false)");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns,
                                    const fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[],
                                    size_t nSeed, fmi3Float64 sensitivity[], size_t nSensitivity)
{
    (void)unknowns, (void)nUnknowns, (void)knowns, (void)nKnowns, (void)seed, (void)nSeed, (void)sensitivity;
    (void)nSensitivity;
    G3_BEGIN("fmi3GetAdjointDerivative", G3_MASK_Derivatives)
    return s6d_glue_refuse(g, "fmi3GetAdjointDerivative: not provided (providesAdjointDerivatives is false)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues)
{
    (void)valueReferences, (void)nValueReferences, (void)orders, (void)values, (void)nValues;
    G3_BEGIN("fmi3GetOutputDerivatives", G3_MASK_OutputDerivatives)
    return s6d_glue_refuse(g, "fmi3GetOutputDerivatives: not provided (maxOutputDerivativeOrder is 0)");
}

/* --- what no state of this FMU allows (no Event or Configuration Mode, no clocks, ------
 * --- co-simulation only) ------------------------------------------------------------------ */

#define G3_NO_EVENT_MODE "this FMU has no Event Mode (hasEventMode is false)"
#define G3_NO_CLOCKS "this FMU has no clocks"
#define G3_CS_ONLY "this FMU supports co-simulation only"

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance)
{
    G3_NEVER("fmi3EnterConfigurationMode", "this FMU has no structural parameters")
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance)
{
    G3_NEVER("fmi3ExitConfigurationMode", "this FMU has no structural parameters")
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        fmi3Clock values[])
{
    (void)valueReferences, (void)nValueReferences, (void)values;
    G3_NEVER("fmi3GetClock", G3_NO_CLOCKS)
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences,
                        const fmi3Clock values[])
{
    (void)valueReferences, (void)nValueReferences, (void)values;
    G3_NEVER("fmi3SetClock", G3_NO_CLOCKS)
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals, (void)qualifiers;
    G3_NEVER("fmi3GetIntervalDecimal", G3_NO_CLOCKS)
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions, (void)qualifiers;
    G3_NEVER("fmi3GetIntervalFraction", G3_NO_CLOCKS)
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    G3_NEVER("fmi3GetShiftDecimal", G3_NO_CLOCKS)
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    G3_NEVER("fmi3GetShiftFraction", G3_NO_CLOCKS)
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[])
{
    (void)valueReferences, (void)nValueReferences, (void)intervals;
    G3_NEVER("fmi3SetIntervalDecimal", G3_NO_CLOCKS)
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    G3_NEVER("fmi3SetIntervalFraction", G3_NO_CLOCKS)
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[])
{
    (void)valueReferences, (void)nValueReferences, (void)shifts;
    G3_NEVER("fmi3SetShiftDecimal", G3_NO_CLOCKS)
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[])
{
    (void)valueReferences, (void)nValueReferences, (void)counters, (void)resolutions;
    G3_NEVER("fmi3SetShiftFraction", G3_NO_CLOCKS)
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance)
{
    G3_NEVER("fmi3EvaluateDiscreteStates", G3_NO_EVENT_MODE)
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation, fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged, fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime)
{
    (void)discreteStatesNeedUpdate, (void)terminateSimulation, (void)nominalsOfContinuousStatesChanged;
    (void)valuesOfContinuousStatesChanged, (void)nextEventTimeDefined, (void)nextEventTime;
    G3_NEVER("fmi3UpdateDiscreteStates", G3_NO_EVENT_MODE)
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance)
{
    G3_NEVER("fmi3EnterStepMode", "this FMU has no Event Mode: fmi3ExitInitializationMode enters Step Mode")
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance)
{
    G3_NEVER("fmi3EnterContinuousTimeMode", G3_CS_ONLY)
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode, fmi3Boolean *terminateSimulation)
{
    (void)noSetFMUStatePriorToCurrentPoint, (void)enterEventMode, (void)terminateSimulation;
    G3_NEVER("fmi3CompletedIntegratorStep", G3_CS_ONLY)
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time)
{
    (void)time;
    G3_NEVER("fmi3SetTime", G3_CS_ONLY)
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    G3_NEVER("fmi3SetContinuousStates", G3_CS_ONLY)
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates)
{
    (void)derivatives, (void)nContinuousStates;
    G3_NEVER("fmi3GetContinuousStateDerivatives", G3_CS_ONLY)
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators)
{
    (void)eventIndicators, (void)nEventIndicators;
    G3_NEVER("fmi3GetEventIndicators", G3_CS_ONLY)
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates)
{
    (void)continuousStates, (void)nContinuousStates;
    G3_NEVER("fmi3GetContinuousStates", G3_CS_ONLY)
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates)
{
    (void)nominals, (void)nContinuousStates;
    G3_NEVER("fmi3GetNominalsOfContinuousStates", G3_CS_ONLY)
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators)
{
    (void)nEventIndicators;
    G3_NEVER("fmi3GetNumberOfEventIndicators", G3_CS_ONLY)
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates)
{
    (void)nContinuousStates;
    G3_NEVER("fmi3GetNumberOfContinuousStates", G3_CS_ONLY)
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime)
{
    (void)clockReference, (void)activationTime;
    G3_NEVER("fmi3ActivateModelPartition", G3_CS_ONLY)
}
