/* s6d_csv: a block of doubles as CSV text, every value its shortest round-trip digits.
 *
 * The digits come from Ryu (Ulf Adams, ryu/, Boost Software License 1.0): the shortest
 * decimal that reads back to the same double. They are laid out as Python's repr()
 * lays them out (positional for decimal exponents -4 ... 15, "1.5e-05" style otherwise;
 * "50.0", "-0.0", "nan", "inf", "-inf"), so a file written with this reads like one
 * written with repr(), at a few tens of ns per value instead of ~1 µs.
 *
 * s6d_csv_rows: rows 0 ... nrows-1 of a column-major block (column j starts at
 * block + j * ld), comma-separated, each row ended by '\n'. `out` must hold
 * nrows * (ncols * S6D_CSV_MAX_VALUE) bytes; returns the number of bytes written.
 */
#include <stdint.h>
#include <string.h>

#include "ryu/d2s.c"

#define S6D_CSV_MAX_VALUE 25 /* "-2.2250738585072014e-308" and a separator */

static int s6d_digits(uint64_t m, char *d) {
  char tmp[20];
  int n = 0;
  do {
    tmp[n++] = (char)('0' + (int)(m % 10));
    m /= 10;
  } while (m);
  for (int i = 0; i < n; ++i) d[i] = tmp[n - 1 - i];
  return n;
}

static int s6d_exponent(int x, char *out) {
  int k = 0;
  out[k++] = 'e';
  out[k++] = x < 0 ? '-' : '+';
  if (x < 0) x = -x;
  if (x >= 100) out[k++] = (char)('0' + x / 100);
  out[k++] = (char)('0' + (x / 10) % 10);
  out[k++] = (char)('0' + x % 10);
  return k;
}

/* One double as repr() writes it; returns its length. */
static int s6d_shortest(double f, char *out) {
  const uint64_t bits = double_to_bits(f);
  const int sign = (int)(bits >> 63);
  const uint64_t mant = bits & ((1ull << DOUBLE_MANTISSA_BITS) - 1);
  const uint32_t expo = (uint32_t)((bits >> DOUBLE_MANTISSA_BITS) & 0x7ffu);
  int k = 0;
  if (expo == 0x7ffu) {
    if (mant) {
      memcpy(out, "nan", 3);
      return 3;
    }
    if (sign) out[k++] = '-';
    memcpy(out + k, "inf", 3);
    return k + 3;
  }
  if (sign) out[k++] = '-';
  if (expo == 0 && mant == 0) {
    memcpy(out + k, "0.0", 3);
    return k + 3;
  }
  floating_decimal_64 v;
  if (d2d_small_int(mant, expo, &v)) {
    while (v.mantissa % 10 == 0) {
      v.mantissa /= 10;
      ++v.exponent;
    }
  } else {
    v = d2d(mant, expo);
  }
  char d[20];
  const int n = s6d_digits(v.mantissa, d);
  const int x = v.exponent + n - 1; /* decimal exponent of the first digit */
  if (x >= -4 && x < 16) {
    if (x >= 0) {
      if (n > x + 1) {
        memcpy(out + k, d, (size_t)(x + 1));
        k += x + 1;
        out[k++] = '.';
        memcpy(out + k, d + x + 1, (size_t)(n - x - 1));
        k += n - x - 1;
      } else {
        memcpy(out + k, d, (size_t)n);
        k += n;
        for (int i = n; i <= x; ++i) out[k++] = '0';
        out[k++] = '.';
        out[k++] = '0';
      }
    } else {
      out[k++] = '0';
      out[k++] = '.';
      for (int i = 0; i < -x - 1; ++i) out[k++] = '0';
      memcpy(out + k, d, (size_t)n);
      k += n;
    }
    return k;
  }
  out[k++] = d[0];
  if (n > 1) {
    out[k++] = '.';
    memcpy(out + k, d + 1, (size_t)(n - 1));
    k += n - 1;
  }
  return k + s6d_exponent(x, out + k);
}

__attribute__((visibility("default"))) size_t s6d_csv_rows(const double *block, size_t nrows, size_t ncols,
                                                           size_t ld, char *out) {
  char *p = out;
  for (size_t r = 0; r < nrows; ++r) {
    for (size_t c = 0; c < ncols; ++c) {
      p += s6d_shortest(block[c * ld + r], p);
      *p++ = (c + 1 < ncols) ? ',' : '\n';
    }
  }
  return (size_t)(p - out);
}

__attribute__((visibility("default"))) int s6d_csv_max_value(void) { return S6D_CSV_MAX_VALUE; }
