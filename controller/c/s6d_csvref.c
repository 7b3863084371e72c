/* CSV pose references (see s6d_csvref.h): reading, the checks of reference_csv.validate, and
 * numpy.interp. Everything here but s6d_csvref_eval runs at initialisation only. */
#include "s6d_csvref.h"

#include <errno.h>
#include <locale.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "s6d_format.h"
#include "s6d_trajectory_config.h"

/* The reason a file cannot be read, in the Python loader's words (a folder is named so). */
static const char *csvref_reason(int code)
{
#ifdef EISDIR
    if (code == EISDIR) {
        return "it is a folder";
    }
#endif
    return strerror(code);
}

/* The columns in reference_csv.py's CSV_COLUMNS order; index 1 + j is pose coordinate j. */
static const char *const CSVREF_COLUMNS[7] = {"time", "x", "y", "alpha", "theta_x", "theta_y", "z"};
#define CSVREF_EXPECTED "('time', 'x', 'y', 'alpha', 'theta_x', 'theta_y', 'z')"

/* One line, split into fields (the csv module's excel dialect, within a line). */
typedef struct {
    char raw[S6D_CSVREF_MAX_LINE + 1];
    char cooked[S6D_CSVREF_MAX_LINE + 1];       /* the fields, unquoted, each NUL-terminated */
    unsigned short start[S6D_CSVREF_MAX_LINE + 2]; /* offset of field i in cooked */
    size_t n_fields;
    int blank;                                  /* no field holds more than spaces/tabs */
} csvref_line;

typedef struct {
    FILE *file;
    const char *path;
    s6d_error *err;
    long row;               /* data rows read so far; the header is row 0 */
    long lines;             /* lines read so far, blank ones too */
    int at_eof;
    csvref_line line;
    size_t n_cols;          /* header fields */
    char names[7][S6D_CSVREF_MAX_FIELD + 1];
    size_t order[7];        /* file column of CSVREF_COLUMNS[j] */
    size_t cap;
    s6d_csvref *ref;
} csvref_reader;

static int csvref_fail(csvref_reader *rd, const char *fmt, ...)
{
    va_list ap;
    if (rd->err != NULL) {
        va_start(ap, fmt);
        vsnprintf(rd->err->msg, sizeof rd->err->msg, fmt, ap);
        va_end(ap);
    }
    return S6D_ERROR;
}

/* repr(str) of Python for the text of a field (quotes chosen as Python chooses them). */
static void csvref_repr(const char *s, char *out, size_t size)
{
    char q = (strchr(s, '\'') != NULL && strchr(s, '"') == NULL) ? '"' : '\'';
    size_t k = 0;
    out[k++] = q;
    for (; *s && k + 5 < size; ++s) {
        unsigned char c = (unsigned char)*s;
        if (c == '\\' || c == (unsigned char)q) {
            out[k++] = '\\';
            out[k++] = (char)c;
        } else if (c == '\t') {
            out[k++] = '\\';
            out[k++] = 't';
        } else if (c < 0x20 || c == 0x7f) {
            k += (size_t)snprintf(out + k, size - k, "\\x%02x", c);
        } else {
            out[k++] = (char)c;
        }
    }
    out[k++] = q;
    out[k] = '\0';
}

/* "<path>, data row r (line r+1), column 'name'" as reference_csv._where writes it; row 0 is
 * the header row; column NULL: none. `column` is already quoted (or a number). */
static const char *csvref_where(const csvref_reader *rd, long row, const char *column, char *buf, size_t size)
{
    size_t k = (size_t)snprintf(buf, size, "%s", rd->path);
    if (row > 0 && k < size) {
        k += (size_t)snprintf(buf + k, size - k, ", data row %ld (line %ld)", row, row + 1);
    } else if (row == 0 && k < size) {
        k += (size_t)snprintf(buf + k, size - k, ", header row (line 1)");
    }
    if (column != NULL && k < size) {
        snprintf(buf + k, size - k, ", column %s", column);
    }
    return buf;
}

/* The row being read: 0 while it is the header, else the data row's number. */
static long csvref_this_row(const csvref_reader *rd)
{
    return rd->n_cols > 0 ? rd->row + 1 : 0;
}

/* The quoted name of data column c (the header's), or its 1-based number (header, past it). */
static const char *csvref_column(const csvref_reader *rd, size_t c, char *buf, size_t size)
{
    if (rd->n_cols > 0 && c < rd->n_cols) {
        csvref_repr(rd->names[c], buf, size);
    } else {
        snprintf(buf, size, "%lu", (unsigned long)(c + 1));
    }
    return buf;
}

static int csvref_fail_at(csvref_reader *rd, long row, const char *column, const char *what)
{
    char where[400];
    return csvref_fail(rd, "%s: %s", csvref_where(rd, row, column, where, sizeof where), what);
}

/* ------------------------------------------------------------------------------------
 * reading lines: UTF-8, control characters, length */

/* Bytes of the UTF-8 sequence at s (n bytes left), 0 when it is not well-formed UTF-8. */
static size_t csvref_utf8(const unsigned char *s, size_t n)
{
    size_t len, i;
    unsigned char lo = 0x80, hi = 0xBF;
    if (s[0] < 0x80) {
        return 1;
    }
    if (s[0] >= 0xC2 && s[0] <= 0xDF) {
        len = 2;
    } else if (s[0] >= 0xE0 && s[0] <= 0xEF) {
        len = 3;
        lo = s[0] == 0xE0 ? 0xA0 : 0x80; /* no overlong forms */
        hi = s[0] == 0xED ? 0x9F : 0xBF; /* no surrogates */
    } else if (s[0] >= 0xF0 && s[0] <= 0xF4) {
        len = 4;
        lo = s[0] == 0xF0 ? 0x90 : 0x80;
        hi = s[0] == 0xF4 ? 0x8F : 0xBF; /* <= U+10FFFF */
    } else {
        return 0;
    }
    if (n < len || s[1] < lo || s[1] > hi) {
        return 0;
    }
    for (i = 2; i < len; ++i) {
        if (s[i] < 0x80 || s[i] > 0xBF) {
            return 0;
        }
    }
    return len;
}

/* The next line into rd->line.raw (line end removed): 1, or 0 at the end of the file. */
static int csvref_read_line(csvref_reader *rd, size_t *len, int *too_long)
{
    int c;
    size_t n = 0;
    *too_long = 0;
    c = getc(rd->file);
    if (c == EOF) {
        return 0;
    }
    while (c != EOF && c != '\n' && c != '\r') {
        if (n == S6D_CSVREF_MAX_LINE) {
            *too_long = 1;
            break;
        }
        rd->line.raw[n++] = (char)c;
        c = getc(rd->file);
    }
    if (c == '\r') {
        c = getc(rd->file);
        if (c != '\n' && c != EOF) {
            ungetc(c, rd->file);
        }
    }
    rd->line.raw[n] = '\0';
    *len = n;
    return 1;
}

/* A byte the file may not hold: message naming row and column. */
static int csvref_bad_byte(csvref_reader *rd, size_t field, const unsigned char *at, const char *what)
{
    char col[S6D_CSVREF_MAX_FIELD + 8], msg[120];
    snprintf(msg, sizeof msg, "%s (byte 0x%02x): a CSV reference is UTF-8 text", what, at[0]);
    return csvref_fail_at(rd, csvref_this_row(rd), csvref_column(rd, field, col, sizeof col), msg);
}

/* Splits raw[0 … n) into fields like csv.reader (excel dialect): a field starting with a
 * quote runs to the closing quote ("" is a quote inside), the rest of it taken literally. */
static int csvref_split(csvref_reader *rd, size_t n)
{
    csvref_line *ln = &rd->line;
    const unsigned char *s = (const unsigned char *)ln->raw;
    size_t i = 0, k = 0, f0 = 0, len;
    int quoted = 0, at_start = 1;
    char col[S6D_CSVREF_MAX_FIELD + 8], msg[80];
    ln->n_fields = 0;
    ln->blank = 1;
    ln->start[0] = 0;
    while (i <= n) {
        if (i == n || (s[i] == ',' && !quoted)) { /* end of a field */
            if (quoted) {
                return csvref_fail_at(rd, csvref_this_row(rd), csvref_column(rd, ln->n_fields, col, sizeof col),
                                      "a quoted field runs past the end of its line");
            }
            if (k - f0 > S6D_CSVREF_MAX_FIELD) {
                snprintf(msg, sizeof msg, "field longer than %d bytes", S6D_CSVREF_MAX_FIELD);
                return csvref_fail_at(rd, csvref_this_row(rd), csvref_column(rd, ln->n_fields, col, sizeof col), msg);
            }
            ln->cooked[k++] = '\0';
            ln->start[++ln->n_fields] = (unsigned short)k;
            f0 = k;
            at_start = 1;
            ++i;
            continue;
        }
        if (s[i] < 0x20 ? s[i] != '\t' : s[i] == 0x7f) {
            return csvref_bad_byte(rd, ln->n_fields, s + i, "control character");
        }
        len = csvref_utf8(s + i, n - i);
        if (len == 0) {
            return csvref_bad_byte(rd, ln->n_fields, s + i, "not UTF-8");
        }
        if (s[i] == '"' && (at_start || quoted)) {
            if (at_start) {
                quoted = 1;
            } else if (i + 1 < n && s[i + 1] == '"') {
                ln->cooked[k++] = '"';
                ++i;
            } else {
                quoted = 0; /* what follows the closing quote is taken literally */
            }
            at_start = 0;
            ++i;
            continue;
        }
        at_start = 0;
        if (s[i] != ' ' && s[i] != '\t') {
            ln->blank = 0;
        }
        memcpy(ln->cooked + k, s + i, len);
        k += len;
        i += len;
    }
    if (n == 0) {
        ln->n_fields = 0; /* an empty line is an empty row */
    }
    return S6D_OK;
}

/* The next row that is not blank into rd->line: 1, 0 at the end of the file, -1 refused. */
static int csvref_next_row(csvref_reader *rd)
{
    size_t n, i, commas;
    int too_long;
    char col[S6D_CSVREF_MAX_FIELD + 8], msg[80];
    while (csvref_read_line(rd, &n, &too_long)) {
        if (++rd->lines > S6D_CSVREF_MAX_LINES) {
            snprintf(msg, sizeof msg, "more than %ld lines (blank ones too)", (long)S6D_CSVREF_MAX_LINES);
            csvref_fail_at(rd, csvref_this_row(rd), "'time'", msg);
            return -1;
        }
        if (too_long) {
            for (i = 0, commas = 0; i < n; ++i) {
                commas += rd->line.raw[i] == ',';
            }
            snprintf(msg, sizeof msg, "line longer than %d bytes", S6D_CSVREF_MAX_LINE);
            csvref_fail_at(rd, csvref_this_row(rd), csvref_column(rd, commas, col, sizeof col), msg);
            return -1;
        }
        if (csvref_split(rd, n) != S6D_OK) {
            return -1;
        }
        if (!rd->line.blank) {
            return 1;
        }
    }
    if (ferror(rd->file)) {
        csvref_fail(rd, "%s: cannot read reference file: %s", rd->path, csvref_reason(errno));
        return -1;
    }
    return 0;
}

static const char *csvref_field(const csvref_reader *rd, size_t c)
{
    return rd->line.cooked + rd->line.start[c];
}

/* The text between leading and trailing spaces/tabs of s, copied into out (size > strlen(s)). */
static char *csvref_strip(const char *s, char *out)
{
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == ' ' || s[n - 1] == '\t')) {
        --n;
    }
    while (n > 0 && (*s == ' ' || *s == '\t')) {
        ++s;
        --n;
    }
    memcpy(out, s, n);
    out[n] = '\0';
    return out;
}

/* ------------------------------------------------------------------------------------
 * the header (reference_csv.validate, first part) */

static int csvref_find(const char *name)
{
    int j;
    for (j = 0; j < 7; ++j) {
        if (strcmp(name, CSVREF_COLUMNS[j]) == 0) {
            return j;
        }
    }
    return -1;
}

static int csvref_header(csvref_reader *rd)
{
    char name[S6D_CSVREF_MAX_FIELD + 1], other[S6D_CSVREF_MAX_FIELD + 1], q[S6D_CSVREF_MAX_FIELD + 8];
    char list[400], msg[480];
    size_t c, d, k, n = rd->line.n_fields;
    int j, seen[7] = {0};
    for (c = 0; c < n; ++c) {
        csvref_repr(csvref_strip(csvref_field(rd, c), name), q, sizeof q);
        if (csvref_find(name) < 0) {
            snprintf(msg, sizeof msg, "unknown column in header (column %lu); expected %s", (unsigned long)(c + 1),
                     CSVREF_EXPECTED);
            return csvref_fail_at(rd, -1, q, msg);
        }
        for (d = 0; d < n; ++d) {
            if (d != c && strcmp(csvref_strip(csvref_field(rd, d), other), name) == 0) {
                return csvref_fail_at(rd, -1, q, "column given twice in header");
            }
        }
    }
    /* n <= 7 from here: every name is a column, none twice */
    for (c = 0; c < n; ++c) {
        csvref_strip(csvref_field(rd, c), rd->names[c]);
        j = csvref_find(rd->names[c]);
        rd->order[j] = c;
        seen[j] = 1;
    }
    rd->n_cols = n;
    for (j = 0; j < 7; ++j) {
        if (!seen[j]) {
            for (c = 0, k = (size_t)snprintf(list, sizeof list, "["); c < n && k < sizeof list; ++c) {
                csvref_repr(rd->names[c], q, sizeof q);
                k += (size_t)snprintf(list + k, sizeof list - k, "%s%s", c ? ", " : "", q);
            }
            if (k < sizeof list) {
                snprintf(list + k, sizeof list - k, "]");
            }
            csvref_repr(CSVREF_COLUMNS[j], q, sizeof q);
            snprintf(msg, sizeof msg, "missing column (header has %s)", list);
            return csvref_fail_at(rd, -1, q, msg);
        }
    }
    return S6D_OK;
}

/* ------------------------------------------------------------------------------------
 * numbers: Python's float() grammar, converted by strtod in any locale */

/* digitpart ::= digit (["_"] digit)*, copied without the underscores; returns its length in s. */
static size_t csvref_digits(const char *s, char *out, size_t *k)
{
    size_t i = 0;
    while (s[i] >= '0' && s[i] <= '9') {
        out[(*k)++] = s[i++];
        if (s[i] == '_' && s[i + 1] >= '0' && s[i + 1] <= '9') {
            ++i;
        }
    }
    return i;
}

static int csvref_ieq(const char *a, const char *b)
{
    for (; *a && *b; ++a, ++b) {
        if ((*a | 0x20) != *b) {
            return 0;
        }
    }
    return *a == *b;
}

/* float(text) of Python: 1 and *v, or 0 when Python raises ValueError. */
static int csvref_number(const char *text, double *v)
{
    char s[S6D_CSVREF_MAX_FIELD + 1], clean[S6D_CSVREF_MAX_FIELD + 16], *end;
    const char *p = csvref_strip(text, s), *point = localeconv()->decimal_point;
    size_t k = 0, i, ni, nf = 0, np = strlen(point);
    double sign = 1.0;
    if (*p == '+' || *p == '-') {
        sign = *p == '-' ? -1.0 : 1.0;
        clean[k++] = *p++;
    }
    if (csvref_ieq(p, "inf") || csvref_ieq(p, "infinity") || csvref_ieq(p, "nan")) {
        *v = (p[0] | 0x20) == 'n' ? NAN : sign * HUGE_VAL;
        return 1;
    }
    ni = csvref_digits(p, clean, &k);
    p += ni;
    if (*p == '.') {
        for (i = 0; i < np; ++i) {
            clean[k++] = point[i];
        }
        nf = csvref_digits(++p, clean, &k);
        p += nf;
    }
    if (ni == 0 && nf == 0) {
        return 0;
    }
    if (*p == 'e' || *p == 'E') {
        clean[k++] = *p++;
        if (*p == '+' || *p == '-') {
            clean[k++] = *p++;
        }
        ni = csvref_digits(p, clean, &k);
        if (ni == 0) {
            return 0;
        }
        p += ni;
    }
    if (*p != '\0') {
        return 0;
    }
    clean[k] = '\0';
    *v = strtod(clean, &end);
    return *end == '\0';
}

/* ------------------------------------------------------------------------------------
 * data rows (reference_csv.validate, second part) */

static int csvref_grow(csvref_reader *rd)
{
    s6d_csvref *ref = rd->ref;
    size_t cap = rd->cap ? 2 * rd->cap : 1024;
    double *t, *q;
    if (cap > (size_t)S6D_CSVREF_MAX_ROWS) {
        cap = (size_t)S6D_CSVREF_MAX_ROWS;
    }
    t = (double *)realloc(ref->times, cap * sizeof *t);
    if (t != NULL) {
        ref->times = t;
    }
    q = t != NULL ? (double *)realloc(ref->poses, 6 * cap * sizeof *q) : NULL;
    if (q == NULL) {
        return csvref_fail(rd, "%s: out of memory for %lu data rows", rd->path, (unsigned long)cap);
    }
    ref->poses = q;
    rd->cap = cap;
    return S6D_OK;
}

static int csvref_data_row(csvref_reader *rd)
{
    char col[S6D_CSVREF_MAX_FIELD + 8], val[S6D_CSVREF_MAX_FIELD * 2 + 8], msg[200], num[S6D_FORMAT_MAX];
    size_t n = rd->line.n_fields, j;
    long r = ++rd->row;
    double v, out[7];
    if (r > S6D_CSVREF_MAX_ROWS) {
        snprintf(msg, sizeof msg, "more than %ld data rows", S6D_CSVREF_MAX_ROWS);
        return csvref_fail_at(rd, r, "'time'", msg);
    }
    if (n != rd->n_cols) {
        csvref_repr(rd->names[n < rd->n_cols - 1 ? n : rd->n_cols - 1], col, sizeof col);
        snprintf(msg, sizeof msg, "row has %lu fields, header has %lu", (unsigned long)n, (unsigned long)rd->n_cols);
        return csvref_fail_at(rd, r, col, msg);
    }
    for (j = 0; j < 7; ++j) {
        const char *text = csvref_field(rd, rd->order[j]);
        csvref_repr(CSVREF_COLUMNS[j], col, sizeof col);
        csvref_repr(text, val, sizeof val);
        if (!csvref_number(text, &v)) {
            snprintf(msg, sizeof msg, "not a number: %s", val);
            return csvref_fail_at(rd, r, col, msg);
        }
        if (!isfinite(v)) {
            snprintf(msg, sizeof msg, "not finite: %s", val);
            return csvref_fail_at(rd, r, col, msg);
        }
        if (j == 0 && !(fabs(v) <= S6D_CSVREF_MAX_TIME_S)) {
            s6d_format_repr(v, num);
            snprintf(msg, sizeof msg, "time %s s lies beyond the longest reference, |time| <= %g s", num,
                     S6D_CSVREF_MAX_TIME_S);
            return csvref_fail_at(rd, r, col, msg);
        }
        out[j] = v;
    }
    if ((size_t)r > rd->cap && csvref_grow(rd) != S6D_OK) {
        return S6D_ERROR;
    }
    rd->ref->times[r - 1] = out[0];
    memcpy(rd->ref->poses + 6 * (r - 1), out + 1, 6 * sizeof *out);
    rd->ref->n = (size_t)r;
    return S6D_OK;
}

/* ------------------------------------------------------------------------------------
 * the whole table (reference_csv.validate, last part) */

static int csvref_check_times(csvref_reader *rd)
{
    const double *t = rd->ref->times;
    char a[S6D_FORMAT_MAX], b[S6D_FORMAT_MAX], msg[200];
    size_t i;
    for (i = 1; i < rd->ref->n; ++i) {
        if (!(t[i] > t[i - 1])) {
            s6d_format_repr(t[i], a);
            s6d_format_repr(t[i - 1], b);
            snprintf(msg, sizeof msg, "%s: %s after %s (must increase strictly)",
                     t[i] == t[i - 1] ? "duplicate time" : "time goes backwards", a, b);
            return csvref_fail_at(rd, (long)i + 1, "'time'", msg);
        }
    }
    return S6D_OK;
}

static int csvref_check_strokes(csvref_reader *rd)
{
    const double *q = rd->ref->poses;
    char a[S6D_FORMAT_MAX], b[S6D_FORMAT_MAX], col[16], msg[200];
    size_t i;
    int j;
    for (i = 0; i < rd->ref->n; ++i) {
        for (j = 0; j < 6; ++j) {
            if (fabs(q[6 * i + j]) > S6D_TRAJ_STROKE_HALF[j] * (1 + S6D_TRAJ_BOUND_RTOL)) {
                s6d_format_repr(q[6 * i + j], a);
                s6d_format_repr(S6D_TRAJ_STROKE_HALF[j], b);
                csvref_repr(CSVREF_COLUMNS[1 + j], col, sizeof col);
                snprintf(msg, sizeof msg, "%s is outside the stroke \xc2\xb1%s about home (\xc2\xa7" "3)", a, b);
                return csvref_fail_at(rd, (long)i + 1, col, msg);
            }
        }
    }
    return S6D_OK;
}

static int csvref_check_volts(csvref_reader *rd)
{
    const double *q = rd->ref->poses, *g;
    const double tol = S6D_TRAJ_BOUND_RTOL * (S6D_TRAJ_V_MAX - S6D_TRAJ_V_MIN);
    char v[S6D_FORMAT_MAX], lo[S6D_FORMAT_MAX], hi[S6D_FORMAT_MAX], col[16], msg[300];
    size_t i;
    int leg, j, big;
    double volts;
    for (i = 0; i < rd->ref->n; ++i) {
        for (leg = 0; leg < 6; ++leg) {
            g = S6D_TRAJ_GINV + 6 * leg;
            for (j = 0, volts = 0.0; j < 6; ++j) {
                volts += q[6 * i + j] * g[j];
            }
            volts = S6D_TRAJ_V_BIAS + volts;
            if (!(volts < S6D_TRAJ_V_MIN - tol || volts > S6D_TRAJ_V_MAX + tol)) {
                continue;
            }
            for (j = 1, big = 0; j < 6; ++j) {
                big = fabs(g[j] * q[6 * i + j]) > fabs(g[big] * q[6 * i + big]) ? j : big;
            }
            s6d_format_fixed(volts, 3, v);
            s6d_format_repr(S6D_TRAJ_V_MIN, lo);
            s6d_format_repr(S6D_TRAJ_V_MAX, hi);
            csvref_repr(CSVREF_COLUMNS[1 + big], col, sizeof col);
            snprintf(msg, sizeof msg,
                     "the pose needs %s V on leg d%d, outside %s \xe2\x80\xa6 %s V (static inverse, \xc2\xa7" "3; "
                     "largest share from %s)",
                     v, leg + 1, lo, hi, col);
            return csvref_fail_at(rd, (long)i + 1, col, msg);
        }
    }
    return S6D_OK;
}

/* ------------------------------------------------------------------------------------ */

static int csvref_read(csvref_reader *rd)
{
    int got = csvref_next_row(rd);
    if (got < 0) {
        return S6D_ERROR;
    }
    if (got == 0) {
        return csvref_fail_at(rd, 1, "'time'", "empty file (no header, no data rows)");
    }
    if (csvref_header(rd) != S6D_OK) {
        return S6D_ERROR;
    }
    while ((got = csvref_next_row(rd)) > 0) {
        if (csvref_data_row(rd) != S6D_OK) {
            return S6D_ERROR;
        }
    }
    if (got < 0) {
        return S6D_ERROR;
    }
    if (rd->ref->n == 0) {
        return csvref_fail_at(rd, 1, "'time'", "the file has no data rows");
    }
    if (csvref_check_times(rd) != S6D_OK || csvref_check_strokes(rd) != S6D_OK) {
        return S6D_ERROR;
    }
    return csvref_check_volts(rd);
}

/* What a file of mode `mode` is when it is not a regular file (NULL: it is one), as
 * plant_model/inputfiles.py words it. */
static const char *csvref_not_regular(unsigned long mode)
{
    if (S_ISREG(mode)) {
        return NULL;
    }
    if (S_ISDIR(mode)) {
        return "a folder";
    }
#ifdef S_ISFIFO
    if (S_ISFIFO(mode)) {
        return "a FIFO (named pipe)";
    }
#endif
#ifdef S_ISCHR
    if (S_ISCHR(mode)) {
        return "a character device";
    }
#endif
#ifdef S_ISBLK
    if (S_ISBLK(mode)) {
        return "a block device";
    }
#endif
#ifdef S_ISSOCK
    if (S_ISSOCK(mode)) {
        return "a socket";
    }
#endif
    return "not a regular file";
}

/* Opens rd->path if stat says it is a regular file within S6D_CSVREF_MAX_BYTES (so a FIFO
 * or a device is never opened: nothing blocks, nothing endless is read), and skips a UTF-8
 * BOM at its start. */
static int csvref_open(csvref_reader *rd)
{
    struct stat st;
    const char *kind;
    int c;
    if (stat(rd->path, &st) != 0) {
        return csvref_fail(rd, "%s: cannot read reference file: %s", rd->path, csvref_reason(errno));
    }
    if ((kind = csvref_not_regular((unsigned long)st.st_mode)) != NULL) {
        return csvref_fail(rd, "%s: cannot read reference file: it is %s, not a regular file (a CSV reference must be "
                           "a file)", rd->path, kind);
    }
    if ((long long)st.st_size > (long long)S6D_CSVREF_MAX_BYTES) {
        return csvref_fail(rd, "%s: cannot read reference file: it is %lld bytes, more than the limit of %lld bytes "
                           "for a CSV reference", rd->path, (long long)st.st_size, (long long)S6D_CSVREF_MAX_BYTES);
    }
    rd->file = fopen(rd->path, "rb");
    if (rd->file == NULL) {
        return csvref_fail(rd, "%s: cannot read reference file: %s", rd->path, csvref_reason(errno));
    }
    if ((c = getc(rd->file)) != 0xEF || (c = getc(rd->file)) != 0xBB || (c = getc(rd->file)) != 0xBF) {
        rewind(rd->file); /* no BOM */
    }
    return S6D_OK;
}

S6D_API int s6d_csvref_load(s6d_csvref *ref, const char *path, s6d_error *err)
{
    csvref_reader rd;
    int status;
    memset(&rd, 0, sizeof rd);
    ref->n = 0;
    ref->times = ref->poses = NULL;
    rd.path = path;
    rd.err = err;
    rd.ref = ref;
    if (csvref_open(&rd) != S6D_OK) {
        return S6D_ERROR;
    }
    status = csvref_read(&rd);
    fclose(rd.file);
    if (status != S6D_OK) {
        s6d_csvref_free(ref);
    }
    return status;
}

/* The per-value checks of csvref_data_row on adopted samples (row r, 1-based). */
static int csvref_check_values(csvref_reader *rd)
{
    char num[S6D_FORMAT_MAX], col[16], msg[200];
    size_t i;
    int j;
    for (i = 0; i < rd->ref->n; ++i) {
        for (j = 0; j < 7; ++j) {
            const double v = j == 0 ? rd->ref->times[i] : rd->ref->poses[6 * i + j - 1];
            csvref_repr(CSVREF_COLUMNS[j], col, sizeof col);
            if (!isfinite(v) || (j == 0 && !(fabs(v) <= S6D_CSVREF_MAX_TIME_S))) {
                s6d_format_repr(v, num);
                snprintf(msg, sizeof msg, "%s is not finite or |time| > %g s", num, S6D_CSVREF_MAX_TIME_S);
                return csvref_fail_at(rd, (long)i + 1, col, msg);
            }
        }
    }
    return S6D_OK;
}

S6D_API int s6d_csvref_adopt(s6d_csvref *ref, double *times, double *poses, size_t n, const char *origin,
                             s6d_error *err)
{
    csvref_reader rd;
    int status;
    memset(&rd, 0, sizeof rd);
    rd.path = origin;
    rd.err = err;
    rd.ref = ref;
    rd.n_cols = 7;
    ref->times = times;
    ref->poses = poses;
    ref->n = n;
    if (n == 0 || n > (size_t)S6D_CSVREF_MAX_ROWS || times == NULL || poses == NULL) {
        status = csvref_fail(&rd, "%s: %lu rows, a table holds 1 … %ld", origin, (unsigned long)n,
                             (long)S6D_CSVREF_MAX_ROWS);
    } else {
        status = csvref_check_values(&rd) == S6D_OK && csvref_check_times(&rd) == S6D_OK &&
                         csvref_check_strokes(&rd) == S6D_OK
                     ? csvref_check_volts(&rd)
                     : S6D_ERROR;
    }
    if (status != S6D_OK) {
        s6d_csvref_free(ref);
    }
    return status;
}

S6D_API void s6d_csvref_free(s6d_csvref *ref)
{
    free(ref->times);
    free(ref->poses);
    ref->times = ref->poses = NULL;
    ref->n = 0;
}

/* numpy.interp(t, times, poses[:, j]) for every j (numpy/_core/src/multiarray/compiled_base.c). */
S6D_API void s6d_csvref_eval(const s6d_csvref *ref, double t, double r[6])
{
    const double *x = ref->times, *f;
    size_t n = ref->n, lo = 0, hi = n, mid, j = 0;
    int a;
    double slope, v;
    if (t != t) { /* numpy: NaN in, NaN out */
        for (a = 0; a < 6; ++a) {
            r[a] = t;
        }
        return;
    }
    if (n == 1 || !(t > x[0])) { /* before the first row (and a single row) */
        memcpy(r, ref->poses, 6 * sizeof *r);
        return;
    }
    if (t >= x[n - 1]) { /* at and after the last row */
        memcpy(r, ref->poses + 6 * (n - 1), 6 * sizeof *r);
        return;
    }
    while (lo < hi) { /* the last j with x[j] <= t */
        mid = lo + (hi - lo) / 2;
        if (t >= x[mid]) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    j = lo - 1;
    f = ref->poses + 6 * j;
    for (a = 0; a < 6; ++a) {
        if (x[j] == t) {
            r[a] = f[a];
            continue;
        }
        slope = (f[6 + a] - f[a]) / (x[j + 1] - x[j]);
        v = slope * (t - x[j]) + f[a];
        if (v != v) { /* numpy: if NaN one way, try the other */
            v = slope * (t - x[j + 1]) + f[6 + a];
            if (v != v && f[a] == f[6 + a]) {
                v = f[a];
            }
        }
        r[a] = v;
    }
}
