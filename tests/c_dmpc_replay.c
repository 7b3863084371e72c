/* Test helper for tests/test_native_dmpc.py: replay recorded inputs through one
 * s6d_dmpc instance in C, timing every step (POSIX clock_gettime; not controller code). */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>

#include "s6d_dmpc.h"

/* Step d through n samples: refs and meas are n × 6 (row k: the inputs of step k); V is
 * n × 6, status n × 3 (solver_status, qp_iterations, bound_active), step_ns n (wall time
 * of s6d_dmpc_step). Stops at the first failing step (its message, prefixed by k). */
S6D_API int s6d_dmpc_test_replay(s6d_dmpc *d, const double *refs, const double *meas, long n, double *V,
                                 int64_t *status, double *step_ns, s6d_error *err) {
    long k;
    for (k = 0; k < n; k++) {
        struct timespec t0, t1;
        int rc;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        rc = s6d_dmpc_step(d, refs + 6 * k, meas + 6 * k, V + 6 * k, err);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        if (rc != S6D_OK) {
            char msg[sizeof err->msg];
            snprintf(msg, sizeof msg, "%s", err->msg);
            snprintf(err->msg, sizeof err->msg, "step %ld: %.480s", k, msg);
            return S6D_ERROR;
        }
        status[3 * k] = d->status[0];
        status[3 * k + 1] = d->status[1];
        status[3 * k + 2] = d->status[2];
        step_ns[k] = (double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec);
    }
    return S6D_OK;
}
