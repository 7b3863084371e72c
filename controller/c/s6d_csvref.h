/* CSV pose references in C99: the twin of controller/reference_csv.py::load_reference_csv
 * (docs/model.md §0, §3; docs/interfaces.md §3: SI in CSV files).
 *
 * A header row naming the columns time, x, y, alpha, theta_x, theta_y, z (any order,
 * spaces around names ignored), then one row per sample; blank rows are skipped. Checked
 * as reference_csv.validate checks it, in the same order and with the same messages (each
 * naming the file, the data row and the column): a missing, unknown or repeated column; no
 * data rows; a row with another field count than the header; a field that is not a number
 * or not finite; a time not strictly after the previous row's; a pose outside ±stroke/2 of
 * its axis; a pose whose static leg voltages V_b + G⁻¹ q leave V_min … V_max.
 *
 * The grammar is one with the Python reader's (reference_csv.py, docs/limits.md §4; the shared
 * reader corpus in tests/ holds them to it), also refused there, naming data row and
 * column: a path that is not a regular file (a FIFO, a device, a folder: by stat before
 * opening) or larger than S6D_CSVREF_MAX_BYTES; bytes that are not UTF-8 (a BOM at the
 * start of the file is skipped); control characters other than tab; a line longer than
 * S6D_CSVREF_MAX_LINE bytes; more than S6D_CSVREF_MAX_LINES lines (blank ones too); a field
 * longer than S6D_CSVREF_MAX_FIELD bytes; more than S6D_CSVREF_MAX_ROWS data rows; a time
 * with |t| > S6D_CSVREF_MAX_TIME_S; a quoted field running past the end of its line. Only
 * spaces and tabs are stripped around names and numbers; numbers are Python's float()
 * grammar in ASCII digits.
 *
 * Evaluation (numpy.interp per axis): linear between rows; the first row's pose before its
 * time, the last row's after its time.
 *
 * Memory: s6d_csvref_load allocates the samples (7 doubles per row, at most
 * S6D_CSVREF_MAX_ROWS rows: 56 MB, and at most one row per two bytes of the file) with
 * malloc/realloc; s6d_csvref_free releases them.
 * Evaluation allocates nothing.
 */
#ifndef S6D_CSVREF_H
#define S6D_CSVREF_H

#include "s6d_common.h"

/* Limits (a build may set others with -D…). */
#ifndef S6D_CSVREF_MAX_ROWS
#define S6D_CSVREF_MAX_ROWS 1000000L /* data rows (100 s at 10 kHz) */
#endif
#ifndef S6D_CSVREF_MAX_LINE
#define S6D_CSVREF_MAX_LINE 1024 /* bytes of a line, its line end excluded (< 65535) */
#endif
#ifndef S6D_CSVREF_MAX_FIELD
#define S6D_CSVREF_MAX_FIELD 64 /* bytes of a field */
#endif
#ifndef S6D_CSVREF_MAX_TIME_S
#define S6D_CSVREF_MAX_TIME_S 1.0e6 /* s: the largest |time| of a row */
#endif
#ifndef S6D_CSVREF_MAX_LINES
#define S6D_CSVREF_MAX_LINES (2L * S6D_CSVREF_MAX_ROWS) /* lines of the file, blank ones too */
#endif
#ifndef S6D_CSVREF_MAX_BYTES
#define S6D_CSVREF_MAX_BYTES (256L << 20) /* bytes of the file (plant_model/inputfiles.py) */
#endif

typedef struct {
    size_t n;      /* rows */
    double *times; /* n, strictly increasing, s */
    double *poses; /* 6 n, row-major, pose order x, y, alpha, theta_x, theta_y, z (SI) */
} s6d_csvref;

/* Reads and checks the file at `path`. On S6D_OK *ref owns the samples; on S6D_ERROR
 * nothing is allocated (ref->n = 0, NULL arrays) and `err` names file, row and column. */
S6D_API int s6d_csvref_load(s6d_csvref *ref, const char *path, s6d_error *err);

/* Takes n rows of samples that did not come from a file (a restored FMU state: times n,
 * poses 6 n, malloc-ed; owned by ref from here on, freed on refusal) after the checks of a
 * file's rows: 1 <= n <= S6D_CSVREF_MAX_ROWS, finite, |time| <= S6D_CSVREF_MAX_TIME_S,
 * strictly increasing, strokes and leg voltages. `origin` names them in messages. */
S6D_API int s6d_csvref_adopt(s6d_csvref *ref, double *times, double *poses, size_t n, const char *origin,
                             s6d_error *err);

/* Releases the samples; ref is then empty (safe to call twice). */
S6D_API void s6d_csvref_free(s6d_csvref *ref);

/* The pose at time t (numpy.interp on every axis; see above). ref must hold >= 1 row. */
S6D_API void s6d_csvref_eval(const s6d_csvref *ref, double t, double r[6]);

#endif /* S6D_CSVREF_H */
