/* FMI 2.0 co-simulation glue: entry points, state machine, GUID, logging, FMU state.
 *
 * Shaped like Reference-FMUs' src/fmi2Functions.c: every entry point begins with one
 * guard (BEGIN) that checks the instance and that the call is allowed in its current
 * state (FMI 2.0 §4.2.4, with INTERFACES.md §1's error state: after fmi2Error only
 * fmi2SetFMUstate, fmi2Reset and fmi2FreeInstance — plus fmi2DeSerializeFMUstate to make
 * the state that recovers it, fmi2FreeFMUstate and fmi2SetDebugLogging — are accepted).
 * A call the state forbids returns fmi2Error with a log line naming the call and the
 * state, and the instance enters the error state. The model sits behind the hooks of
 * s6d_model.h and sees no fmi2 type.
 *
 * Compile with -DS6D_FMU_GUID="{…}" (the model description's GUID, compiled in by the
 * build): fmi2Instantiate refuses another GUID, and resources whose fmu_guid.txt names
 * another FMU. For a source FMU define FMI2_FUNCTION_PREFIX=<modelIdentifier>_.
 */
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "s6d_glue.h"
#include "s6d_model.h"
#include "s6d_state.h"

#ifndef S6D_FMU_GUID
#error "S6D_FMU_GUID must be defined: the build compiles the model description's GUID in"
#endif

#define GLUE_MAGIC 0x53364447u  /* "S6DG" */
#define DEAD_MAGIC 0xdeadbeefu
/* |t − current time| above this many times max(|current time|, h) is another time. */
#define TIME_TOLERANCE 1e-9

/* The instance's states (FMI 2.0 co-simulation, §4.2.4). */
enum {
    INSTANTIATED = 1 << 0,
    INIT_MODE = 1 << 1,
    STEP_MODE = 1 << 2,
    STEP_FAILED = 1 << 3,
    TERMINATED = 1 << 4,
    ERROR_STATE = 1 << 5,
    FATAL_STATE = 1 << 6
};

#define ALIVE (INSTANTIATED | INIT_MODE | STEP_MODE | STEP_FAILED | TERMINATED)
#define MASK_SetDebugLogging (ALIVE | ERROR_STATE)
#define MASK_SetupExperiment INSTANTIATED
#define MASK_EnterInitializationMode INSTANTIATED
#define MASK_ExitInitializationMode INIT_MODE
#define MASK_Terminate (STEP_MODE | STEP_FAILED)
#define MASK_Reset (ALIVE | ERROR_STATE)
#define MASK_Get (INIT_MODE | STEP_MODE | STEP_FAILED | TERMINATED)
#define MASK_Set (INSTANTIATED | INIT_MODE | STEP_MODE)
#define MASK_GetFMUstate ALIVE
#define MASK_SetFMUstate (ALIVE | ERROR_STATE)
#define MASK_FreeFMUstate (ALIVE | ERROR_STATE)
#define MASK_SerializeFMUstate ALIVE
#define MASK_DeSerializeFMUstate (ALIVE | ERROR_STATE)
#define MASK_DoStep STEP_MODE
#define MASK_Status (STEP_MODE | STEP_FAILED | TERMINATED)
#define MASK_Never 0

typedef struct {
    uint32_t magic;
    fmi2CallbackFunctions cb;
    char *instance_name;
    char *resources;
    int logging_on;
    char **categories;
    size_t ncategories;
    int mode;
    double time;
    int wants_terminate;
    s6d_host host;
    void *model;
    s6d_state_records *records; /* scratch for reading a state: no allocation at set time */
} Glue;

/* --- logging -------------------------------------------------------------------------- */

static const char *glue_mode_name(int mode)
{
    switch (mode) {
    case INSTANTIATED: return "instantiated";
    case INIT_MODE: return "initialization mode";
    case STEP_MODE: return "step mode";
    case STEP_FAILED: return "step failed";
    case TERMINATED: return "terminated";
    case ERROR_STATE: return "error";
    case FATAL_STATE: return "fatal";
    }
    return "unknown";
}

/* The FMI logger reads its message as a printf format: every '%' is doubled. */
static void glue_raw_log(const fmi2CallbackFunctions *cb, const char *instance, fmi2Status st, const char *category,
                    const char *msg)
{
    char esc[2048];
    size_t j = 0;
    for (const char *p = msg; *p && j + 2 < sizeof esc; ++p) {
        esc[j++] = *p;
        if (*p == '%') {
            esc[j++] = '%';
        }
    }
    esc[j] = '\0';
    if (cb != NULL && cb->logger != NULL) {
        cb->logger(cb->componentEnvironment, instance ? instance : "", st, category ? category : "", esc);
    }
}

static int glue_category_on(const Glue *g, const char *category)
{
    if (!g->logging_on) {
        return 0;
    }
    for (size_t i = 0; i < g->ncategories; ++i) {
        if (category != NULL && strcmp(g->categories[i], category) == 0) {
            return 1;
        }
    }
    return g->ncategories == 0;
}

static void glue_log(Glue *g, fmi2Status st, const char *category, const char *fmt, ...)
{
    if ((st == fmi2OK || st == fmi2Pending) && !glue_category_on(g, category)) {
        return;
    }
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    glue_raw_log(&g->cb, g->instance_name, st, category, msg);
}

static void glue_model_log(void *glue, s6d_model_status status, const char *category, const char *message)
{
    static const fmi2Status map[] = {fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal};
    Glue *g = glue;
    fmi2Status st = (status >= S6D_MODEL_OK && status <= S6D_MODEL_FATAL) ? map[status] : fmi2Error;
    glue_log(g, st, category, "%s", message);
}

/* --- the guard ------------------------------------------------------------------------ */

static Glue *glue_of(fmi2Component c)
{
    Glue *g = c;
    return (g != NULL && g->magic == GLUE_MAGIC) ? g : NULL;
}

static int glue_allowed(Glue *g, int mask, const char *call)
{
    if (g->mode & mask) {
        return 1;
    }
    glue_log(g, fmi2Error, "logStatusError", "%s: not allowed in state '%s' (FMI 2.0 state machine)%s", call,
             glue_mode_name(g->mode), g->mode == ERROR_STATE ? "; after an error only fmi2SetFMUstate, fmi2Reset or "
                                                          "fmi2FreeInstance" : "");
    if (g->mode != FATAL_STATE) {
        g->mode = ERROR_STATE;
    }
    return 0;
}

#define BEGIN(call, mask)                                                                                          \
    Glue *g = glue_of(c);                                                                                          \
    if (g == NULL) {                                                                                               \
        return fmi2Error;                                                                                          \
    }                                                                                                              \
    if (!glue_allowed(g, (mask), (call))) {                                                                             \
        return fmi2Error;                                                                                          \
    }

/* An argument error: logged, and the instance is in the error state. */
static fmi2Status glue_refuse(Glue *g, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    glue_raw_log(&g->cb, g->instance_name, fmi2Error, "logStatusError", msg);
    g->mode = ERROR_STATE;
    return fmi2Error;
}

/* The model's status as the call's: an error puts the instance into the error state. */
static fmi2Status glue_finish(Glue *g, s6d_model_status st)
{
    switch (st) {
    case S6D_MODEL_OK: return fmi2OK;
    case S6D_MODEL_WARNING: return fmi2Warning;
    case S6D_MODEL_DISCARD: return fmi2Discard;
    case S6D_MODEL_FATAL: g->mode = FATAL_STATE; return fmi2Fatal;
    case S6D_MODEL_ERROR: break;
    }
    g->mode = ERROR_STATE;
    return fmi2Error;
}

#define NEED(cond, call, what)                                                                                     \
    do {                                                                                                           \
        if (!(cond)) {                                                                                             \
            return glue_refuse(g, "%s: %s", (call), (what));                                                           \
        }                                                                                                          \
    } while (0)

/* --- instantiation -------------------------------------------------------------------- */

static int glue_hexval(char ch)
{
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* "file:///a/b%20c/" → "/a/b c" (Windows: "file:///C:/a" → "C:/a"; new string), NULL if not a file URI. */
static char *glue_uri_to_path(const char *uri)
{
    const char *p = uri;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) {
            p += 9;
        }
    } else if (strncmp(p, "file:", 5) == 0) {
        p += 5;
    } else {
        return NULL;
    }
    size_t n = strlen(p);
    char *out = malloc(n + 1);
    if (out == NULL) {
        return NULL;
    }
    size_t j = 0;
    for (size_t i = 0; i < n; ++i) {
        int hi, lo;
        if (p[i] == '%' && i + 2 < n + 1 && (hi = glue_hexval(p[i + 1])) >= 0 && (lo = glue_hexval(p[i + 2])) >= 0) {
            out[j++] = (char)(hi * 16 + lo);
            i += 2;
        } else {
            out[j++] = p[i];
        }
    }
    while (j > 1 && out[j - 1] == '/') {
        --j;
    }
    out[j] = '\0';
#ifdef _WIN32
    /* "file:///C:/a" → "/C:/a" above; Windows opens "C:/a" */
    if (j >= 3 && out[0] == '/' && isalpha((unsigned char)out[1]) && out[2] == ':') {
        memmove(out, out + 1, j);
    }
#endif
    return out;
}

static void glue_free_glue(Glue *g)
{
    for (size_t i = 0; i < g->ncategories; ++i) {
        free(g->categories[i]);
    }
    free(g->categories);
    free(g->instance_name);
    free(g->resources);
    free(g->records);
    g->magic = DEAD_MAGIC;
    free(g);
}

static const char *glue_check_instantiate(fmi2Type type, fmi2String guid, fmi2String resources)
{
    if (type != fmi2CoSimulation) {
        return "this FMU supports co-simulation only";
    }
    if (guid == NULL || strcmp(guid, S6D_FMU_GUID) != 0) {
        return "the GUID is not this binary's";
    }
    if (resources == NULL) {
        return "fmuResourceLocation is NULL";
    }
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
    const char *bad = glue_check_instantiate(fmuType, fmuGUID, fmuResourceLocation);
    if (bad != NULL) {
        char msg[512];
        snprintf(msg, sizeof msg, "fmi2Instantiate: %s (GUID given %s, this binary %s)", bad,
                 fmuGUID ? fmuGUID : "(null)", S6D_FMU_GUID);
        glue_raw_log(functions, name, fmi2Error, "logStatusError", msg);
        return NULL;
    }
    Glue *g = calloc(1, sizeof *g);
    if (g == NULL) {
        return NULL;
    }
    g->magic = GLUE_MAGIC;
    g->cb = *functions;
    g->instance_name = malloc(strlen(name) + 1);
    g->resources = glue_uri_to_path(fmuResourceLocation);
    g->records = malloc(sizeof *g->records);
    g->logging_on = loggingOn ? 1 : 0;
    char found[300];
    if (g->instance_name == NULL || g->resources == NULL || g->records == NULL) {
        glue_raw_log(functions, name, fmi2Error, "logStatusError", "fmi2Instantiate: out of memory or not a file URI");
        glue_free_glue(g);
        return NULL;
    }
    strcpy(g->instance_name, name);
    if (!s6d_glue_resources_are_ours(g->resources, S6D_FMU_GUID, found, sizeof found)) {
        glue_log(g, fmi2Error, "logStatusError", "fmi2Instantiate: the resources at %s are not this FMU's "
                 "(%s says %s, this binary is %s)", g->resources, S6D_GUID_FILE, found, S6D_FMU_GUID);
        glue_free_glue(g);
        return NULL;
    }
    g->host = (s6d_host){g, g->instance_name, g->resources, visible ? 1 : 0, glue_model_log};
    g->model = s6d_model_instantiate(&g->host);
    if (g->model == NULL) {
        glue_free_glue(g);
        return NULL;
    }
    g->mode = INSTANTIATED;
    return g;
}

void fmi2FreeInstance(fmi2Component c)
{
    Glue *g = glue_of(c);
    if (g == NULL) {
        return;
    }
    s6d_model_free(g->model);
    glue_free_glue(g);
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
    NEED(nCategories == 0 || categories != NULL, "fmi2SetDebugLogging", "categories is NULL");
    for (size_t i = 0; i < g->ncategories; ++i) {
        free(g->categories[i]);
    }
    free(g->categories);
    g->categories = NULL;
    g->ncategories = 0;
    g->logging_on = loggingOn ? 1 : 0;
    if (nCategories > 0) {
        g->categories = calloc(nCategories, sizeof *g->categories);
        for (size_t i = 0; g->categories != NULL && i < nCategories; ++i) {
            if (categories[i] != NULL && (g->categories[g->ncategories] = malloc(strlen(categories[i]) + 1))) {
                strcpy(g->categories[g->ncategories++], categories[i]);
            }
        }
    }
    return fmi2OK;
}

/* --- initialisation, termination, reset ----------------------------------------------- */

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    BEGIN("fmi2SetupExperiment", MASK_SetupExperiment)
    if (toleranceDefined && !(isfinite(tolerance) && tolerance >= 0)) {
        return glue_refuse(g, "fmi2SetupExperiment: tolerance = %g must be finite and >= 0", tolerance);
    }
    if (!(isfinite(startTime) && startTime >= 0)) {
        return glue_refuse(g, "fmi2SetupExperiment: startTime = %g must be finite and >= 0", startTime);
    }
    if (stopTimeDefined && !(isfinite(stopTime) && stopTime >= startTime)) {
        return glue_refuse(g, "fmi2SetupExperiment: stopTime = %g must be finite and >= startTime = %g", stopTime,
                      startTime);
    }
    fmi2Status st = glue_finish(g, s6d_model_setup(g->model, startTime, stopTimeDefined ? 1 : 0, stopTime));
    if (st <= fmi2Warning) {
        g->time = startTime;
    }
    return st;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    BEGIN("fmi2EnterInitializationMode", MASK_EnterInitializationMode)
    fmi2Status st = glue_finish(g, s6d_model_enter_init(g->model));
    if (st <= fmi2Warning) {
        g->mode = INIT_MODE;
    }
    return st;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    BEGIN("fmi2ExitInitializationMode", MASK_ExitInitializationMode)
    fmi2Status st = glue_finish(g, s6d_model_exit_init(g->model));
    if (st <= fmi2Warning) {
        g->mode = STEP_MODE;
    }
    return st;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    BEGIN("fmi2Terminate", MASK_Terminate)
    fmi2Status st = glue_finish(g, s6d_model_terminate(g->model));
    if (st <= fmi2Warning) {
        g->mode = TERMINATED;
    }
    return st;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    BEGIN("fmi2Reset", MASK_Reset)
    fmi2Status st = glue_finish(g, s6d_model_reset(g->model));
    if (st <= fmi2Warning) {
        g->mode = INSTANTIATED;
        g->time = 0.0;
        g->wants_terminate = 0;
    }
    return st;
}

/* --- values --------------------------------------------------------------------------- */

#define VALUES(call, mask, hook)                                                                                   \
    BEGIN(call, mask)                                                                                              \
    if (nvr == 0) {                                                                                                \
        return fmi2OK;                                                                                             \
    }                                                                                                              \
    NEED(vr != NULL && value != NULL, call, "vr or value is NULL");                                                \
    return glue_finish(g, hook(g->model, vr, nvr, value));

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
            return glue_refuse(g, "fmi2SetString: value[%zu] (value reference %u) is NULL", i, vr[i]);
        }
    }
    return glue_finish(g, s6d_model_set_string(g->model, vr, nvr, value));
}

/* --- stepping ------------------------------------------------------------------------- */

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN("fmi2DoStep", MASK_DoStep)
    const double t = currentCommunicationPoint, h = communicationStepSize;
    if (!(isfinite(h) && h > 0)) {
        return glue_refuse(g, "fmi2DoStep: communicationStepSize = %g must be finite and > 0", h);
    }
    if (!isfinite(t) || fabs(t - g->time) > TIME_TOLERANCE * fmax(fabs(g->time), h)) {
        return glue_refuse(g, "fmi2DoStep: currentCommunicationPoint = %.17g is not the instance's current time %.17g",
                      t, g->time);
    }
    fmi2Status st = glue_finish(g, s6d_model_do_step(g->model, t, h));
    if (st <= fmi2Warning) {
        g->time = t + h;
    } else if (st == fmi2Discard) {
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

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    BEGIN("fmi2GetStatus", MASK_Status)
    (void)s, (void)value;
    glue_log(g, fmi2Discard, "logStatusDiscard", "fmi2GetStatus: no status of this kind (no asynchronous step)");
    return fmi2Discard;
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    BEGIN("fmi2GetRealStatus", MASK_Status)
    NEED(value != NULL, "fmi2GetRealStatus", "value is NULL");
    if (s != fmi2LastSuccessfulTime) {
        glue_log(g, fmi2Discard, "logStatusDiscard", "fmi2GetRealStatus: only fmi2LastSuccessfulTime");
        return fmi2Discard;
    }
    *value = g->time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    BEGIN("fmi2GetIntegerStatus", MASK_Status)
    (void)s, (void)value;
    glue_log(g, fmi2Discard, "logStatusDiscard", "fmi2GetIntegerStatus: no status of this kind");
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    BEGIN("fmi2GetBooleanStatus", MASK_Status)
    NEED(value != NULL, "fmi2GetBooleanStatus", "value is NULL");
    if (s != fmi2Terminated) {
        glue_log(g, fmi2Discard, "logStatusDiscard", "fmi2GetBooleanStatus: only fmi2Terminated");
        return fmi2Discard;
    }
    *value = g->wants_terminate ? fmi2True : fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    BEGIN("fmi2GetStringStatus", MASK_Status)
    (void)s, (void)value;
    glue_log(g, fmi2Discard, "logStatusDiscard", "fmi2GetStringStatus: no status of this kind");
    return fmi2Discard;
}

/* --- not supported (the model description declares none of these) --------------------- */

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown, (void)dvUnknown;
    BEGIN("fmi2GetDirectionalDerivative", MASK_Get)
    return glue_refuse(g, "fmi2GetDirectionalDerivative: not provided (providesDirectionalDerivative is false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    BEGIN("fmi2SetRealInputDerivatives", MASK_Set)
    return glue_refuse(g, "fmi2SetRealInputDerivatives: not supported (canInterpolateInputs is false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    BEGIN("fmi2GetRealOutputDerivatives", MASK_Status)
    return glue_refuse(g, "fmi2GetRealOutputDerivatives: not supported (maxOutputDerivativeOrder is 0)");
}

/* --- FMU state ------------------------------------------------------------------------ */

static const int MODES[] = {0, INSTANTIATED, INIT_MODE, STEP_MODE, STEP_FAILED, TERMINATED};

static unsigned glue_mode_code(int mode)
{
    for (unsigned i = 1; i < sizeof MODES / sizeof MODES[0]; ++i) {
        if (MODES[i] == mode) {
            return i;
        }
    }
    return 0;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2GetFMUstate", MASK_GetFMUstate)
    NEED(FMUstate != NULL, "fmi2GetFMUstate", "FMUstate is NULL");
    NEED(*FMUstate == NULL || s6d_glue_state_of(*FMUstate) != NULL, "fmi2GetFMUstate",
         "*FMUstate is not a state of ours");
    unsigned char *bytes;
    size_t size;
    int bounds;
    s6d_model_status ms = s6d_glue_save(g->model, S6D_FMU_GUID, g->time, glue_mode_code(g->mode), &bytes, &size, &bounds);
    if (bytes == NULL) {
        return bounds ? glue_refuse(g, "fmi2GetFMUstate: the state exceeds its bounds") : glue_finish(g, ms);
    }
    if (s6d_glue_store(FMUstate, bytes, size) != 0) {
        return glue_refuse(g, "fmi2GetFMUstate: out of memory");
    }
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    BEGIN("fmi2SetFMUstate", MASK_SetFMUstate)
    s6d_glue_state *s = s6d_glue_state_of(FMUstate);
    NEED(s != NULL, "fmi2SetFMUstate", "FMUstate is NULL or not a state of ours");
    s6d_state_header h;
    char why[512];
    if (s6d_state_parse(s->bytes, s->size, S6D_FMU_GUID, &h, g->records, why, sizeof why) != 0) {
        return glue_refuse(g, "fmi2SetFMUstate: state refused, nothing changed: %s", why);
    }
    fmi2Status st = glue_finish(g, s6d_model_load_state(g->model, g->records));
    if (st <= fmi2Warning) {
        g->time = h.time;
        g->mode = MODES[h.mode];
        g->wants_terminate = g->mode == STEP_FAILED;
    }
    return st;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2FreeFMUstate", MASK_FreeFMUstate)
    if (FMUstate == NULL || *FMUstate == NULL) {
        return fmi2OK;
    }
    NEED(s6d_glue_free_state(FMUstate) == 0, "fmi2FreeFMUstate", "not a state of ours");
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size)
{
    BEGIN("fmi2SerializedFMUstateSize", MASK_SerializeFMUstate)
    s6d_glue_state *s = s6d_glue_state_of(FMUstate);
    NEED(s != NULL && size != NULL, "fmi2SerializedFMUstateSize", "FMUstate or size is NULL or foreign");
    *size = s->size;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    BEGIN("fmi2SerializeFMUstate", MASK_SerializeFMUstate)
    s6d_glue_state *s = s6d_glue_state_of(FMUstate);
    NEED(s != NULL && serializedState != NULL, "fmi2SerializeFMUstate", "FMUstate or buffer is NULL or foreign");
    if (size < s->size) {
        return glue_refuse(g, "fmi2SerializeFMUstate: a buffer of %zu bytes, the state needs %zu", size, s->size);
    }
    memcpy(serializedState, s->bytes, s->size);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate)
{
    BEGIN("fmi2DeSerializeFMUstate", MASK_DeSerializeFMUstate)
    NEED(FMUstate != NULL && (serializedState != NULL || size == 0), "fmi2DeSerializeFMUstate",
         "FMUstate or serializedState is NULL");
    NEED(*FMUstate == NULL || s6d_glue_state_of(*FMUstate) != NULL, "fmi2DeSerializeFMUstate",
         "*FMUstate is not a state of ours");
    s6d_state_header h;
    char why[512];
    const unsigned char *bytes = (const unsigned char *)serializedState;
    if (s6d_state_parse(bytes, size, S6D_FMU_GUID, &h, g->records, why, sizeof why) != 0) {
        return glue_refuse(g, "fmi2DeSerializeFMUstate: state refused: %s", why);
    }
    unsigned char *copy = s6d_glue_copy(bytes, size);
    if (copy == NULL) {
        return glue_refuse(g, "fmi2DeSerializeFMUstate: out of memory for %zu bytes", size);
    }
    if (s6d_glue_store(FMUstate, copy, size) != 0) {
        return glue_refuse(g, "fmi2DeSerializeFMUstate: out of memory");
    }
    return fmi2OK;
}
