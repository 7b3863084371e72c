/* Bench helper (bench/bench_worst_case.py): step an instantiated FMI 2.0 co-simulation
 * FMU n times and time every fmi2DoStep in CPU time of the calling thread
 * (CLOCK_THREAD_CPUTIME_ID: time the thread was scheduled out is not counted).
 * Not FMU code; the FMU's own functions come in as pointers from fmpy. */
#define _POSIX_C_SOURCE 199309L
#include <stddef.h>
#include <time.h>

typedef int (*set_real_fn)(void *, const unsigned *, size_t, const double *);
typedef int (*do_step_fn)(void *, double, double, int);
typedef int (*get_int_fn)(void *, const unsigned *, size_t, int *);

static double cpu_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

/* Step k = 0 … n-1: set the n_in reals in_vr to row k of inputs (n × n_in), fmi2DoStep(
 * t0 + k h, h), then read the n_int integers int_vr into row k of ints (n × n_int).
 * ns[k]: CPU ns of the doStep alone. Returns the first non-OK status's step + 1, or 0. */
long s6d_bench_dostep(void *c, set_real_fn set_real, do_step_fn do_step, get_int_fn get_int, const unsigned *in_vr,
                      size_t n_in, const double *inputs, const unsigned *int_vr, size_t n_int, int *ints, long n,
                      double t0, double h, double *ns)
{
    long k;
    for (k = 0; k < n; k++) {
        double a, b;
        if (n_in > 0 && set_real(c, in_vr, n_in, inputs + (size_t)k * n_in) != 0) return k + 1;
        a = cpu_ns();
        if (do_step(c, t0 + (double)k * h, h, 1) != 0) return k + 1;
        b = cpu_ns();
        ns[k] = b - a;
        if (n_int > 0 && get_int(c, int_vr, n_int, ints + (size_t)k * n_int) != 0) return k + 1;
    }
    return 0;
}
