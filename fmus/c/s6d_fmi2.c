/* FMI 2.0 co-simulation glue: entry points, state machine, GUID, logging, FMU state.
 *
 * Shaped like Reference-FMUs' src/fmi2Functions.c: every entry point begins with one
 * guard (BEGIN) that checks the instance and that the call is allowed in its current
 * state (FMI 2.0 §4.2.4, docs/interfaces.md §1: after fmi2Error the getters
 * fmi2GetReal/Integer/Boolean/String, the FMU-state calls fmi2Get/Set/FreeFMUstate and
 * (de)serialisation — for debugging and recovery — fmi2SetDebugLogging, fmi2Reset and
 * fmi2FreeInstance are accepted; stepping, setting inputs and fmi2Terminate are not).
 * A call the state forbids returns fmi2Error with a log line naming the call and the
 * state, and the instance enters the error state. This file is the layer of entry points
 * over s6d_glue.c (the instance, state machine, logging, argument checks and FMU state,
 * shared with the FMI 3.0 glue); the model sits behind the hooks of s6d_model.h and sees
 * no fmi2 type.
 *
 * Compile with -DS6D_FMU_GUID="{…}" (the model description's GUID, compiled in by the
 * build): fmi2Instantiate refuses another GUID, and resources whose fmu_guid.txt names
 * another FMU. For a source FMU define FMI2_FUNCTION_PREFIX=<modelIdentifier>_.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "s6d_fmi2_names.h"
#include "s6d_glue.h"
#include "s6d_model.h"
#include "s6d_state.h"

#ifndef S6D_FMU_GUID
#error "S6D_FMU_GUID must be defined: the build compiles the model description's GUID in"
#endif

/* The glue's statuses are the FMI status codes (s6d_glue.h). */
typedef char f2_status_codes_agree[((int)fmi2OK == S6D_MODEL_OK && (int)fmi2Warning == S6D_MODEL_WARNING &&
                                    (int)fmi2Discard == S6D_MODEL_DISCARD && (int)fmi2Error == S6D_MODEL_ERROR &&
                                    (int)fmi2Fatal == S6D_MODEL_FATAL) ? 1 : -1];

/* The states in which each call is allowed (FMI 2.0 co-simulation, §4.2.4). */
#define INSTANTIATED S6D_GLUE_INSTANTIATED
#define INIT_MODE S6D_GLUE_INIT_MODE
#define STEP_MODE S6D_GLUE_STEP_MODE
#define STEP_FAILED S6D_GLUE_STEP_FAILED
#define TERMINATED S6D_GLUE_TERMINATED
#define ALIVE (INSTANTIATED | INIT_MODE | STEP_MODE | STEP_FAILED | TERMINATED)
#define MASK_SetDebugLogging (ALIVE | S6D_GLUE_ERROR_STATE)
#define MASK_SetupExperiment INSTANTIATED
#define MASK_EnterInitializationMode INSTANTIATED
#define MASK_ExitInitializationMode INIT_MODE
#define MASK_Terminate (STEP_MODE | STEP_FAILED)
#define MASK_Reset (ALIVE | S6D_GLUE_ERROR_STATE)
#define MASK_Get (INIT_MODE | STEP_MODE | STEP_FAILED | TERMINATED | S6D_GLUE_ERROR_STATE)
#define MASK_Set (INSTANTIATED | INIT_MODE | STEP_MODE)
#define MASK_Derivative (INIT_MODE | STEP_MODE | STEP_FAILED | TERMINATED)
#define MASK_GetFMUstate (ALIVE | S6D_GLUE_ERROR_STATE)
#define MASK_SetFMUstate (ALIVE | S6D_GLUE_ERROR_STATE)
#define MASK_FreeFMUstate (ALIVE | S6D_GLUE_ERROR_STATE)
#define MASK_SerializeFMUstate (ALIVE | S6D_GLUE_ERROR_STATE)
#define MASK_DeSerializeFMUstate (ALIVE | S6D_GLUE_ERROR_STATE)
#define MASK_DoStep STEP_MODE
#define MASK_Status (STEP_MODE | STEP_FAILED | TERMINATED)
#define MASK_Never 0

/* An instance: the shared core, and the host's callbacks its logger calls. */
typedef struct {
    s6d_glue_core core;
    fmi2CallbackFunctions cb;
} F2Instance;

/* The FMI 2.0 logger reads its message as a printf format: every '%' is doubled (s6d_glue_raw_log). */
static void f2_emit(const void *ctx, const char *instance, int status, const char *category, const char *message)
{
    const fmi2CallbackFunctions *cb = ctx;
    if (cb != NULL && cb->logger != NULL) {
        cb->logger(cb->componentEnvironment, instance, (fmi2Status)status, category, message);
    }
}

static const s6d_glue_fmi F2 = {0x53364447u /* "S6DG" */, "FMI 2.0",
                                "the getters, the FMU-state calls, fmi2SetDebugLogging, fmi2Reset or fmi2FreeInstance", '%', 1, f2_emit};

#define BEGIN(call, mask) S6D_GLUE_BEGIN(g, &F2, c, call, mask, NULL, fmi2Error)
#define NEED(cond, call, what) S6D_GLUE_NEED(g, cond, call, what)

/* --- instantiation -------------------------------------------------------------------- */

static const char *f2_check_instantiate(fmi2Type type, fmi2String guid, fmi2String resources)
{
    if (type != fmi2CoSimulation) {
        return "this FMU supports co-simulation only";
    }
    if (guid == NULL || strcmp(guid, S6D_FMU_GUID) != 0) {
        return "the GUID is not this binary's";
    }
    (void)resources; /* NULL or not a file: URI: the model has no resources folder (s6d_model.h) */
    return NULL;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    const char *name = instanceName ? instanceName : "";
    if (functions == NULL || functions->logger == NULL) {
        return NULL;
    }
    const char *bad = f2_check_instantiate(fmuType, fmuGUID, fmuResourceLocation);
    if (bad != NULL) {
        char msg[512];
        snprintf(msg, sizeof msg, "fmi2Instantiate: %s (GUID given %s, this binary %s)", bad,
                 fmuGUID ? fmuGUID : "(null)", S6D_FMU_GUID);
        s6d_glue_raw_log(&F2, functions, name, fmi2Error, "logStatusError", msg);
        return NULL;
    }
    s6d_mem_host mem = {functions->allocateMemory, functions->freeMemory};
    s6d_mem_use(&mem);
    char *resources;
    F2Instance *f = s6d_mem_calloc(1, sizeof *f);
    if (f == NULL || s6d_glue_resource_location(fmuResourceLocation, 1, &resources) != 0) {
        s6d_mem_free(f);
        s6d_glue_raw_log(&F2, functions, name, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory");
        return NULL;
    }
    f->cb = *functions;
    if (s6d_glue_open(&f->core, &F2, &f->cb, &mem, "fmi2Instantiate", name, resources, S6D_FMU_GUID, visible,
                      loggingOn) != 0) {
        s6d_mem_free(f);
        return NULL;
    }
    return f;
}

void fmi2FreeInstance(fmi2Component c)
{
    s6d_glue_core *g = s6d_glue_core_of(c, &F2);
    if (g != NULL) {
        s6d_mem_use(&g->mem);
        s6d_glue_close(g);
        s6d_mem_free(g); /* the F2Instance: its core is its first member */
    }
}

/* --- platform, logging ---------------------------------------------------------------- */

const char *fmi2GetTypesPlatform(void)
{
    return fmi2TypesPlatform;
}

const char *fmi2GetVersion(void)
{
    return fmi2Version;
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    BEGIN("fmi2SetDebugLogging", MASK_SetDebugLogging)
    return s6d_glue_set_logging(g, "fmi2SetDebugLogging", loggingOn, nCategories, categories);
}

/* --- initialisation, termination, reset ----------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    BEGIN("fmi2SetupExperiment", MASK_SetupExperiment)
    fmi2Status st = s6d_glue_setup(g, "fmi2SetupExperiment", toleranceDefined, tolerance, startTime, stopTimeDefined,
                                   stopTime);
    if (st <= fmi2Warning) {
        g->time = startTime;
    }
    return st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN("fmi2EnterInitializationMode", MASK_EnterInitializationMode)
    return s6d_glue_move(g, s6d_model_enter_init(g->model), INIT_MODE);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN("fmi2ExitInitializationMode", MASK_ExitInitializationMode)
    return s6d_glue_move(g, s6d_model_exit_init(g->model), STEP_MODE);
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN("fmi2Terminate", MASK_Terminate)
    return s6d_glue_move(g, s6d_model_terminate(g->model), TERMINATED);
}

fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN("fmi2Reset", MASK_Reset)
    return s6d_glue_reset(g);
}

/* --- values --------------------------------------------------------------------------- */

#define VALUES(call, mask, hook)                                                                                   \
    BEGIN(call, mask)                                                                                              \
    if (nvr == 0) {                                                                                                \
        return fmi2OK;                                                                                             \
    }                                                                                                              \
    NEED(vr != NULL && value != NULL, call, "vr or value is NULL");                                                \
    return s6d_glue_finish(g, hook(g->model, vr, nvr, value));

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    VALUES("fmi2GetReal", MASK_Get, s6d_model_get_float64)
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    VALUES("fmi2SetReal", MASK_Set, s6d_model_set_float64)
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    VALUES("fmi2GetInteger", MASK_Get, s6d_model_get_int32)
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    VALUES("fmi2SetInteger", MASK_Set, s6d_model_set_int32)
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    VALUES("fmi2GetBoolean", MASK_Get, s6d_model_get_bool)
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    VALUES("fmi2SetBoolean", MASK_Set, s6d_model_set_bool)
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    VALUES("fmi2GetString", MASK_Get, s6d_model_get_string)
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    BEGIN("fmi2SetString", MASK_Set)
    if (nvr == 0) {
        return fmi2OK;
    }
    NEED(vr != NULL && value != NULL, "fmi2SetString", "vr or value is NULL");
    for (size_t i = 0; i < nvr; ++i) {
        if (value[i] == NULL) {
            return s6d_glue_refuse(g, "fmi2SetString: value[%zu] (value reference %u) is NULL", i, vr[i]);
        }
    }
    return s6d_glue_finish(g, s6d_model_set_string(g->model, vr, nvr, value));
}

/* --- stepping ------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN("fmi2DoStep", MASK_DoStep)
    fmi2Status st = s6d_glue_step(g, "fmi2DoStep", currentCommunicationPoint, communicationStepSize);
    if (st == fmi2Discard) {
        g->mode = STEP_FAILED;
        g->wants_terminate = 1;
    }
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component c)
{
    BEGIN("fmi2CancelStep", MASK_Never) /* fmi2DoStep never returns fmi2Pending here */
    return fmi2Error;
}

/* A status this FMU does not have: logged, fmi2Discard. */
static fmi2Status f2_discard(s6d_glue_core *g, const char *message)
{
    s6d_glue_log(g, fmi2Discard, "logStatusDiscard", "%s", message);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    BEGIN("fmi2GetStatus", MASK_Status)
    (void)s, (void)value;
    return f2_discard(g, "fmi2GetStatus: no status of this kind (no asynchronous step)");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    BEGIN("fmi2GetRealStatus", MASK_Status)
    NEED(value != NULL, "fmi2GetRealStatus", "value is NULL");
    if (s != fmi2LastSuccessfulTime) {
        return f2_discard(g, "fmi2GetRealStatus: only fmi2LastSuccessfulTime");
    }
    *value = g->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    BEGIN("fmi2GetIntegerStatus", MASK_Status)
    (void)s, (void)value;
    return f2_discard(g, "fmi2GetIntegerStatus: no status of this kind");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    BEGIN("fmi2GetBooleanStatus", MASK_Status)
    NEED(value != NULL, "fmi2GetBooleanStatus", "value is NULL");
    if (s != fmi2Terminated) {
        return f2_discard(g, "fmi2GetBooleanStatus: only fmi2Terminated");
    }
    *value = g->wants_terminate ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    BEGIN("fmi2GetStringStatus", MASK_Status)
    (void)s, (void)value;
    return f2_discard(g, "fmi2GetStringStatus: no status of this kind");
}

/* --- not supported (the model description declares none of these) --------------------- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    BEGIN("fmi2GetDirectionalDerivative", MASK_Derivative)
    return s6d_glue_refuse(g, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative is false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    BEGIN("fmi2SetRealInputDerivatives", MASK_Set)
    return s6d_glue_refuse(g, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs is false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    BEGIN("fmi2GetRealOutputDerivatives", MASK_Status)
    return s6d_glue_refuse(g, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder is 0)");
}

/* --- FMU state ------------------------------------------------------------------------ */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2GetFMUstate", MASK_GetFMUstate)
    return s6d_glue_get_state(g, "fmi2GetFMUstate", "FMUstate", FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    BEGIN("fmi2SetFMUstate", MASK_SetFMUstate)
    return s6d_glue_set_state(g, "fmi2SetFMUstate", "FMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2FreeFMUstate", MASK_FreeFMUstate)
    return s6d_glue_free_fmu_state(g, "fmi2FreeFMUstate", FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    BEGIN("fmi2SerializedFMUstateSize", MASK_SerializeFMUstate)
    return s6d_glue_state_size(g, "fmi2SerializedFMUstateSize", "FMUstate", FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    BEGIN("fmi2SerializeFMUstate", MASK_SerializeFMUstate)
    return s6d_glue_serialize(g, "fmi2SerializeFMUstate", "FMUstate", FMUstate, serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2DeSerializeFMUstate", MASK_DeSerializeFMUstate)
    return s6d_glue_deserialize(g, "fmi2DeSerializeFMUstate", "FMUstate", serializedState, size, FMUstate);
}
