/* The plant's parameters: defaults, validation and the parameter_overrides parser
 * (s6d_plant.h; plant_model/parameters.py; docs/interfaces.md §5). */
#include <ctype.h>
#include <locale.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "s6d_plant.h"

#define PARAMS_VALUES_MAX 16 /* longest list an override line may hold */
/* Bounds of parameter_overrides (docs/limits.md §2, §3; plant_model/parameters.py holds the
 * same: MAX_MAGNITUDE, _OVR_MAX_CHARS; the shared reader corpus checks that they agree). */
#define PARAMS_MAX_MAGNITUDE 1e15 /* |value| of a float entry */
#define PARAMS_MAX_TEXT 65536     /* bytes of the whole text */

static const s6d_param_entry PARAMS_TABLE[S6D_PLANT_PARAM_COUNT] = S6D_PLANT_PARAM_TABLE;

static void params_fail(s6d_error *err, const char *fmt, ...)
{
    va_list ap;
    if (err == NULL) {
        return;
    }
    va_start(ap, fmt);
    vsnprintf(err->msg, sizeof err->msg, fmt, ap);
    va_end(ap);
}

S6D_API const s6d_param_entry *s6d_plant_param_table(void)
{
    return PARAMS_TABLE;
}

S6D_API void s6d_plant_params_default(s6d_plant_params *params)
{
    const s6d_plant_params def = S6D_PLANT_PARAMS_DEFAULT;
    *params = def;
}

static const s6d_param_entry *params_find(const char *name, size_t len)
{
    size_t i;
    for (i = 0; i < S6D_PLANT_PARAM_COUNT; i++) {
        if (strlen(PARAMS_TABLE[i].name) == len && strncmp(PARAMS_TABLE[i].name, name, len) == 0) {
            return &PARAMS_TABLE[i];
        }
    }
    return NULL;
}

/* Read a plant entry's value(s) as doubles (n = its length). */
static void params_read(const s6d_plant_params *params, const s6d_param_entry *e, double *out)
{
    const char *base = (const char *)params + e->offset;
    size_t i;
    if (e->kind == S6D_PK_INT) {
        out[0] = (double)*(const int64_t *)(const void *)base;
    } else if (e->kind == S6D_PK_BOOL) {
        out[0] = (double)*(const int *)(const void *)base;
    } else {
        for (i = 0; i < e->length; i++) {
            out[i] = ((const double *)(const void *)base)[i];
        }
    }
}

S6D_API size_t s6d_plant_param_get(const s6d_plant_params *params, const char *name, double *out, size_t cap)
{
    const s6d_param_entry *e = params_find(name, strlen(name));
    double vals[PARAMS_VALUES_MAX];
    size_t i;
    if (e == NULL || e->offset < 0) {
        return 0;
    }
    params_read(params, e, vals);
    for (i = 0; i < e->length && i < cap; i++) {
        out[i] = vals[i];
    }
    return e->length;
}

/* The shortest %g spelling of v that reads back as v (at most 17 digits). */
static const char *params_num(char *buf, size_t cap, double v)
{
    int prec;
    if (isnan(v)) {
        snprintf(buf, cap, "nan"); /* no sign: as Python prints it */
        return buf;
    }
    if (v == floor(v) && fabs(v) < 1e6) { /* small integers as such: 10, not 1e+01 */
        snprintf(buf, cap, "%.0f", v);
        return buf;
    }
    for (prec = 1; prec <= 17; prec++) {
        snprintf(buf, cap, "%.*g", prec, v);
        if (strtod(buf, NULL) == v) {
            break;
        }
    }
    {
        /* printed as Python prints it whatever setlocale() the host made: a point, not ',' */
        char *point = strchr(buf, localeconv()->decimal_point[0]);
        if (point != NULL && localeconv()->decimal_point[1] == '\0') {
            *point = '.';
        }
    }
    return buf;
}

/* A value list as Python shows it: "x" or "(a, b, …)" (the tuples of StageParameters). */
static void params_format(char *buf, size_t cap, const double *v, size_t n, int vector)
{
    size_t i, used = 0;
    buf[0] = '\0';
    for (i = 0; i < n && used + 1 < cap; i++) {
        char num[32];
        int k;
        params_num(num, sizeof num, v[i]);
        k = snprintf(buf + used, cap - used, "%s%s%s", i == 0 && vector ? "(" : "", num,
                     vector ? (i + 1 == n ? ")" : ", ") : "");
        if (k < 0) {
            break;
        }
        used += (size_t)k;
    }
}

/* Per-entry rule of plant_model.parameters (_positive, _nonneg, _open_unit) and finiteness. */
static int params_check_values(const s6d_param_entry *e, const double *v, size_t n, s6d_error *err)
{
    char text[256];
    size_t i;
    const int vector = e->kind == S6D_PK_FLOATS;
    for (i = 0; i < n; i++) {
        const double x = v[i];
        const char *rule = NULL;
        if (e->kind == S6D_PK_BOOL && x != 0.0 && x != 1.0) {
            rule = "must be true or false";
        } else if (!isfinite(x)) {
            rule = "must be finite";
        } else if ((e->kind == S6D_PK_FLOAT || e->kind == S6D_PK_FLOATS) && fabs(x) > PARAMS_MAX_MAGNITUDE) {
            rule = "must lie within \xc2\xb1" "1e+15";
        } else if (e->rule == S6D_PR_POSITIVE && !(x > 0.0)) {
            rule = "must be > 0";
        } else if (e->rule == S6D_PR_NONNEG && !(x >= 0.0)) {
            rule = "must be >= 0";
        } else if (e->rule == S6D_PR_OPEN_UNIT && !(x > 0.0 && x < 1.0)) {
            rule = "must lie in (0, 1)";
        }
        if (rule != NULL) {
            params_format(text, sizeof text, v, n, vector);
            params_fail(err, "parameter '%s' %s, got %s", e->name, rule, text);
            return S6D_ERROR;
        }
    }
    return S6D_OK;
}

/* Cross-field rules (parameters._check_all, plant part) and the sub-step minimum. */
static int params_check_cross(const s6d_plant_params *p, s6d_error *err)
{
    char a[32], b[32], c[32];
    params_num(a, sizeof a, p->V_min);
    params_num(b, sizeof b, p->V_max);
    params_num(c, sizeof c, p->V_bias);
    if (!(p->V_min < p->V_max)) {
        params_fail(err, "voltage range V_min=%s .. V_max=%s is empty or reversed", a, b);
        return S6D_ERROR;
    }
    if (!(p->V_min <= p->V_bias && p->V_bias <= p->V_max)) {
        params_fail(err, "parameter 'V_bias' = %s lies outside V_min..V_max = %s..%s", c, a, b);
        return S6D_ERROR;
    }
    if (p->quant_bits > 52) {
        params_fail(err, "parameter 'quant_bits' = %lld must be at most 52", (long long)p->quant_bits);
        return S6D_ERROR;
    }
    if (!(p->max_substep_s >= S6D_PLANT_MIN_SUBSTEP_S)) {
        params_num(a, sizeof a, p->max_substep_s);
        params_fail(err, "parameter 'max_substep_s' = %s s must be >= %g s (S6D_PLANT_MIN_SUBSTEP_S)", a,
                    S6D_PLANT_MIN_SUBSTEP_S);
        return S6D_ERROR;
    }
    return S6D_OK;
}

S6D_API int s6d_plant_params_check(const s6d_plant_params *params, s6d_error *err)
{
    double vals[PARAMS_VALUES_MAX];
    size_t i;
    for (i = 0; i < S6D_PLANT_PARAM_COUNT; i++) {
        const s6d_param_entry *e = &PARAMS_TABLE[i];
        if (e->offset < 0) {
            continue;
        }
        params_read(params, e, vals);
        if (params_check_values(e, vals, e->length, err) != S6D_OK) {
            return S6D_ERROR;
        }
    }
    return params_check_cross(params, err);
}

/* ------------------------------------------------------------------ overrides */

/* One parsed override value: numbers (is_int: an integer literal), or a boolean. */
typedef struct {
    int is_list, is_bool, all_int;
    size_t n;
    double v[PARAMS_VALUES_MAX];
    int64_t i0; /* the first value as an integer literal */
    const char *problem;
} params_value;

static const char *params_skip_ws(const char *s, const char *end)
{
    while (s < end && (*s == ' ' || *s == '\t')) {
        s++;
    }
    return s;
}

static int params_digits(const char **s, const char *end)
{
    const char *start = *s;
    while (*s < end && isdigit((unsigned char)**s)) {
        (*s)++;
    }
    return *s > start;
}

/* One number of TOML's decimal grammar: [+-] (0 | [1-9][0-9]*) [. [0-9]+] [(e|E) [+-] [0-9]+],
 * or [+-]inf / [+-]nan. Converted with strtod in the "C" spelling whatever the locale. */
static const char *params_number(const char *s, const char *end, double *out, int *is_int, int64_t *as_int)
{
    char buf[80];
    const char *start = s, *int_start;
    size_t len, k;
    if (s < end && (*s == '+' || *s == '-')) {
        s++;
    }
    if (end - s >= 3 && (strncmp(s, "inf", 3) == 0 || strncmp(s, "nan", 3) == 0)) {
        *out = s[0] == 'i' ? (*start == '-' ? -HUGE_VAL : HUGE_VAL) : NAN;
        *is_int = 0;
        return s + 3;
    }
    int_start = s;
    if (!params_digits(&s, end) || (*int_start == '0' && s - int_start > 1)) {
        return NULL; /* no digits, or a leading zero */
    }
    *is_int = 1;
    if (s < end && *s == '.') {
        s++;
        *is_int = 0;
        if (!params_digits(&s, end)) {
            return NULL;
        }
    }
    if (s < end && (*s == 'e' || *s == 'E')) {
        s++;
        *is_int = 0;
        if (s < end && (*s == '+' || *s == '-')) {
            s++;
        }
        if (!params_digits(&s, end)) {
            return NULL;
        }
    }
    len = (size_t)(s - start);
    if (len >= sizeof buf) {
        return NULL;
    }
    memcpy(buf, start, len);
    buf[len] = '\0';
    if (*is_int) {
        {
            /* exact integer, refusing what int64 cannot hold */
            const char *d = buf + (buf[0] == '+' || buf[0] == '-');
            uint64_t acc = 0;
            const uint64_t lim = buf[0] == '-' ? (uint64_t)INT64_MAX + 1u : (uint64_t)INT64_MAX;
            for (; *d; d++) {
                const unsigned dig = (unsigned)(*d - '0');
                if (acc > (lim - dig) / 10u) {
                    *is_int = 0; /* out of int64 range: still a number (as a float) */
                    break;
                }
                acc = acc * 10u + dig;
            }
            if (*is_int) {
                *as_int = buf[0] == '-' ? (acc == (uint64_t)INT64_MAX + 1u ? INT64_MIN : -(int64_t)acc) : (int64_t)acc;
            }
        }
    }
    {
        const char dp = localeconv()->decimal_point[0];
        for (k = 0; k < len; k++) {
            if (buf[k] == '.') {
                buf[k] = dp;
            }
        }
    }
    *out = strtod(buf, NULL);
    return s;
}

static const char *params_scalar(const char *s, const char *end, params_value *val)
{
    int is_int = 0;
    int64_t as_int = 0;
    double x = 0.0;
    const char *next;
    if (val->n >= PARAMS_VALUES_MAX) {
        val->problem = "too many values in the list";
        return NULL;
    }
    next = params_number(s, end, &x, &is_int, &as_int);
    if (next == NULL) {
        val->problem = "not a number";
        return NULL;
    }
    if (val->n == 0) {
        val->i0 = as_int;
    }
    val->all_int = val->all_int && is_int;
    val->v[val->n++] = x;
    return next;
}

static const char *params_list(const char *s, const char *end, params_value *val)
{
    val->is_list = 1;
    s = params_skip_ws(s + 1, end);
    while (s < end && *s != ']') {
        s = params_scalar(s, end, val);
        if (s == NULL) {
            return NULL;
        }
        s = params_skip_ws(s, end);
        if (s < end && *s == ',') {
            s = params_skip_ws(s + 1, end);
        } else if (s >= end || *s != ']') {
            val->problem = "expected ',' or ']' in the list";
            return NULL;
        }
    }
    if (s >= end) {
        val->problem = "the list has no closing ']' (one line per entry)";
        return NULL;
    }
    return s + 1;
}

static int params_word(const char *s, const char *end, const char *w)
{
    const size_t n = strlen(w);
    return (size_t)(end - s) >= n && strncmp(s, w, n) == 0 &&
           ((size_t)(end - s) == n || !(isalnum((unsigned char)s[n]) || s[n] == '_'));
}

/* Parse the value of an override line (after '='); NULL with val->problem on failure. */
static const char *params_value_parse(const char *s, const char *end, params_value *val)
{
    memset(val, 0, sizeof *val);
    val->all_int = 1;
    if (s >= end) {
        val->problem = "no value after '='";
        return NULL;
    }
    if (*s == '"' || *s == '\'') {
        val->problem = "a string is not a parameter value";
        return NULL;
    }
    if (*s == '{') {
        val->problem = "an inline table is not accepted here: give the bare value";
        return NULL;
    }
    if (*s == '[') {
        return params_list(s, end, val);
    }
    if (params_word(s, end, "true") || params_word(s, end, "false")) {
        val->is_bool = 1;
        val->n = 1;
        val->v[0] = *s == 't' ? 1.0 : 0.0;
        return s + (*s == 't' ? 4 : 5);
    }
    return params_scalar(s, end, val);
}

/* Store a parsed value into the entry (kind checks first, then the entry's rule). */
static int params_store(s6d_plant_params *p, const s6d_param_entry *e, const params_value *val, s6d_error *err)
{
    char *base = (char *)p + e->offset;
    size_t i;
    if (e->kind == S6D_PK_BOOL) {
        if (!val->is_bool) {
            params_fail(err, "parameter '%s' must be true or false", e->name);
            return S6D_ERROR;
        }
    } else if (val->is_bool) {
        params_fail(err, "parameter '%s' must be %s, not a boolean", e->name,
                    e->kind == S6D_PK_FLOATS ? "a list of numbers" : "a number");
        return S6D_ERROR;
    } else if (e->kind == S6D_PK_FLOATS) {
        if (!val->is_list || val->n != e->length) {
            params_fail(err, "parameter '%s' must be a list of %lu numbers", e->name, (unsigned long)e->length);
            return S6D_ERROR;
        }
    } else if (val->is_list) {
        params_fail(err, "parameter '%s' must be %s, not a list", e->name,
                    e->kind == S6D_PK_INT ? "an integer" : "a number");
        return S6D_ERROR;
    } else if (e->kind == S6D_PK_INT && !val->all_int) {
        params_fail(err, "parameter '%s' must be an integer (of at most 64 bits)", e->name);
        return S6D_ERROR;
    }
    if (params_check_values(e, val->v, val->n, err) != S6D_OK) {
        return S6D_ERROR;
    }
    if (e->offset < 0) {
        return S6D_OK; /* an entry of the file that the plant does not use: validated only */
    }
    if (e->kind == S6D_PK_INT) {
        *(int64_t *)(void *)base = val->i0;
    } else if (e->kind == S6D_PK_BOOL) {
        *(int *)(void *)base = val->v[0] != 0.0;
    } else {
        for (i = 0; i < val->n; i++) {
            ((double *)(void *)base)[i] = val->v[i];
        }
    }
    return S6D_OK;
}

/* Levenshtein distance of two short names (capped at 63 characters). */
static size_t params_distance(const char *a, size_t na, const char *b)
{
    size_t row[64], i, j, nb = strlen(b);
    if (na > 63 || nb > 63) {
        return 99;
    }
    for (j = 0; j <= nb; j++) {
        row[j] = j;
    }
    for (i = 1; i <= na; i++) {
        size_t diag = row[0];
        row[0] = i;
        for (j = 1; j <= nb; j++) {
            const size_t up = row[j];
            const size_t sub = diag + (a[i - 1] != b[j - 1]);
            size_t best = up + 1 < row[j - 1] + 1 ? up + 1 : row[j - 1] + 1;
            row[j] = sub < best ? sub : best;
            diag = up;
        }
    }
    return row[nb];
}

static const char *params_suggest(const char *name, size_t len)
{
    const char *best = NULL;
    size_t i, best_d = 3;
    for (i = 0; i < S6D_PLANT_PARAM_COUNT; i++) {
        const size_t d = params_distance(name, len, PARAMS_TABLE[i].name);
        if (d < best_d) {
            best_d = d;
            best = PARAMS_TABLE[i].name;
        }
    }
    return best;
}

/* One line [s, end) without its comment, trimmed; problem text into *why (static). */
static int params_line(s6d_plant_params *p, const char *s, const char *end, int lineno, int *first_line,
                       const char **why, s6d_error *err)
{
    const char *key = s, *key_end;
    const s6d_param_entry *e;
    params_value val;
    while (s < end && (isalnum((unsigned char)*s) || *s == '_' || *s == '-')) {
        s++;
    }
    key_end = s;
    if (key_end == key) {
        *why = *s == '[' ? "table headers are not accepted (entries by name alone)"
                         : (*s == '"' || *s == '\'' ? "quoted names are not accepted" : "expected `name = value`");
        return S6D_ERROR;
    }
    s = params_skip_ws(s, end);
    if (s >= end || *s != '=') {
        *why = s < end && *s == '.' ? "dotted names are not accepted" : "expected '=' after the name";
        return S6D_ERROR;
    }
    e = params_find(key, (size_t)(key_end - key));
    if (e == NULL) {
        const char *hint = params_suggest(key, (size_t)(key_end - key));
        params_fail(err, "unknown parameter '%.*s'%s%s%s", (int)(key_end - key), key, hint ? " (did you mean '" : "",
                    hint ? hint : "", hint ? "'?)" : "");
        return S6D_ERROR;
    }
    if (first_line[e - PARAMS_TABLE] != 0) {
        params_fail(err, "parameter '%s' given twice (first on line %d)", e->name, first_line[e - PARAMS_TABLE]);
        return S6D_ERROR;
    }
    s = params_value_parse(params_skip_ws(s + 1, end), end, &val);
    if (s == NULL) {
        *why = val.problem;
        return S6D_ERROR;
    }
    if (params_skip_ws(s, end) != end) {
        *why = "unexpected text after the value";
        return S6D_ERROR;
    }
    if (params_store(p, e, &val, err) != S6D_OK) {
        return S6D_ERROR;
    }
    first_line[e - PARAMS_TABLE] = lineno;
    p->overridden[e - PARAMS_TABLE] = 1;
    return S6D_OK;
}

/* Bounds of a line without its comment and surrounding blanks. */
static void params_trim(const char *start, const char *stop, const char **s, const char **end)
{
    const char *hash = stop > start ? memchr(start, '#', (size_t)(stop - start)) : NULL;
    *end = hash != NULL ? hash : stop;
    *s = params_skip_ws(start, *end);
    while (*end > *s && ((*end)[-1] == ' ' || (*end)[-1] == '\t' || (*end)[-1] == '\r')) {
        (*end)--;
    }
}

/* The first control character of [s, stop) (a tab, and a \r right before the line's \n, are
 * not), or NULL: TOML allows none, in a comment neither. */
static const char *params_control(const char *s, const char *stop)
{
    for (; s < stop; s++) {
        const unsigned char c = (unsigned char)*s;
        if ((c < 0x20 && c != '\t' && !(c == '\r' && s + 1 == stop && *stop == '\n')) || c == 0x7f) {
            return s;
        }
    }
    return NULL;
}

S6D_API int s6d_plant_apply_overrides(s6d_plant_params *params, const char *text, s6d_error *err)
{
    s6d_plant_params copy = *params;
    int first_line[S6D_PLANT_PARAM_COUNT] = {0};
    const char *line = text;
    int lineno = 1;
    s6d_error inner;
    if (text == NULL) {
        return S6D_OK;
    }
    if (strlen(text) > PARAMS_MAX_TEXT) {
        params_fail(err, "parameter_overrides: %lu characters, more than the limit of %d", (unsigned long)strlen(text),
                    PARAMS_MAX_TEXT);
        return S6D_ERROR;
    }
    while (*line != '\0') {
        const char *stop = strchr(line, '\n'), *s, *end, *why = NULL, *bad;
        if (stop == NULL) {
            stop = line + strlen(line);
        }
        if ((bad = params_control(line, stop)) != NULL) {
            params_fail(err, "parameter_overrides line %d: control character (byte 0x%02x)", lineno,
                        (unsigned)(unsigned char)*bad);
            return S6D_ERROR;
        }
        params_trim(line, stop, &s, &end);
        inner.msg[0] = '\0';
        if (s < end && params_line(&copy, s, end, lineno, first_line, &why, &inner) != S6D_OK) {
            int shown = (int)(stop - line);
            while (shown > 0 && (line[shown - 1] == '\r' || line[shown - 1] == ' ')) {
                shown--;
            }
            params_fail(err, "parameter_overrides line %d: %s: %.*s", lineno, why != NULL ? why : inner.msg,
                        shown > 160 ? 160 : shown, line);
            return S6D_ERROR;
        }
        line = *stop == '\n' ? stop + 1 : stop;
        lineno++;
    }
    if (params_check_cross(&copy, &inner) != S6D_OK) {
        params_fail(err, "parameter_overrides: %s", inner.msg);
        return S6D_ERROR;
    }
    *params = copy;
    return S6D_OK;
}
