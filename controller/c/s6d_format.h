/* Numbers in error messages, written as Python writes them, whatever the C locale.
 *
 * The C twins' messages quote values the way the Python reference's messages do
 * (repr(float): the shortest digits that read back, '1e-06', '0.35', '100.0'), so a
 * message of the C and of the Python for the same input can be compared as text. An FMU
 * host may have called setlocale(): printf would then write a decimal comma; these
 * functions always write a point.
 */
#ifndef S6D_FORMAT_H
#define S6D_FORMAT_H

#include "s6d_common.h"

enum { S6D_FORMAT_MAX = 40 }; /* bytes of every buffer below, terminating NUL included */

/* repr(x) of Python 3 (float_repr_style 'short'): fixed notation for 1e-4 <= |x| < 1e16
 * with at least one fractional digit, otherwise d.ddde±XX; "nan", "inf", "-inf". */
S6D_API void s6d_format_repr(double x, char out[S6D_FORMAT_MAX]);

/* f"{x:.{decimals}f}" of Python (0 <= decimals <= 17; |x| < 1e20, else as repr). */
S6D_API void s6d_format_fixed(double x, int decimals, char out[S6D_FORMAT_MAX]);

#endif /* S6D_FORMAT_H */
