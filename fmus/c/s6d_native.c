/* The model hooks (s6d_model.h) of every native FMU, over S6D_NATIVE_MODEL (s6d_native.h). */
#include "s6d_native.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

S6D_API void s6d_error_prefix(s6d_error *err, const char *prefix)
{
    size_t p = strlen(prefix), cap = sizeof err->msg - 1;
    size_t n = strlen(err->msg);
    if (p > cap) {
        p = cap;
    }
    if (n > cap - p) {
        n = cap - p;
    }
    memmove(err->msg + p, err->msg, n);
    memcpy(err->msg, prefix, p);
    err->msg[p + n] = '\0';
}

typedef struct {
    s6d_host host;
    const s6d_native_class *cls;
    s6d_table table;
    void *alg; /* built at the end of initialisation; NULL before */
    long long steps;
    double start_time;
} Native;

static s6d_model_status native_fail(Native *m, const s6d_error *err)
{
    m->host.log(m->host.glue, S6D_MODEL_ERROR, "logStatusError", err->msg);
    return S6D_MODEL_ERROR;
}

static void native_drop_alg(const s6d_native_class *cls, void *alg)
{
    if (alg != NULL) {
        if (cls->release != NULL) {
            cls->release(alg);
        }
        s6d_mem_free(alg);
    }
}

/* A new algorithm built from `t` (NULL with a message in err). */
static void *native_new_alg(const s6d_native_class *cls, const s6d_table *t, double start_time, s6d_error *err)
{
    void *alg = s6d_mem_calloc(1, cls->size());
    if (alg == NULL) {
        snprintf(err->msg, sizeof err->msg, "out of memory for the model (%zu bytes)", cls->size());
        return NULL;
    }
    if (cls->build(alg, t, start_time, err) != S6D_OK) {
        native_drop_alg(cls, alg);
        return NULL;
    }
    return alg;
}

S6D_API void *s6d_model_instantiate(const s6d_host *host)
{
    Native *m = s6d_mem_calloc(1, sizeof *m);
    if (m == NULL || s6d_table_init(&m->table, S6D_NATIVE_MODEL.vars, S6D_NATIVE_MODEL.nvars) != 0) {
        host->log(host->glue, S6D_MODEL_ERROR, "logStatusError", "fmi2Instantiate: out of memory");
        s6d_mem_free(m);
        return NULL;
    }
    m->host = *host;
    m->cls = &S6D_NATIVE_MODEL;
    return m;
}

S6D_API void s6d_model_free(void *model)
{
    Native *m = model;
    native_drop_alg(m->cls, m->alg);
    s6d_table_free(&m->table);
    s6d_mem_free(m);
}

S6D_API s6d_model_status s6d_model_setup(void *model, double start_time, int stop_defined, double stop_time)
{
    (void)stop_defined, (void)stop_time;
    ((Native *)model)->start_time = start_time;
    return S6D_MODEL_OK;
}

S6D_API s6d_model_status s6d_model_enter_init(void *model)
{
    (void)model;
    return S6D_MODEL_OK;
}

S6D_API s6d_model_status s6d_model_exit_init(void *model)
{
    Native *m = model;
    s6d_error err;
    void *alg = native_new_alg(m->cls, &m->table, m->start_time, &err);
    if (alg == NULL) {
        return native_fail(m, &err);
    }
    native_drop_alg(m->cls, m->alg);
    m->alg = alg;
    m->steps = 0;
    m->table.fixed = 1;
    m->cls->publish(alg, &m->table, 0);
    return S6D_MODEL_OK;
}

S6D_API s6d_model_status s6d_model_terminate(void *model)
{
    (void)model;
    return S6D_MODEL_OK;
}

S6D_API s6d_model_status s6d_model_reset(void *model)
{
    Native *m = model;
    native_drop_alg(m->cls, m->alg);
    m->alg = NULL;
    m->steps = 0;
    m->start_time = 0.0;
    s6d_table_reset(&m->table);
    return S6D_MODEL_OK;
}

S6D_API s6d_model_status s6d_model_do_step(void *model, double t, double h)
{
    Native *m = model;
    s6d_error err;
    if (m->cls->step(m->alg, &m->table, t, h, m->steps, &err) != S6D_OK) {
        return native_fail(m, &err);
    }
    m->steps += 1;
    m->cls->publish(m->alg, &m->table, m->steps);
    return S6D_MODEL_OK;
}

/* --- values --------------------------------------------------------------------------- */

static s6d_model_status native_get_numbers(Native *m, s6d_var_type type, const unsigned vr[], size_t n, double *real,
                                    int *integer)
{
    double buf[64];
    for (size_t done = 0; done < n;) { /* in chunks: no allocation */
        size_t k = n - done < 64 ? n - done : 64;
        s6d_model_status st = s6d_table_get(&m->table, &m->host, type, vr + done, k, real ? real + done : buf);
        if (st != S6D_MODEL_OK) {
            return st;
        }
        for (size_t i = 0; integer != NULL && i < k; ++i) {
            integer[done + i] = (int)buf[i];
        }
        done += k;
    }
    return S6D_MODEL_OK;
}

static s6d_model_status native_set_numbers(Native *m, s6d_var_type type, const unsigned vr[], size_t n, const double *real,
                                    const int *integer)
{
    double buf[64];
    for (size_t done = 0; done < n;) {
        size_t k = n - done < 64 ? n - done : 64;
        for (size_t i = 0; integer != NULL && i < k; ++i) {
            buf[i] = integer[done + i];
        }
        s6d_model_status st = s6d_table_set(&m->table, &m->host, type, vr + done, k, real ? real + done : buf);
        if (st != S6D_MODEL_OK) {
            return st;
        }
        done += k;
    }
    return S6D_MODEL_OK;
}

S6D_API s6d_model_status s6d_model_get_float64(void *model, const unsigned vr[], size_t n, double value[])
{
    return native_get_numbers(model, S6D_VAR_REAL, vr, n, value, NULL);
}

S6D_API s6d_model_status s6d_model_set_float64(void *model, const unsigned vr[], size_t n, const double value[])
{
    return native_set_numbers(model, S6D_VAR_REAL, vr, n, value, NULL);
}

S6D_API s6d_model_status s6d_model_get_int32(void *model, const unsigned vr[], size_t n, int value[])
{
    return native_get_numbers(model, S6D_VAR_INTEGER, vr, n, NULL, value);
}

S6D_API s6d_model_status s6d_model_set_int32(void *model, const unsigned vr[], size_t n, const int value[])
{
    return native_set_numbers(model, S6D_VAR_INTEGER, vr, n, NULL, value);
}

S6D_API s6d_model_status s6d_model_get_bool(void *model, const unsigned vr[], size_t n, int value[])
{
    return native_get_numbers(model, S6D_VAR_BOOLEAN, vr, n, NULL, value);
}

S6D_API s6d_model_status s6d_model_set_bool(void *model, const unsigned vr[], size_t n, const int value[])
{
    return native_set_numbers(model, S6D_VAR_BOOLEAN, vr, n, NULL, value);
}

S6D_API s6d_model_status s6d_model_get_string(void *model, const unsigned vr[], size_t n, const char *value[])
{
    Native *m = model;
    return s6d_table_get_string(&m->table, &m->host, vr, n, value);
}

S6D_API s6d_model_status s6d_model_set_string(void *model, const unsigned vr[], size_t n, const char *const value[])
{
    Native *m = model;
    return s6d_table_set_string(&m->table, &m->host, vr, n, value);
}

/* --- FMU state ------------------------------------------------------------------------ */

static int64_t native_as_i64(long long v)
{
    return (int64_t)v;
}

S6D_API s6d_model_status s6d_model_save_state(void *model, s6d_state_writer *w)
{
    Native *m = model;
    int64_t steps = native_as_i64(m->steps);
    unsigned char initialized = (unsigned char)m->table.fixed, has_model = m->alg != NULL;
    s6d_table_save(&m->table, w);
    s6d_state_put(w, "fmu.steps", S6D_REC_I64, 0, NULL, &steps);
    s6d_state_put(w, "fmu.initialized", S6D_REC_U8, 0, NULL, &initialized);
    s6d_state_put(w, "fmu.has_model", S6D_REC_U8, 0, NULL, &has_model);
    s6d_state_put(w, "fmu.start_time", S6D_REC_F64, 0, NULL, &m->start_time);
    if (m->alg != NULL) {
        s6d_field f[S6D_NATIVE_MAX_FIELDS];
        size_t nf = m->cls->fields(m->alg, f, S6D_NATIVE_MAX_FIELDS);
        for (size_t i = 0; i < nf && i < S6D_NATIVE_MAX_FIELDS; ++i) {
            char name[S6D_STATE_MAX_NAME + 1];
            uint64_t dims[1] = {f[i].count};
            snprintf(name, sizeof name, "model.%s", f[i].name);
            s6d_state_put(w, name, (s6d_rec_type)f[i].type, 1, dims, f[i].data);
        }
    }
    if (w->failed) {
        s6d_error err;
        snprintf(err.msg, sizeof err.msg, "fmi2GetFMUstate: the state exceeds its bounds");
        return native_fail(m, &err);
    }
    return S6D_MODEL_OK;
}

static int native_scalar(const s6d_state_records *r, const char *name, s6d_rec_type type, const s6d_record **out,
                  s6d_error *err)
{
    *out = s6d_state_find(r, name);
    if (*out == NULL) {
        snprintf(err->msg, sizeof err->msg, "state record %s is missing", name);
        return -1;
    }
    return s6d_record_is(*out, type, 0, NULL, err->msg, sizeof err->msg) ? 0 : -1;
}

static size_t native_model_records(const s6d_state_records *r)
{
    size_t n = 0;
    for (size_t i = 0; i < r->count; ++i) {
        n += r->rec[i].name_len > 6 && memcmp(r->rec[i].name, "model.", 6) == 0;
    }
    return n;
}

/* Every model.* record matches a field of `alg` (and every field has its record). */
static int native_fields_match(const s6d_native_class *cls, void *alg, const s6d_state_records *r, s6d_error *err)
{
    s6d_field f[S6D_NATIVE_MAX_FIELDS];
    size_t nf = cls->fields(alg, f, S6D_NATIVE_MAX_FIELDS), nmodel = native_model_records(r);
    if (nmodel != nf) {
        snprintf(err->msg, sizeof err->msg, "the state has %zu model records, this FMU's model %zu fields", nmodel,
                 nf);
        return -1;
    }
    for (size_t i = 0; i < nf; ++i) {
        char name[S6D_STATE_MAX_NAME + 1];
        uint64_t dims[1] = {f[i].count};
        snprintf(name, sizeof name, "model.%s", f[i].name);
        const s6d_record *rec = s6d_state_find(r, name);
        if (rec == NULL) {
            snprintf(err->msg, sizeof err->msg, "state record %s is missing", name);
            return -1;
        }
        if (!s6d_record_is(rec, (s6d_rec_type)f[i].type, 1, dims, err->msg, sizeof err->msg)) {
            return -1;
        }
    }
    return 0;
}

static void native_load_fields(const s6d_native_class *cls, void *alg, const s6d_state_records *r)
{
    s6d_field f[S6D_NATIVE_MAX_FIELDS];
    size_t nf = cls->fields(alg, f, S6D_NATIVE_MAX_FIELDS);
    for (size_t i = 0; i < nf; ++i) {
        char name[S6D_STATE_MAX_NAME + 1];
        snprintf(name, sizeof name, "model.%s", f[i].name);
        const s6d_record *rec = s6d_state_find(r, name);
        for (size_t k = 0; k < f[i].count; ++k) {
            if (f[i].type == S6D_F64) {
                ((double *)f[i].data)[k] = s6d_record_f64(rec, k);
            } else if (f[i].type == S6D_I64) {
                ((int64_t *)f[i].data)[k] = s6d_record_i64(rec, k);
            } else if (f[i].type == S6D_U64) {
                ((uint64_t *)f[i].data)[k] = s6d_record_u64(rec, k);
            } else {
                ((unsigned char *)f[i].data)[k] = rec->data[k];
            }
        }
    }
}

/* The state's mode code (s6d_state.h: 1 instantiated, 2 initialisation mode, 3 step mode,
 * 4 step failed, 5 terminated) against its records: a model exists from the end of
 * initialisation on, and only then (docs/realtime.md §6). */
static int native_mode_fits(unsigned mode, const s6d_record *initialized, const s6d_record *has_model, s6d_error *err)
{
    int stepping = mode >= 3;
    const s6d_record *bad = has_model->data[0] != stepping ? has_model : initialized->data[0] != stepping ? initialized
                                                                                                           : NULL;
    if (bad != NULL) {
        snprintf(err->msg, sizeof err->msg, "record %.*s = %u does not fit the state's mode %u (%s)", (int)bad->name_len,
                 bad->name, (unsigned)bad->data[0], mode,
                 stepping ? "from the end of initialisation on, a model exists" : "before initialisation ends, no model");
        return -1;
    }
    return 0;
}

/* The algorithm of a state: a new one, built from its parameters, the fields loaded and
 * checked; the instance itself is not touched (NULL with a message on any refusal). */
static void *native_alg_of_state(Native *m, const s6d_table *t, double start_time, const s6d_state_records *r,
                          s6d_error *err)
{
    void *alg = m->cls->build_state == NULL ? native_new_alg(m->cls, t, start_time, err) : calloc(1, m->cls->size());
    if (alg == NULL) {
        if (m->cls->build_state != NULL) {
            snprintf(err->msg, sizeof err->msg, "out of memory for the model (%zu bytes)", m->cls->size());
        }
        return NULL;
    }
    if (m->cls->build_state != NULL && m->cls->build_state(alg, t, start_time, r, err) != S6D_OK) {
        native_drop_alg(m->cls, alg);
        return NULL;
    }
    if (native_fields_match(m->cls, alg, r, err) != 0) {
        native_drop_alg(m->cls, alg);
        return NULL;
    }
    native_load_fields(m->cls, alg, r);
    if (m->cls->check_state != NULL && m->cls->check_state(alg, err) != S6D_OK) {
        native_drop_alg(m->cls, alg);
        return NULL;
    }
    return alg;
}

S6D_API s6d_model_status s6d_model_load_state(void *model, const s6d_state_records *records)
{
    Native *m = model;
    s6d_error err;
    s6d_table t;
    const s6d_record *steps, *initialized, *has_model, *start;
    if (s6d_table_copy(&t, &m->table) != 0) {
        snprintf(err.msg, sizeof err.msg, "fmi2SetFMUstate: out of memory");
        return native_fail(m, &err);
    }
    void *alg = NULL;
    int ok = s6d_table_load(&t, records, &err) == 0 && native_scalar(records, "fmu.steps", S6D_REC_I64, &steps, &err) == 0 &&
             native_scalar(records, "fmu.initialized", S6D_REC_U8, &initialized, &err) == 0 &&
             native_scalar(records, "fmu.has_model", S6D_REC_U8, &has_model, &err) == 0 &&
             native_scalar(records, "fmu.start_time", S6D_REC_F64, &start, &err) == 0 &&
             native_mode_fits(records->mode, initialized, has_model, &err) == 0;
    if (ok && has_model->data[0]) {
        ok = (alg = native_alg_of_state(m, &t, s6d_record_f64(start, 0), records, &err)) != NULL;
    } else if (ok && native_model_records(records) != 0) {
        snprintf(err.msg, sizeof err.msg, "a state without a model carries model records");
        ok = 0;
    }
    if (!ok) {
        s6d_table_free(&t);
        s6d_error_prefix(&err, "FMU state refused, nothing changed: ");
        return native_fail(m, &err);
    }
    native_drop_alg(m->cls, m->alg);
    m->alg = alg;
    s6d_table_free(&m->table);
    m->table = t;
    m->table.fixed = initialized->data[0] != 0;
    m->steps = s6d_record_i64(steps, 0);
    m->start_time = s6d_record_f64(start, 0);
    return S6D_MODEL_OK;
}
