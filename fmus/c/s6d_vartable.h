/* The value table of a native FMU: every variable by value reference, checked on set.
 *
 * The C twin of fmus/adapters/base.py's value table: the same variables (the build
 * writes them from the Python adapter into <Model>_vars.h), the same rules and messages —
 * an output cannot be set, a parameter only before initialisation ends, a Real must be
 * finite, min/max hold — so a host sees the same FMU whichever kind it loads.
 */
#ifndef S6D_VARTABLE_H
#define S6D_VARTABLE_H

#include <stddef.h>

#include "s6d_common.h"
#include "s6d_model.h"

typedef enum { S6D_VAR_REAL = 1, S6D_VAR_INTEGER = 2, S6D_VAR_BOOLEAN = 3, S6D_VAR_STRING = 4 } s6d_var_type;
typedef enum { S6D_CAUS_PARAMETER = 1, S6D_CAUS_INPUT = 2, S6D_CAUS_OUTPUT = 3 } s6d_var_causality;

typedef struct {
    const char *name;
    s6d_var_type type;
    s6d_var_causality causality;
    double start;           /* Real, Integer, Boolean */
    const char *start_text; /* String */
    int has_min, has_max;
    double min, max;
} s6d_var;

/* The longest String value a host may set (a parameter_overrides text, a file path). */
#define S6D_MAX_STRING 65536

typedef struct {
    const s6d_var *vars;
    size_t n;
    double *num; /* Real, Integer and Boolean values (an Integer or Boolean is exact in a double) */
    char **str;  /* String values (NULL for other types) */
    int fixed;   /* parameters can no longer be set (initialisation has ended) */
} s6d_table;

S6D_API int s6d_table_init(s6d_table *t, const s6d_var *vars, size_t n);
S6D_API void s6d_table_free(s6d_table *t);
S6D_API void s6d_table_reset(s6d_table *t);
/* A deep copy (for a state that may be refused); 0 ok, -1 out of memory. */
S6D_API int s6d_table_copy(s6d_table *dst, const s6d_table *src);
/* 1 when both tables hold the same parameter values. */
S6D_API int s6d_table_same_parameters(const s6d_table *a, const s6d_table *b);

S6D_API s6d_model_status s6d_table_get(const s6d_table *t, const s6d_host *h, s6d_var_type type, const unsigned vr[],
                                       size_t n, double value[]);
S6D_API s6d_model_status s6d_table_set(s6d_table *t, const s6d_host *h, s6d_var_type type, const unsigned vr[],
                                       size_t n, const double value[]);
S6D_API s6d_model_status s6d_table_get_string(const s6d_table *t, const s6d_host *h, const unsigned vr[], size_t n,
                                              const char *value[]);
S6D_API s6d_model_status s6d_table_set_string(s6d_table *t, const s6d_host *h, const unsigned vr[], size_t n,
                                              const char *const value[]);

/* Check one value as a set would (the rules above); 0 ok, else a message in `err`. */
S6D_API int s6d_table_check(const s6d_table *t, unsigned vr, double value, s6d_error *err);

/* The table's part of an FMU state (records fmu.real, fmu.integer, fmu.boolean,
 * fmu.string_<vr>), the same records as the Python adapters write. */
S6D_API int s6d_table_save(const s6d_table *t, s6d_state_writer *w);
/* Load those records into `t` (a copy of the instance's table), every value checked. */
S6D_API int s6d_table_load(s6d_table *t, const s6d_state_records *r, s6d_error *err);

#endif /* S6D_VARTABLE_H */
