/* The value table of a native FMU (s6d_vartable.h). */
#include "s6d_vartable.h"

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "s6d_format.h"

static const char *TYPE_NAMES[] = {"", "Real", "Integer", "Boolean", "String"};

static void table_fail(s6d_error *err, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err->msg, sizeof err->msg, fmt, ap);
    va_end(ap);
}

static s6d_model_status table_say(const s6d_host *h, const s6d_error *err)
{
    h->log(h->glue, S6D_MODEL_ERROR, "logStatusError", err->msg);
    return S6D_MODEL_ERROR;
}

/* A value as Python's repr writes it: an Integer as an int, a Real as a float. */
static void table_value_text(const s6d_var *v, double x, char out[S6D_FORMAT_MAX])
{
    if (v->type == S6D_VAR_REAL) {
        s6d_format_repr(x, out);
    } else if (v->type == S6D_VAR_BOOLEAN) {
        snprintf(out, S6D_FORMAT_MAX, "%s", x != 0 ? "True" : "False");
    } else {
        snprintf(out, S6D_FORMAT_MAX, "%.0f", x);
    }
}

/* strlen bounded by max + 1 (C99 has no strnlen). */
static size_t table_bounded_len(const char *s, size_t max)
{
    size_t n = 0;
    while (n <= max && s[n] != '\0') {
        ++n;
    }
    return n;
}

static char *table_dup_text(const char *s)
{
    size_t n = strlen(s);
    char *c = malloc(n + 1);
    if (c != NULL) {
        memcpy(c, s, n + 1);
    }
    return c;
}

S6D_API int s6d_table_init(s6d_table *t, const s6d_var *vars, size_t n)
{
    memset(t, 0, sizeof *t);
    t->vars = vars;
    t->n = n;
    t->num = calloc(n ? n : 1, sizeof *t->num);
    t->str = calloc(n ? n : 1, sizeof *t->str);
    if (t->num == NULL || t->str == NULL) {
        s6d_table_free(t);
        return -1;
    }
    s6d_table_reset(t);
    for (size_t i = 0; i < n; ++i) {
        if (vars[i].type == S6D_VAR_STRING && t->str[i] == NULL) {
            s6d_table_free(t);
            return -1;
        }
    }
    return 0;
}

S6D_API void s6d_table_free(s6d_table *t)
{
    for (size_t i = 0; t->str != NULL && i < t->n; ++i) {
        free(t->str[i]);
    }
    free(t->str);
    free(t->num);
    memset(t, 0, sizeof *t);
}

S6D_API void s6d_table_reset(s6d_table *t)
{
    for (size_t i = 0; i < t->n; ++i) {
        t->num[i] = t->vars[i].start;
        if (t->vars[i].type == S6D_VAR_STRING) {
            free(t->str[i]);
            t->str[i] = table_dup_text(t->vars[i].start_text ? t->vars[i].start_text : "");
        }
    }
    t->fixed = 0;
}

S6D_API int s6d_table_copy(s6d_table *dst, const s6d_table *src)
{
    if (s6d_table_init(dst, src->vars, src->n) != 0) {
        return -1;
    }
    memcpy(dst->num, src->num, src->n * sizeof *src->num);
    for (size_t i = 0; i < src->n; ++i) {
        if (src->str[i] != NULL) {
            free(dst->str[i]);
            if ((dst->str[i] = table_dup_text(src->str[i])) == NULL) {
                s6d_table_free(dst);
                return -1;
            }
        }
    }
    dst->fixed = src->fixed;
    return 0;
}

S6D_API int s6d_table_same_parameters(const s6d_table *a, const s6d_table *b)
{
    for (size_t i = 0; i < a->n; ++i) {
        if (a->vars[i].causality != S6D_CAUS_PARAMETER) {
            continue;
        }
        if (a->vars[i].type == S6D_VAR_STRING ? strcmp(a->str[i], b->str[i]) != 0 : a->num[i] != b->num[i]) {
            return 0;
        }
    }
    return 1;
}

/* The variable at vr, of `type`; NULL with a message otherwise. */
static const s6d_var *table_var_at(const s6d_table *t, unsigned vr, s6d_var_type type, s6d_error *err)
{
    if (vr >= t->n) {
        table_fail(err, "value reference %u is not a variable of this FMU", vr);
        return NULL;
    }
    if (t->vars[vr].type != type) {
        table_fail(err, "%s (value reference %u) is a %s, not a %s", t->vars[vr].name, vr,
                   TYPE_NAMES[t->vars[vr].type], TYPE_NAMES[type]);
        return NULL;
    }
    return &t->vars[vr];
}

/* 1 when a set stores `value` at vr as a `type` without a word (the rules of table_var_at and
 * s6d_table_check, which say what is wrong otherwise): the per-value path of a valid set, inlined. */
static inline int table_value_ok(const s6d_table *t, unsigned vr, s6d_var_type type, double value)
{
    const s6d_var *v = &t->vars[vr < t->n ? vr : 0];
    return vr < t->n && v->type == type && v->causality != S6D_CAUS_OUTPUT &&
           !(v->causality == S6D_CAUS_PARAMETER && t->fixed) && (type != S6D_VAR_REAL || isfinite(value)) &&
           !(v->has_min && value < v->min) && !(v->has_max && value > v->max);
}

S6D_API int s6d_table_check(const s6d_table *t, unsigned vr, double value, s6d_error *err)
{
    const s6d_var *v = &t->vars[vr];
    char a[S6D_FORMAT_MAX], b[S6D_FORMAT_MAX];
    if (v->causality == S6D_CAUS_OUTPUT) {
        table_fail(err, "%s is an output and cannot be set", v->name);
        return -1;
    }
    if (v->causality == S6D_CAUS_PARAMETER && t->fixed) {
        table_fail(err, "%s is a fixed parameter: set it before initialisation", v->name);
        return -1;
    }
    int finite = v->type != S6D_VAR_REAL || isfinite(value);
    int below = v->has_min && value < v->min, above = v->has_max && value > v->max;
    if (finite && !below && !above) {
        return 0; /* the hot path: no message formatted */
    }
    table_value_text(v, value, a);
    if (finite && v->has_min && v->has_max && v->min == v->max) { /* pinned at generation */
        table_value_text(v, v->min, b);
        table_fail(err, "%s = %s is fixed at %s in this FMU (generated so: the variable's description names the "
                   "command for another value)", v->name, a, b);
    } else if (!finite) {
        table_fail(err, "%s%s = %s is not a finite number", v->causality == S6D_CAUS_INPUT ? "input " : "", v->name, a);
    } else if (below) {
        table_value_text(v, v->min, b);
        table_fail(err, "%s = %s is below its minimum %s", v->name, a, b);
    } else {
        table_value_text(v, v->max, b);
        table_fail(err, "%s = %s is above its maximum %s", v->name, a, b);
    }
    return -1;
}

S6D_API s6d_model_status s6d_table_get(const s6d_table *t, const s6d_host *h, s6d_var_type type, const unsigned vr[],
                                       size_t n, double value[])
{
    s6d_error err;
    for (size_t i = 0; i < n; ++i) {
        if ((vr[i] >= t->n || t->vars[vr[i]].type != type) && table_var_at(t, vr[i], type, &err) == NULL) {
            return table_say(h, &err);
        }
        value[i] = t->num[vr[i]];
    }
    return S6D_MODEL_OK;
}

S6D_API s6d_model_status s6d_table_set(s6d_table *t, const s6d_host *h, s6d_var_type type, const unsigned vr[],
                                       size_t n, const double value[])
{
    s6d_error err;
    for (size_t i = 0; i < n; ++i) { /* every value checked before any is stored */
        double x = type == S6D_VAR_BOOLEAN ? (value[i] != 0) : value[i];
        if (!table_value_ok(t, vr[i], type, x) &&
            (table_var_at(t, vr[i], type, &err) == NULL || s6d_table_check(t, vr[i], x, &err) != 0)) {
            return table_say(h, &err);
        }
    }
    for (size_t i = 0; i < n; ++i) {
        t->num[vr[i]] = type == S6D_VAR_BOOLEAN ? (value[i] != 0) : value[i];
    }
    return S6D_MODEL_OK;
}

S6D_API s6d_model_status s6d_table_get_string(const s6d_table *t, const s6d_host *h, const unsigned vr[], size_t n,
                                              const char *value[])
{
    s6d_error err;
    for (size_t i = 0; i < n; ++i) {
        if (table_var_at(t, vr[i], S6D_VAR_STRING, &err) == NULL) {
            return table_say(h, &err);
        }
        value[i] = t->str[vr[i]];
    }
    return S6D_MODEL_OK;
}

S6D_API s6d_model_status s6d_table_set_string(s6d_table *t, const s6d_host *h, const unsigned vr[], size_t n,
                                              const char *const value[])
{
    s6d_error err;
    for (size_t i = 0; i < n; ++i) {
        size_t len = table_bounded_len(value[i], S6D_MAX_STRING);
        if (table_var_at(t, vr[i], S6D_VAR_STRING, &err) == NULL || s6d_table_check(t, vr[i], 0.0, &err) != 0) {
            return table_say(h, &err);
        }
        if (len > S6D_MAX_STRING) {
            table_fail(&err, "%s: a text of more than %d bytes", t->vars[vr[i]].name, S6D_MAX_STRING);
            return table_say(h, &err);
        }
    }
    for (size_t i = 0; i < n; ++i) {
        char *copy = table_dup_text(value[i]);
        if (copy == NULL) {
            table_fail(&err, "%s: out of memory", t->vars[vr[i]].name);
            return table_say(h, &err);
        }
        free(t->str[vr[i]]);
        t->str[vr[i]] = copy;
    }
    return S6D_MODEL_OK;
}

/* --- the table in an FMU state ------------------------------------------------------- */

static size_t table_count_of(const s6d_table *t, s6d_var_type type)
{
    size_t k = 0;
    for (size_t i = 0; i < t->n; ++i) {
        k += t->vars[i].type == type;
    }
    return k;
}

static int table_put_numbers(const s6d_table *t, s6d_state_writer *w, s6d_var_type type, const char *name)
{
    uint64_t dims[1] = {table_count_of(t, type)};
    void *buf = malloc(dims[0] ? dims[0] * 8 : 1);
    if (buf == NULL) {
        w->failed = 1;
        return -1;
    }
    size_t k = 0;
    for (size_t i = 0; i < t->n; ++i) {
        if (t->vars[i].type != type) {
            continue;
        }
        if (type == S6D_VAR_REAL) {
            ((double *)buf)[k++] = t->num[i];
        } else if (type == S6D_VAR_INTEGER) {
            ((int64_t *)buf)[k++] = (int64_t)t->num[i];
        } else {
            ((unsigned char *)buf)[k++] = t->num[i] != 0;
        }
    }
    s6d_rec_type rt = type == S6D_VAR_REAL ? S6D_REC_F64 : type == S6D_VAR_INTEGER ? S6D_REC_I64 : S6D_REC_U8;
    int rc = s6d_state_put(w, name, rt, 1, dims, buf);
    free(buf);
    return rc;
}

S6D_API int s6d_table_save(const s6d_table *t, s6d_state_writer *w)
{
    table_put_numbers(t, w, S6D_VAR_REAL, "fmu.real");
    table_put_numbers(t, w, S6D_VAR_INTEGER, "fmu.integer");
    table_put_numbers(t, w, S6D_VAR_BOOLEAN, "fmu.boolean");
    for (size_t i = 0; i < t->n; ++i) {
        if (t->vars[i].type == S6D_VAR_STRING) {
            char name[32];
            uint64_t dims[1] = {strlen(t->str[i])};
            snprintf(name, sizeof name, "fmu.string_%zu", i);
            s6d_state_put(w, name, S6D_REC_TEXT, 1, dims, t->str[i]);
        }
    }
    return w->failed ? -1 : 0;
}

static const s6d_record *table_need(const s6d_state_records *r, const char *name, s6d_rec_type type, uint64_t count,
                              s6d_error *err)
{
    const s6d_record *rec = s6d_state_find(r, name);
    uint64_t dims[1] = {count};
    if (rec == NULL) {
        table_fail(err, "state record %s is missing", name);
        return NULL;
    }
    if (type == S6D_REC_TEXT ? rec->type != S6D_REC_TEXT || rec->ndim != 1
                             : !s6d_record_is(rec, type, 1, dims, err->msg, sizeof err->msg)) {
        if (type == S6D_REC_TEXT) {
            table_fail(err, "state record %s is not text", name);
        }
        return NULL;
    }
    return rec;
}

static int table_load_numbers(s6d_table *t, const s6d_state_records *r, s6d_var_type type, const char *name,
                        s6d_error *err)
{
    s6d_rec_type rt = type == S6D_VAR_REAL ? S6D_REC_F64 : type == S6D_VAR_INTEGER ? S6D_REC_I64 : S6D_REC_U8;
    const s6d_record *rec = table_need(r, name, rt, table_count_of(t, type), err);
    if (rec == NULL) {
        return -1;
    }
    size_t k = 0;
    for (size_t i = 0; i < t->n; ++i) {
        if (t->vars[i].type != type) {
            continue;
        }
        double x = rt == S6D_REC_F64 ? s6d_record_f64(rec, k) : rt == S6D_REC_I64 ? (double)s6d_record_i64(rec, k)
                                                                                  : (double)(rec->data[k] != 0);
        k += 1;
        s6d_table unfixed = *t; /* a state's parameters are checked as if set before initialisation */
        unfixed.fixed = 0;
        if (t->vars[i].causality != S6D_CAUS_OUTPUT && s6d_table_check(&unfixed, (unsigned)i, x, err) != 0) {
            return -1;
        }
        if (type == S6D_VAR_INTEGER && (x < INT32_MIN || x > INT32_MAX)) {
            table_fail(err, "state record %s: %s = %.0f is not an FMI Integer", name, t->vars[i].name, x);
            return -1;
        }
        t->num[i] = x;
    }
    return 0;
}

S6D_API int s6d_table_load(s6d_table *t, const s6d_state_records *r, s6d_error *err)
{
    if (table_load_numbers(t, r, S6D_VAR_REAL, "fmu.real", err) != 0 ||
        table_load_numbers(t, r, S6D_VAR_INTEGER, "fmu.integer", err) != 0 ||
        table_load_numbers(t, r, S6D_VAR_BOOLEAN, "fmu.boolean", err) != 0) {
        return -1;
    }
    for (size_t i = 0; i < t->n; ++i) {
        if (t->vars[i].type != S6D_VAR_STRING) {
            continue;
        }
        char name[32];
        snprintf(name, sizeof name, "fmu.string_%zu", i);
        const s6d_record *rec = table_need(r, name, S6D_REC_TEXT, 0, err);
        if (rec == NULL) {
            return -1;
        }
        if (rec->nbytes > S6D_MAX_STRING || memchr(rec->data, 0, rec->nbytes) != NULL) {
            table_fail(err, "state record %s: not a text of at most %d bytes", name, S6D_MAX_STRING);
            return -1;
        }
        char *copy = malloc(rec->nbytes + 1);
        if (copy == NULL) {
            table_fail(err, "state record %s: out of memory", name);
            return -1;
        }
        memcpy(copy, rec->data, rec->nbytes);
        copy[rec->nbytes] = '\0';
        free(t->str[i]);
        t->str[i] = copy;
    }
    return 0;
}
