/* What the FMI 2.0 and FMI 3.0 glues share (s6d_fmi2.c, s6d_fmi3.c): the instance, its
 * state machine, logging, the checks of the standard's arguments, the FMU-state objects a
 * host holds and the resources check. Each FMI file is a thin layer of entry points over
 * these functions, which see no fmi2/fmi3 type (shaped like Reference-FMUs'
 * src/fmi2Functions.c, src/fmi3Functions.c over their model.c).
 *
 * Statuses are ints with the FMI status codes, which are s6d_model_status's numbers in
 * both standards (0 OK, 1 warning, 2 discard, 3 error, 4 fatal): a layer returns them as
 * its fmi2Status / fmi3Status.
 *
 * An FMU state (fmi2FMUstate, fmi3FMUState: both void *) is an s6d_glue_state holding the
 * serialised bytes of s6d_state.h; in-memory and serialised states are the same bytes.
 */
#ifndef S6D_GLUE_H
#define S6D_GLUE_H

#include <stddef.h>
#include <stdint.h>

#include "s6d_common.h"
#include "s6d_mem.h"
#include "s6d_model.h"
#include "s6d_state.h"

/* The file in resources/ that names the FMU's GUID (FMI 3.0: its instantiation token):
 * read, when the host gives a readable resources folder, only to refuse another FMU's. */
#define S6D_GUID_FILE "fmu_guid.txt"

/* The instance's states, bits of a call's mask (FMI 2.0 §4.2.4; FMI 3.0 §2.3, §4.2, which
 * has no step failed), with docs/interfaces.md §1's error state. */
enum {
    S6D_GLUE_INSTANTIATED = 1 << 0,
    S6D_GLUE_INIT_MODE = 1 << 1,
    S6D_GLUE_STEP_MODE = 1 << 2,
    S6D_GLUE_STEP_FAILED = 1 << 3,
    S6D_GLUE_TERMINATED = 1 << 4,
    S6D_GLUE_ERROR_STATE = 1 << 5,
    S6D_GLUE_FATAL_STATE = 1 << 6
};

/* The layer's logger: writes one message (already escaped) of `status` for `instance`. */
typedef void (*s6d_glue_emit)(const void *ctx, const char *instance, int status, const char *category,
                              const char *message);

/* What differs between the standards, beyond the entry points' types (one static const a layer). */
typedef struct {
    uint32_t magic;          /* an instance of the other layer is not one of ours */
    const char *standard;    /* "FMI 2.0", in the state machine's messages */
    const char *after_error; /* the calls the error state accepts, for its message */
    char escape;             /* the character the logger reads specially, written twice */
    int has_step_failed;     /* FMI 2.0's step-failed state exists (a state may carry it) */
    s6d_glue_emit emit;
} s6d_glue_fmi;

typedef struct {
    uint32_t magic;
    const s6d_glue_fmi *fmi;
    const void *ctx; /* the layer's logger callbacks, emit's first argument */
    const char *guid;
    char *instance_name;
    char *resources;
    int logging_on;
    char **categories;
    size_t ncategories;
    int mode;
    int mode_before_error; /* the state an error left (a state taken in the error state carries it) */
    double time;
    int wants_terminate; /* FMI 2.0's fmi2Terminated status: after a discarded step */
    int stop_defined;    /* FMI 3.0: no step beyond stop_time (s6d_glue_step) */
    double stop_time;
    s6d_host host;
    s6d_mem_host mem; /* where this instance allocates (s6d_mem.h): set by every guarded call */
    void *model;
    s6d_state_records *records; /* scratch for reading a state: no allocation at set time */
} s6d_glue_core;

typedef struct {
    uint32_t magic;
    unsigned char *bytes;
    size_t size;
} s6d_glue_state;

/* --- the instance ---------------------------------------------------------------------- */

/* Fill the zeroed core `g` of the layer `fmi` (allocated from `mem`, where the instance
 * allocates from then on) and instantiate the model: 0 and state Instantiated; -1 after
 * logging why (out of memory, the resources are another FMU's, a static-memory build's
 * one instance lives), the core closed. `resources` (a path, or NULL: none) is taken. */
S6D_API int s6d_glue_open(s6d_glue_core *g, const s6d_glue_fmi *fmi, const void *ctx, const s6d_mem_host *mem,
                          const char *call, const char *name, char *resources, const char *guid, int visible,
                          int logging_on);
/* Free the model and what the core holds; the core is then no instance (its storage is the caller's). */
S6D_API void s6d_glue_close(s6d_glue_core *g);
/* The instance at p, or NULL for NULL or a pointer that is not one of this layer's. */
S6D_API s6d_glue_core *s6d_glue_core_of(void *p, const s6d_glue_fmi *fmi);

/* "file:///a/b%20c/" → "/a/b c" (Windows: "file:///C:/a" → "C:/a"; new string), NULL if not a file URI. */
S6D_API char *s6d_glue_uri_to_path(const char *uri);
/* The folder of FMI 3.0's resourcePath (a path with a trailing separator), as a new string. */
S6D_API char *s6d_glue_resource_dir(const char *path);
/* The resources folder of the host's location (FMI 2.0: a URI, `uri` 1; FMI 3.0: a path)
 * as a new string in *path, or NULL when there is none to read — NULL, empty, not a file:
 * URI: no native FMU needs one (docs/realtime.md §2). 0, or -1 when out of memory. */
S6D_API int s6d_glue_resource_location(const char *location, int uri, char **path);

/* --- logging --------------------------------------------------------------------------- */

/* `msg` escaped for the logger and written through fmi->emit (before any instance exists too). */
S6D_API void s6d_glue_raw_log(const s6d_glue_fmi *fmi, const void *ctx, const char *instance, int status,
                              const char *category, const char *msg);
/* A line of `status`; an OK one only when logging is on for `category` (SetDebugLogging). */
S6D_API void s6d_glue_log(s6d_glue_core *g, int status, const char *category, const char *fmt, ...);
/* The model's log (s6d_host.log; `glue` is the core). */
S6D_API void s6d_glue_model_log(void *glue, s6d_model_status status, const char *category, const char *message);
/* SetDebugLogging: logging on or off, for these categories (none: every one). */
S6D_API int s6d_glue_set_logging(s6d_glue_core *g, const char *call, int logging_on, size_t n,
                                 const char *const categories[]);

/* --- the state machine ----------------------------------------------------------------- */

/* 1 if `call` is allowed in the instance's state (a bit of `mask`); else the error's log
 * line naming the call, the state and `why` (may be NULL), and the error state. */
S6D_API int s6d_glue_allowed(s6d_glue_core *g, int mask, const char *call, const char *why);
/* An argument error: logged (printf format), the error state, the error status. */
S6D_API int s6d_glue_refuse(s6d_glue_core *g, const char *fmt, ...);
/* The model's status as the call's: an error puts the instance into the error state. */
S6D_API int s6d_glue_finish(s6d_glue_core *g, s6d_model_status st);
/* The model's status of a transition; the instance enters `mode` when it is OK or a warning. */
S6D_API int s6d_glue_move(s6d_glue_core *g, s6d_model_status st, int mode);
/* Reset: the model back to its start, the instance Instantiated at time 0. */
S6D_API int s6d_glue_reset(s6d_glue_core *g);

/* The one guard that opens every entry point: the instance `g` of `arg`, in a state of `mask`. */
#define S6D_GLUE_BEGIN(g, fmi, arg, call, mask, why, error)                                                        \
    s6d_glue_core *g = s6d_glue_core_of((arg), (fmi));                                                             \
    if (g == NULL || !s6d_glue_allowed(g, (mask), (call), (why))) {                                                \
        return (error);                                                                                            \
    }

/* Refuse the call unless `cond` holds: "<call>: <what>". */
#define S6D_GLUE_NEED(g, cond, call, what)                                                                         \
    do {                                                                                                           \
        if (!(cond)) {                                                                                             \
            return s6d_glue_refuse((g), "%s: %s", (call), (what));                                                 \
        }                                                                                                          \
    } while (0)

/* --- time ------------------------------------------------------------------------------ */

/* Checks the experiment's tolerance, start and stop times, then hands them to the model
 * (the caller keeps the start time when it is accepted). */
S6D_API int s6d_glue_setup(s6d_glue_core *g, const char *call, int tolerance_defined, double tolerance,
                           double start_time, int stop_defined, double stop_time);
/* One communication step [t, t + h): checks h, that t is the current time (and, with a stop
 * time, that t + h does not pass it), steps the model; the time is t + h when it is OK or a warning. */
S6D_API int s6d_glue_step(s6d_glue_core *g, const char *call, double t, double h);

/* --- FMU state (`arg`: the FMU-state argument's name in the standard, for messages) ------ */

/* Save the instance into *slot (a new state, or the one there overwritten). */
S6D_API int s6d_glue_get_state(s6d_glue_core *g, const char *call, const char *arg, void **slot);
/* Restore the instance from the state p; nothing changes when it is refused. */
S6D_API int s6d_glue_set_state(s6d_glue_core *g, const char *call, const char *arg, void *p);
S6D_API int s6d_glue_free_fmu_state(s6d_glue_core *g, const char *call, void **slot);
S6D_API int s6d_glue_state_size(s6d_glue_core *g, const char *call, const char *arg, void *p, size_t *size);
S6D_API int s6d_glue_serialize(s6d_glue_core *g, const char *call, const char *arg, void *p, void *buffer,
                               size_t size);
/* A state of ours in *slot from `size` serialised bytes, checked first. */
S6D_API int s6d_glue_deserialize(s6d_glue_core *g, const char *call, const char *arg, const void *bytes, size_t size,
                                 void **slot);

/* The state object at p, or NULL for NULL or a pointer that is not one of ours. */
S6D_API s6d_glue_state *s6d_glue_state_of(void *p);
/* Put `bytes` (taken) into *slot: a new state, or the one there overwritten. 0 ok, -1 out of memory. */
S6D_API int s6d_glue_store(void **slot, unsigned char *bytes, size_t size);
/* Free *slot and set it NULL; -1 (nothing freed) when it is not one of ours. */
S6D_API int s6d_glue_free_state(void **slot);
/* A copy of `size` bytes (NULL when out of memory). */
S6D_API unsigned char *s6d_glue_copy(const void *bytes, size_t size);

/* The model's state as bytes: header (guid, time, mode code), the model's records, CRC.
 * Returns the model's status; S6D_MODEL_ERROR with *bytes NULL when the state exceeds its
 * bounds (`bounds` is then set to 1). */
S6D_API s6d_model_status s6d_glue_save(void *model, const char *guid, double time, unsigned mode_code,
                                       unsigned char **bytes, size_t *size, int *bounds);

/* 0 when `resources` holds an fmu_guid.txt naming another GUID than `guid` (what it says
 * in `found`); 1 otherwise — no folder, no readable file (the GUID is compiled in), or
 * built with S6D_NO_FILE_SYSTEM (no file is opened). */
S6D_API int s6d_glue_resources_are_ours(const char *resources, const char *guid, char *found, size_t nfound);

#endif /* S6D_GLUE_H */
