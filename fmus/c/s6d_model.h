/* The model hooks behind the FMI glue (docs/interfaces.md §1, §5).
 *
 * The FMI glue (s6d_fmi2.c, s6d_fmi3.c, over what they share in s6d_glue.c) owns
 * everything the standard prescribes: the entry points, the state machine (which call is
 * allowed in which state), argument checks, the GUID check, logging, the current time
 * and the FMU-state container (s6d_state.h). A model — the Python bootstrap that drives our pythonfmu slaves
 * (s6d_pymodel.c), a native C model, a test fixture — implements the hooks below and
 * sees no fmi2 type, so the same model sits behind an FMI 3.0 glue unchanged.
 *
 * Every hook returns an s6d_model_status; on S6D_MODEL_ERROR it has logged one line
 * naming the variable, the value or the rule through host->log. Value references are
 * the model description's; booleans are ints (0/1).
 */
#ifndef S6D_MODEL_H
#define S6D_MODEL_H

#include <stddef.h>

#include "s6d_state.h"

typedef enum {
    S6D_MODEL_OK = 0,
    S6D_MODEL_WARNING = 1,
    S6D_MODEL_DISCARD = 2,
    S6D_MODEL_ERROR = 3,
    S6D_MODEL_FATAL = 4
} s6d_model_status;

/* What the glue hands the model at instantiation; valid until s6d_model_free. */
typedef struct {
    void *glue;                /* opaque: the first argument of log */
    const char *instance_name;
    const char *resource_dir;  /* file-system path of the FMU's resources folder, NULL when the host
                                  gave none (NULL, empty or not a file: URI): a model that needs
                                  one refuses then; no native model reads it (docs/realtime.md §2) */
    int visible;
    void (*log)(void *glue, s6d_model_status status, const char *category, const char *message);
} s6d_host;

/* NULL on failure (after logging why). */
S6D_API void *s6d_model_instantiate(const s6d_host *host);
S6D_API void s6d_model_free(void *model);

S6D_API s6d_model_status s6d_model_setup(void *model, double start_time, int stop_defined, double stop_time);
S6D_API s6d_model_status s6d_model_enter_init(void *model);
S6D_API s6d_model_status s6d_model_exit_init(void *model);
S6D_API s6d_model_status s6d_model_terminate(void *model);
/* Back to the state right after instantiation (every variable at its start value). */
S6D_API s6d_model_status s6d_model_reset(void *model);

S6D_API s6d_model_status s6d_model_get_float64(void *model, const unsigned vr[], size_t n, double value[]);
S6D_API s6d_model_status s6d_model_set_float64(void *model, const unsigned vr[], size_t n, const double value[]);
S6D_API s6d_model_status s6d_model_get_int32(void *model, const unsigned vr[], size_t n, int value[]);
S6D_API s6d_model_status s6d_model_set_int32(void *model, const unsigned vr[], size_t n, const int value[]);
S6D_API s6d_model_status s6d_model_get_bool(void *model, const unsigned vr[], size_t n, int value[]);
S6D_API s6d_model_status s6d_model_set_bool(void *model, const unsigned vr[], size_t n, const int value[]);
/* The strings stay valid until the next call on this model. */
S6D_API s6d_model_status s6d_model_get_string(void *model, const unsigned vr[], size_t n, const char *value[]);
S6D_API s6d_model_status s6d_model_set_string(void *model, const unsigned vr[], size_t n, const char *const value[]);

/* One communication step [t, t + h): the glue has checked that t is the current time and
 * h finite and > 0; the model checks what it alone knows (a fixed sample time, a bound
 * on its internal sub-steps) and its outputs. */
S6D_API s6d_model_status s6d_model_do_step(void *model, double t, double h);

/* The model's part of an FMU state: its records, appended to `w`. */
S6D_API s6d_model_status s6d_model_save_state(void *model, s6d_state_writer *w);
/* Restore from the records of a state the glue has already checked (format, GUID, CRC).
 * The model checks every record against what it expects (names, types, shapes) BEFORE
 * it changes anything; on S6D_MODEL_ERROR nothing of it has changed. */
S6D_API s6d_model_status s6d_model_load_state(void *model, const s6d_state_records *records);

#endif /* S6D_MODEL_H */
