/* Python-style numbers for messages (see s6d_format.h). */
#include "s6d_format.h"

#include <locale.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The decimal digits of "%.*e" output and its exponent, whatever the locale's point. */
static int format_digits(const char *buf, char digits[20], int *exp10)
{
    int n = 0;
    const char *s = buf;
    for (; *s && *s != 'e' && *s != 'E'; ++s) {
        if (*s >= '0' && *s <= '9' && n < 19) {
            digits[n++] = *s;
        }
    }
    digits[n] = '\0';
    *exp10 = (*s) ? (int)strtol(s + 1, NULL, 10) : 0;
    return n;
}

/* The shortest digit string (1 … 17 digits) that reads back as x (x finite, x != 0). */
static int format_shortest(double x, char digits[20], int *exp10)
{
    char buf[S6D_FORMAT_MAX];
    int p;
    for (p = 1; p < 17; ++p) {
        snprintf(buf, sizeof buf, "%.*e", p - 1, x);
        if (strtod(buf, NULL) == x) { /* same locale both ways */
            break;
        }
    }
    snprintf(buf, sizeof buf, "%.*e", p - 1, x);
    return format_digits(buf, digits, exp10);
}

S6D_API void s6d_format_repr(double x, char out[S6D_FORMAT_MAX])
{
    char d[20];
    int e, n, i, k = 0;
    if (x != x) {
        strcpy(out, "nan");
        return;
    }
    if (isinf(x)) {
        strcpy(out, x > 0 ? "inf" : "-inf");
        return;
    }
    if (x == 0.0) {
        strcpy(out, signbit(x) ? "-0.0" : "0.0");
        return;
    }
    n = format_shortest(x, d, &e);
    if (x < 0) {
        out[k++] = '-';
    }
    if (e < -4 || e >= 16) { /* d.ddde±XX */
        out[k++] = d[0];
        if (n > 1) {
            out[k++] = '.';
            for (i = 1; i < n; ++i) {
                out[k++] = d[i];
            }
        }
        snprintf(out + k, S6D_FORMAT_MAX - (size_t)k, "e%c%02d", e < 0 ? '-' : '+', e < 0 ? -e : e);
        return;
    }
    if (e < 0) { /* 0.000ddd */
        out[k++] = '0';
        out[k++] = '.';
        for (i = 0; i < -e - 1; ++i) {
            out[k++] = '0';
        }
        for (i = 0; i < n; ++i) {
            out[k++] = d[i];
        }
    } else { /* ddd.ddd, ddd00.0 */
        for (i = 0; i <= e; ++i) {
            out[k++] = i < n ? d[i] : '0';
        }
        out[k++] = '.';
        if (n <= e + 1) {
            out[k++] = '0';
        }
        for (i = e + 1; i < n; ++i) {
            out[k++] = d[i];
        }
    }
    out[k] = '\0';
}

S6D_API void s6d_format_fixed(double x, int decimals, char out[S6D_FORMAT_MAX])
{
    char buf[S6D_FORMAT_MAX * 2];
    const char *point = localeconv()->decimal_point;
    size_t np = strlen(point), i, k = 0;
    if (!(fabs(x) < 1e20) || decimals < 0 || decimals > 17) {
        s6d_format_repr(x, out);
        return;
    }
    snprintf(buf, sizeof buf, "%.*f", decimals, x);
    for (i = 0; buf[i] && k + 1 < S6D_FORMAT_MAX;) {
        if (np > 0 && strncmp(buf + i, point, np) == 0) {
            out[k++] = '.';
            i += np;
        } else {
            out[k++] = buf[i++];
        }
    }
    out[k] = '\0';
}
