/* A native FMU's model: the hooks of s6d_model.h over a value table and one C algorithm.
 *
 * Each native FMU defines one s6d_native_class (fmus/c/models/): its variables, how to
 * build its algorithm from the parameter values (at the end of initialisation, as the
 * Python adapters build theirs), how to step it, and its state fields. s6d_native.c
 * does the rest the same way for every FMU: the value table and its checks, the outputs
 * published after each step, the FMU state (records fmu.* as the Python adapters write
 * them, then model.<field> for the algorithm's fields), restore without partial change.
 */
#ifndef S6D_NATIVE_H
#define S6D_NATIVE_H

#include <stddef.h>

#include "s6d_common.h"
#include "s6d_mem.h" /* first in a source FMU's unity file: every allocation after it is the host's */
#include "s6d_model.h"
#include "s6d_vartable.h"

typedef struct {
    const s6d_var *vars;
    size_t nvars;
    size_t (*size)(void);
    /* Build the algorithm from the table's parameters (start_time: fmi2SetupExperiment's). */
    int (*build)(void *alg, const s6d_table *t, double start_time, s6d_error *err);
    void (*release)(void *alg); /* what build allocated beyond `alg` itself (may be NULL) */
    /* The algorithm's outputs into the table (steps: the number of steps done). */
    void (*publish)(void *alg, s6d_table *t, long long steps);
    int (*step)(void *alg, s6d_table *t, double time, double h, long long steps, s6d_error *err);
    size_t (*fields)(void *alg, s6d_field *out, size_t cap);
    int (*check_state)(void *alg, s6d_error *err); /* after fields were loaded (may be NULL) */
    /* Build the algorithm of a restored state from its parameters and its records (what the
     * state carries instead of re-reading a file: the Trajectory's CSV table); NULL: build. */
    int (*build_state)(void *alg, const s6d_table *t, double start_time, const s6d_state_records *r, s6d_error *err);
} s6d_native_class;

/* Defined by the FMU's model file as `S6D_MODEL_CLASS s6d_native_class S6D_NATIVE_MODEL =
 * {…};` (static in a source FMU's single translation unit, where the model file comes
 * first: no global symbol but the FMI functions). */
#ifdef S6D_UNITY
#define S6D_MODEL_CLASS static const
#else
#define S6D_MODEL_CLASS const
extern const s6d_native_class S6D_NATIVE_MODEL;
#endif

#define S6D_NATIVE_MAX_FIELDS 32

/* Put `prefix` in front of the message in err (truncated at its end if need be). */
S6D_API void s6d_error_prefix(s6d_error *err, const char *prefix);

#endif /* S6D_NATIVE_H */
