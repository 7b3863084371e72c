/* What the FMI 2.0 and FMI 3.0 glues share (s6d_glue.h). */
#include "s6d_glue.h"

#include "s6d_mem.h"

#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define GLUE_STATE_MAGIC 0x53364453u /* "S6DS" */
#define GLUE_DEAD_MAGIC 0xdeadbeefu
/* |t − current time| above this many times max(|current time|, h) is another time. */
#define GLUE_TIME_TOLERANCE 1e-9

S6D_API s6d_glue_state *s6d_glue_state_of(void *p)
{
    s6d_glue_state *s = p;
    return (s != NULL && s->magic == GLUE_STATE_MAGIC) ? s : NULL;
}

S6D_API int s6d_glue_store(void **slot, unsigned char *bytes, size_t size)
{
    s6d_glue_state *s = s6d_glue_state_of(*slot);
    if (s == NULL) {
        s = s6d_mem_alloc(sizeof *s);
        if (s == NULL) {
            s6d_mem_free(bytes);
            return -1;
        }
        s->magic = GLUE_STATE_MAGIC;
        *slot = s;
    } else {
        s6d_mem_free(s->bytes);
    }
    s->bytes = bytes;
    s->size = size;
    return 0;
}

S6D_API int s6d_glue_free_state(void **slot)
{
    s6d_glue_state *s = s6d_glue_state_of(*slot);
    if (s == NULL) {
        return -1;
    }
    s6d_mem_free(s->bytes);
    s->magic = GLUE_DEAD_MAGIC;
    s6d_mem_free(s);
    *slot = NULL;
    return 0;
}

S6D_API unsigned char *s6d_glue_copy(const void *bytes, size_t size)
{
    unsigned char *copy = s6d_mem_alloc(size ? size : 1);
    if (copy != NULL && size > 0) {
        memcpy(copy, bytes, size);
    }
    return copy;
}

S6D_API s6d_model_status s6d_glue_save(void *model, const char *guid, double time, unsigned mode_code,
                                       unsigned char **bytes, size_t *size, int *bounds)
{
    s6d_state_header h;
    s6d_state_writer w;
    snprintf(h.guid, sizeof h.guid, "%s", guid);
    h.time = time;
    h.mode = mode_code;
    *bytes = NULL;
    *bounds = 0;
    s6d_state_begin(&w, &h);
    s6d_model_status st = s6d_model_save_state(model, &w);
    if (st >= S6D_MODEL_ERROR || s6d_state_end(&w) != 0) {
        *bounds = st < S6D_MODEL_ERROR;
        s6d_state_writer_free(&w);
        return st >= S6D_MODEL_ERROR ? st : S6D_MODEL_ERROR;
    }
    *bytes = w.buf;
    *size = w.len;
    return st;
}

S6D_API int s6d_glue_resources_are_ours(const char *resources, const char *guid, char *found, size_t nfound)
{
    snprintf(found, nfound, "no readable %s", S6D_GUID_FILE);
#ifdef S6D_NO_FILE_SYSTEM
    (void)resources, (void)guid;
    return 1;
#else
    char path[4096], line[256] = {0};
    if (resources == NULL || snprintf(path, sizeof path, "%s/%s", resources, S6D_GUID_FILE) >= (int)sizeof path) {
        return 1; /* no folder (or none this check can name): nothing of another FMU's */
    }
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        return 1; /* the GUID is compiled in: the file is only a guard against another FMU's */
    }
    char *r = fgets(line, sizeof line, f);
    fclose(f);
    if (r == NULL) {
        return 1;
    }
    line[strcspn(line, "\r\n")] = '\0';
    snprintf(found, nfound, "%s", line);
    return strcmp(line, guid) == 0;
#endif
}

/* --- the instance ---------------------------------------------------------------------- */

S6D_API s6d_glue_core *s6d_glue_core_of(void *p, const s6d_glue_fmi *fmi)
{
    s6d_glue_core *g = p;
    return (g != NULL && g->magic == fmi->magic) ? g : NULL;
}

#ifdef S6D_STATIC_MEMORY
static int glue_live_instances; /* a static-memory build has one instance at a time */
#endif

/* Refuse a second instance of a static-memory build (0: this one may live). */
static int glue_claim_static(void)
{
#ifdef S6D_STATIC_MEMORY
    if (glue_live_instances > 0) {
        return -1;
    }
    glue_live_instances = 1;
#endif
    return 0;
}

S6D_API int s6d_glue_open(s6d_glue_core *g, const s6d_glue_fmi *fmi, const void *ctx, const s6d_mem_host *mem,
                          const char *call, const char *name, char *resources, const char *guid, int visible,
                          int logging_on)
{
    g->magic = fmi->magic;
    g->fmi = fmi;
    g->ctx = ctx;
    g->guid = guid;
    g->mem = *mem;
    g->instance_name = (char *)s6d_glue_copy(name, strlen(name) + 1);
    g->resources = resources;
    g->records = s6d_mem_alloc(sizeof *g->records);
    g->logging_on = logging_on ? 1 : 0;
    if (g->instance_name == NULL || g->records == NULL) {
        s6d_glue_raw_log(fmi, ctx, name, S6D_MODEL_ERROR, "logStatusError", "out of memory");
        s6d_glue_close(g);
        return -1;
    }
    char found[300];
    if (!s6d_glue_resources_are_ours(g->resources, guid, found, sizeof found)) {
        s6d_glue_log(g, S6D_MODEL_ERROR, "logStatusError", "%s: the resources at %s are not this FMU's "
                     "(%s says %s, this binary is %s)", call, g->resources, S6D_GUID_FILE, found, guid);
        s6d_glue_close(g);
        return -1;
    }
    if (glue_claim_static() != 0) {
        s6d_glue_log(g, S6D_MODEL_ERROR, "logStatusError", "%s: this static-memory build (S6D_STATIC_MEMORY) has "
                     "one instance at a time, and one lives", call);
        s6d_glue_close(g);
        return -1;
    }
    g->host = (s6d_host){g, g->instance_name, g->resources, visible ? 1 : 0, s6d_glue_model_log};
    g->model = s6d_model_instantiate(&g->host);
    g->mode = S6D_GLUE_INSTANTIATED; /* the static claim is released by close */
    if (g->model == NULL) {
        s6d_glue_close(g);
        return -1;
    }
    return 0;
}

static void glue_free_categories(s6d_glue_core *g)
{
    for (size_t i = 0; i < g->ncategories; ++i) {
        s6d_mem_free(g->categories[i]);
    }
    s6d_mem_free(g->categories);
    g->categories = NULL;
    g->ncategories = 0;
}

S6D_API void s6d_glue_close(s6d_glue_core *g)
{
    if (g->model != NULL) {
        s6d_model_free(g->model);
        g->model = NULL;
    }
    glue_free_categories(g);
    s6d_mem_free(g->instance_name);
    s6d_mem_free(g->resources);
    s6d_mem_free(g->records);
    g->instance_name = g->resources = NULL;
    g->records = NULL;
#ifdef S6D_STATIC_MEMORY
    if (g->mode != 0) {
        glue_live_instances = 0;
    }
#endif
    g->mode = 0;
    g->magic = GLUE_DEAD_MAGIC;
}

static int glue_hexval(char ch)
{
    if (ch >= '0' && ch <= '9') return ch - '0';
    if (ch >= 'a' && ch <= 'f') return ch - 'a' + 10;
    if (ch >= 'A' && ch <= 'F') return ch - 'A' + 10;
    return -1;
}

/* The path after "file://" (or "file:", or "file://localhost"), or NULL. */
static const char *glue_uri_path(const char *uri)
{
    if (strncmp(uri, "file://", 7) == 0) {
        uri += 7;
        return strncmp(uri, "localhost/", 10) == 0 ? uri + 9 : uri;
    }
    return strncmp(uri, "file:", 5) == 0 ? uri + 5 : NULL;
}

S6D_API char *s6d_glue_uri_to_path(const char *uri)
{
    const char *p = glue_uri_path(uri);
    if (p == NULL) {
        return NULL;
    }
    size_t n = strlen(p);
    char *out = s6d_mem_alloc(n + 1);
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

S6D_API char *s6d_glue_resource_dir(const char *path)
{
    size_t n = strlen(path);
    while (n > 1 && (path[n - 1] == '/' || path[n - 1] == '\\')) {
        --n;
    }
    char *out = s6d_mem_alloc(n + 1);
    if (out != NULL) {
        memcpy(out, path, n);
        out[n] = '\0';
    }
    return out;
}

S6D_API int s6d_glue_resource_location(const char *location, int uri, char **path)
{
    *path = NULL;
    if (location == NULL || location[0] == '\0' || (uri && glue_uri_path(location) == NULL)) {
        return 0;
    }
    *path = uri ? s6d_glue_uri_to_path(location) : s6d_glue_resource_dir(location);
    return *path == NULL ? -1 : 0;
}

/* --- logging --------------------------------------------------------------------------- */

S6D_API void s6d_glue_raw_log(const s6d_glue_fmi *fmi, const void *ctx, const char *instance, int status,
                              const char *category, const char *msg)
{
    char esc[2048];
    size_t j = 0;
    for (const char *p = msg; *p && j + 2 < sizeof esc; ++p) {
        esc[j++] = *p;
        if (*p == fmi->escape) {
            esc[j++] = fmi->escape;
        }
    }
    esc[j] = '\0';
    fmi->emit(ctx, instance ? instance : "", status, category ? category : "", esc);
}

static int glue_category_on(const s6d_glue_core *g, const char *category)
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

static void glue_vlog(s6d_glue_core *g, int status, const char *category, const char *fmt, va_list ap)
{
    char msg[1024];
    vsnprintf(msg, sizeof msg, fmt, ap);
    s6d_glue_raw_log(g->fmi, g->ctx, g->instance_name, status, category, msg);
}

S6D_API void s6d_glue_log(s6d_glue_core *g, int status, const char *category, const char *fmt, ...)
{
    if (status == S6D_MODEL_OK && !glue_category_on(g, category)) {
        return;
    }
    va_list ap;
    va_start(ap, fmt);
    glue_vlog(g, status, category, fmt, ap);
    va_end(ap);
}

S6D_API void s6d_glue_model_log(void *glue, s6d_model_status status, const char *category, const char *message)
{
    int st = (status >= S6D_MODEL_OK && status <= S6D_MODEL_FATAL) ? (int)status : S6D_MODEL_ERROR;
    s6d_glue_log(glue, st, category, "%s", message);
}

S6D_API int s6d_glue_set_logging(s6d_glue_core *g, const char *call, int logging_on, size_t n,
                                 const char *const categories[])
{
    S6D_GLUE_NEED(g, n == 0 || categories != NULL, call, "categories is NULL");
    glue_free_categories(g);
    g->logging_on = logging_on ? 1 : 0;
    if (n > 0) {
        g->categories = s6d_mem_calloc(n, sizeof *g->categories);
        for (size_t i = 0; g->categories != NULL && i < n; ++i) {
            if (categories[i] != NULL && (g->categories[g->ncategories] = s6d_mem_alloc(strlen(categories[i]) + 1))) {
                strcpy(g->categories[g->ncategories++], categories[i]);
            }
        }
    }
    return S6D_MODEL_OK;
}

/* --- the state machine ----------------------------------------------------------------- */

static const char *glue_mode_name(int mode)
{
    switch (mode) {
    case S6D_GLUE_INSTANTIATED: return "instantiated";
    case S6D_GLUE_INIT_MODE: return "initialization mode";
    case S6D_GLUE_STEP_MODE: return "step mode";
    case S6D_GLUE_STEP_FAILED: return "step failed";
    case S6D_GLUE_TERMINATED: return "terminated";
    case S6D_GLUE_ERROR_STATE: return "error";
    case S6D_GLUE_FATAL_STATE: return "fatal";
    }
    return "unknown";
}

/* The error state (or the fatal one), remembering the state it left. */
static void glue_enter_error(s6d_glue_core *g, int mode)
{
    if (g->mode != S6D_GLUE_ERROR_STATE && g->mode != S6D_GLUE_FATAL_STATE) {
        g->mode_before_error = g->mode;
    }
    if (g->mode != S6D_GLUE_FATAL_STATE) {
        g->mode = mode;
    }
}

S6D_API int s6d_glue_allowed(s6d_glue_core *g, int mask, const char *call, const char *why)
{
    s6d_mem_use(&g->mem);
    if (g->mode & mask) {
        return 1;
    }
    s6d_glue_log(g, S6D_MODEL_ERROR, "logStatusError", "%s: not allowed in state '%s' (%s state machine%s%s)%s%s",
                 call, glue_mode_name(g->mode), g->fmi->standard, why ? ": " : "", why ? why : "",
                 g->mode == S6D_GLUE_ERROR_STATE ? "; after an error only " : "",
                 g->mode == S6D_GLUE_ERROR_STATE ? g->fmi->after_error : "");
    glue_enter_error(g, S6D_GLUE_ERROR_STATE);
    return 0;
}

S6D_API int s6d_glue_refuse(s6d_glue_core *g, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    glue_vlog(g, S6D_MODEL_ERROR, "logStatusError", fmt, ap);
    va_end(ap);
    glue_enter_error(g, S6D_GLUE_ERROR_STATE);
    return S6D_MODEL_ERROR;
}

S6D_API int s6d_glue_finish(s6d_glue_core *g, s6d_model_status st)
{
    switch (st) {
    case S6D_MODEL_OK:
    case S6D_MODEL_WARNING:
    case S6D_MODEL_DISCARD: return st;
    case S6D_MODEL_FATAL: glue_enter_error(g, S6D_GLUE_FATAL_STATE); return st;
    case S6D_MODEL_ERROR: break;
    }
    glue_enter_error(g, S6D_GLUE_ERROR_STATE);
    return S6D_MODEL_ERROR;
}

S6D_API int s6d_glue_move(s6d_glue_core *g, s6d_model_status st, int mode)
{
    int status = s6d_glue_finish(g, st);
    if (status <= S6D_MODEL_WARNING) {
        g->mode = mode;
    }
    return status;
}

S6D_API int s6d_glue_reset(s6d_glue_core *g)
{
    int status = s6d_glue_move(g, s6d_model_reset(g->model), S6D_GLUE_INSTANTIATED);
    if (status <= S6D_MODEL_WARNING) {
        g->time = 0.0;
        g->wants_terminate = 0;
        g->stop_defined = 0;
    }
    return status;
}

/* --- time ------------------------------------------------------------------------------ */

S6D_API int s6d_glue_setup(s6d_glue_core *g, const char *call, int tolerance_defined, double tolerance,
                           double start_time, int stop_defined, double stop_time)
{
    if (tolerance_defined && !(isfinite(tolerance) && tolerance >= 0)) {
        return s6d_glue_refuse(g, "%s: tolerance = %g must be finite and >= 0", call, tolerance);
    }
    if (!(isfinite(start_time) && start_time >= 0)) {
        return s6d_glue_refuse(g, "%s: startTime = %g must be finite and >= 0", call, start_time);
    }
    if (stop_defined && !(isfinite(stop_time) && stop_time >= start_time)) {
        return s6d_glue_refuse(g, "%s: stopTime = %g must be finite and >= startTime = %g", call, stop_time,
                               start_time);
    }
    return s6d_glue_finish(g, s6d_model_setup(g->model, start_time, stop_defined ? 1 : 0, stop_time));
}

S6D_API int s6d_glue_step(s6d_glue_core *g, const char *call, double t, double h)
{
    if (!(isfinite(h) && h > 0)) {
        return s6d_glue_refuse(g, "%s: communicationStepSize = %g must be finite and > 0", call, h);
    }
    if (!isfinite(t) || fabs(t - g->time) > GLUE_TIME_TOLERANCE * fmax(fabs(g->time), h)) {
        return s6d_glue_refuse(g, "%s: currentCommunicationPoint = %.17g is not the instance's current time %.17g",
                               call, t, g->time);
    }
    if (!(t + h > t)) { /* docs/limits.md §5: a step that does not advance time is no step */
        return s6d_glue_refuse(g, "%s: communicationStepSize = %.17g does not advance currentCommunicationPoint = %.17g "
                               "(t + h == t in double precision)", call, h, t);
    }
    if (g->stop_defined && t + h > g->stop_time + GLUE_TIME_TOLERANCE * fmax(fabs(g->stop_time), h)) {
        return s6d_glue_refuse(g, "%s: the step to %.17g passes stopTime = %.17g", call, t + h, g->stop_time);
    }
    int status = s6d_glue_finish(g, s6d_model_do_step(g->model, t, h));
    if (status <= S6D_MODEL_WARNING) {
        g->time = t + h;
    }
    return status;
}

/* --- FMU state ------------------------------------------------------------------------- */

/* The container's mode codes (s6d_state.h); 4 (step failed) only where the standard has it. */
static const int GLUE_MODES[] = {0, S6D_GLUE_INSTANTIATED, S6D_GLUE_INIT_MODE, S6D_GLUE_STEP_MODE,
                                 S6D_GLUE_STEP_FAILED, S6D_GLUE_TERMINATED};

static unsigned glue_mode_code(int mode)
{
    for (unsigned i = 1; i < sizeof GLUE_MODES / sizeof GLUE_MODES[0]; ++i) {
        if (GLUE_MODES[i] == mode) {
            return i;
        }
    }
    return 0;
}

S6D_API int s6d_glue_get_state(s6d_glue_core *g, const char *call, const char *arg, void **slot)
{
    if (slot == NULL) {
        return s6d_glue_refuse(g, "%s: %s is NULL", call, arg);
    }
    if (*slot != NULL && s6d_glue_state_of(*slot) == NULL) {
        return s6d_glue_refuse(g, "%s: *%s is not a state of ours", call, arg);
    }
    unsigned char *bytes;
    size_t size;
    int bounds;
    int mode = g->mode == S6D_GLUE_ERROR_STATE ? g->mode_before_error : g->mode; /* for debugging: where it was */
    s6d_model_status ms = s6d_glue_save(g->model, g->guid, g->time, glue_mode_code(mode), &bytes, &size, &bounds);
    if (bytes == NULL) {
        return bounds ? s6d_glue_refuse(g, "%s: the state exceeds its bounds", call) : s6d_glue_finish(g, ms);
    }
    if (s6d_glue_store(slot, bytes, size) != 0) {
        return s6d_glue_refuse(g, "%s: out of memory", call);
    }
    return S6D_MODEL_OK;
}

/* A state's mode and time against what the instance would continue from (docs/limits.md §6):
 * a state in step mode (or step failed) carries a model (fmu.has_model = 1), its time is >= 0
 * and its step count (fmu.steps) >= 0. The CRC proves the bytes arrived, not that the mode
 * fits the records: a state taken while Instantiated, patched to step mode, would step a
 * model that does not exist. */
static int glue_mode_conflict(const s6d_state_records *r, const s6d_state_header *h, char *why, size_t nwhy)
{
    const int mode = GLUE_MODES[h->mode];
    const s6d_record *has_model = s6d_state_find(r, "fmu.has_model"), *steps = s6d_state_find(r, "fmu.steps");
    if (!(h->time >= 0.0)) {
        snprintf(why, nwhy, "time = %.17g s is negative", h->time);
        return -1;
    }
    if (steps != NULL && steps->type == S6D_REC_I64 && steps->nbytes == 8 && s6d_record_i64(steps, 0) < 0) {
        snprintf(why, nwhy, "fmu.steps = %lld is negative", (long long)s6d_record_i64(steps, 0));
        return -1;
    }
    /* a model whose state has no fmu.has_model record (the Python model's) checks its own */
    if (has_model != NULL && (mode == S6D_GLUE_STEP_MODE || mode == S6D_GLUE_STEP_FAILED)) {
        if (has_model->type != S6D_REC_U8 || has_model->nbytes != 1) {
            snprintf(why, nwhy, "mode %u (%s) needs the record fmu.has_model (one u8)", h->mode, glue_mode_name(mode));
            return -1;
        }
        if (has_model->data[0] == 0) {
            snprintf(why, nwhy, "mode %u (%s) with fmu.has_model = 0: a state in step mode carries a model",
                     h->mode, glue_mode_name(mode));
            return -1;
        }
    }
    return 0;
}

S6D_API int s6d_glue_set_state(s6d_glue_core *g, const char *call, const char *arg, void *p)
{
    s6d_glue_state *s = s6d_glue_state_of(p);
    if (s == NULL) {
        return s6d_glue_refuse(g, "%s: %s is NULL or not a state of ours", call, arg);
    }
    s6d_state_header h;
    char why[512];
    if (s6d_state_parse(s->bytes, s->size, g->guid, &h, g->records, why, sizeof why) != 0) {
        return s6d_glue_refuse(g, "%s: state refused, nothing changed: %s", call, why);
    }
    if (GLUE_MODES[h.mode] == S6D_GLUE_STEP_FAILED && !g->fmi->has_step_failed) {
        return s6d_glue_refuse(g, "%s: state refused, nothing changed: mode %u (step failed) is no state of an %s "
                               "instance", call, h.mode, g->fmi->standard);
    }
    if (glue_mode_conflict(g->records, &h, why, sizeof why) != 0) {
        return s6d_glue_refuse(g, "%s: FMU state refused, nothing changed: %s", call, why);
    }
    g->records->mode = h.mode;
    int status = s6d_glue_finish(g, s6d_model_load_state(g->model, g->records));
    if (status <= S6D_MODEL_WARNING) {
        g->time = h.time;
        g->mode = GLUE_MODES[h.mode];
        g->wants_terminate = g->mode == S6D_GLUE_STEP_FAILED;
    }
    return status;
}

S6D_API int s6d_glue_free_fmu_state(s6d_glue_core *g, const char *call, void **slot)
{
    if (slot == NULL || *slot == NULL) {
        return S6D_MODEL_OK;
    }
    S6D_GLUE_NEED(g, s6d_glue_free_state(slot) == 0, call, "not a state of ours");
    return S6D_MODEL_OK;
}

S6D_API int s6d_glue_state_size(s6d_glue_core *g, const char *call, const char *arg, void *p, size_t *size)
{
    s6d_glue_state *s = s6d_glue_state_of(p);
    if (s == NULL || size == NULL) {
        return s6d_glue_refuse(g, "%s: %s or size is NULL or foreign", call, arg);
    }
    *size = s->size;
    return S6D_MODEL_OK;
}

S6D_API int s6d_glue_serialize(s6d_glue_core *g, const char *call, const char *arg, void *p, void *buffer,
                               size_t size)
{
    s6d_glue_state *s = s6d_glue_state_of(p);
    if (s == NULL || buffer == NULL) {
        return s6d_glue_refuse(g, "%s: %s or buffer is NULL or foreign", call, arg);
    }
    if (size < s->size) {
        return s6d_glue_refuse(g, "%s: a buffer of %zu bytes, the state needs %zu", call, size, s->size);
    }
    memcpy(buffer, s->bytes, s->size);
    return S6D_MODEL_OK;
}

S6D_API int s6d_glue_deserialize(s6d_glue_core *g, const char *call, const char *arg, const void *bytes, size_t size,
                                 void **slot)
{
    if (slot == NULL || (bytes == NULL && size > 0)) {
        return s6d_glue_refuse(g, "%s: %s or serializedState is NULL", call, arg);
    }
    if (*slot != NULL && s6d_glue_state_of(*slot) == NULL) {
        return s6d_glue_refuse(g, "%s: *%s is not a state of ours", call, arg);
    }
    s6d_state_header h;
    char why[512];
    if (s6d_state_parse(bytes, size, g->guid, &h, g->records, why, sizeof why) != 0) {
        return s6d_glue_refuse(g, "%s: state refused: %s", call, why);
    }
    unsigned char *copy = s6d_glue_copy(bytes, size);
    if (copy == NULL) {
        return s6d_glue_refuse(g, "%s: out of memory for %zu bytes", call, size);
    }
    if (s6d_glue_store(slot, copy, size) != 0) {
        return s6d_glue_refuse(g, "%s: out of memory", call);
    }
    return S6D_MODEL_OK;
}
