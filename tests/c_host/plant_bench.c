/* Test-only timing loop over plant_model/c/s6d_plant.h for tests/test_native_plant.py:
 * nsteps steps of h with the voltages of a caller's table (row k mod ntable), timed with
 * the C library's clock(); returns ns per step, or -1 when a step fails (message in err). */
#include <time.h>

#include "s6d_plant.h"

double plantt_bench(s6d_plant *p, const double *table, long ntable, long nsteps, double h, s6d_error *err)
{
    clock_t t0 = clock();
    long k;
    for (k = 0; k < nsteps; k++) {
        if (s6d_plant_step(p, table + 6 * (k % ntable), h, err) != S6D_OK) {
            return -1.0;
        }
    }
    return (double)(clock() - t0) / CLOCKS_PER_SEC / (double)nsteps * 1e9;
}
