/* Test-only loops over plant_model/c/s6d_rng.h, for tests/test_native_rng.py and
 * bench/bench_rng.py: many draws per ctypes call (single-draw functions called in C), and
 * with -DRNG_LOOPS_MAIN a program writing a seed's draws to stdout (the -m32 check). */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#include "s6d_rng.h"

void rngt_raw(s6d_pcg64 *g, uint64_t *out, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i)
        out[i] = s6d_rng_next64(g);
}

void rngt_doubles(s6d_pcg64 *g, double *out, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i)
        out[i] = s6d_rng_double(g);
}

void rngt_uniforms(s6d_pcg64 *g, double lo, double hi, double *out, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i)
        out[i] = s6d_rng_uniform(g, lo, hi);
}

void rngt_normals_single(s6d_pcg64 *g, double *out, size_t n)
{
    size_t i;
    for (i = 0; i < n; ++i)
        out[i] = s6d_rng_standard_normal(g);
}

/* n normals by s6d_rng_fill_normal in blocks of sizes[0], sizes[1], … (cycling). */
void rngt_fill_blocks(s6d_pcg64 *g, double *out, size_t n, const size_t *sizes, size_t n_sizes)
{
    size_t done = 0, k = 0;
    while (done < n) {
        size_t m = sizes[k++ % n_sizes];
        if (m > n - done)
            m = n - done;
        s6d_rng_fill_normal(g, out + done, m);
        done += m;
    }
}

/* Operations in order: kind 0 count[i] normals (fill), 1 count[i] uniforms on
 * [lo[i], hi[i]), 2 count[i] doubles, 3 one single normal; results appended to out. */
void rngt_ops(s6d_pcg64 *g, const int *kind, const size_t *count, const double *lo, const double *hi,
              size_t n_ops, double *out)
{
    size_t i;
    for (i = 0; i < n_ops; ++i) {
        if (kind[i] == 0)
            s6d_rng_fill_normal(g, out, count[i]);
        else if (kind[i] == 1)
            rngt_uniforms(g, lo[i], hi[i], out, count[i]);
        else if (kind[i] == 2)
            rngt_doubles(g, out, count[i]);
        else
            out[0] = s6d_rng_standard_normal(g);
        out += kind[i] == 3 ? 1 : count[i];
    }
}

#ifdef RNG_LOOPS_MAIN
/* rng_loops SEED N: N normals, N doubles, N uniforms on [-3, 1) of default_rng(SEED), as
 * native doubles on stdout. */
int main(int argc, char **argv)
{
    s6d_pcg64 g;
    size_t i, n;
    if (argc != 3)
        return 2;
    s6d_rng_seed(&g, (uint64_t)strtoull(argv[1], NULL, 10));
    n = (size_t)strtoul(argv[2], NULL, 10);
    for (i = 0; i < 3 * n; ++i) {
        double v = i < n ? s6d_rng_standard_normal(&g) : i < 2 * n ? s6d_rng_double(&g) : s6d_rng_uniform(&g, -3.0, 1.0);
        if (fwrite(&v, sizeof v, 1, stdout) != 1)
            return 1;
    }
    return 0;
}
#endif
