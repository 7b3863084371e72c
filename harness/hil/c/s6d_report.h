/* The runner's results: a JSON file of counters and events (harness/hil/runner.py turns it into the
 * bridge's statistics) and the per-period rows as raw float64 (timing, values held, values sent). */
#ifndef S6D_REPORT_H
#define S6D_REPORT_H

#include "s6d_session.h"

typedef struct {
    char cpu[160], mlock[160], sched[200];
    int64_t floor_periods, floor_misses;
    int64_t *floor_jitter;
} s6d_rt;

int s6d_write_report(const s6d_session *s, const s6d_rt *rt, const char *error);
int s6d_write_rows(const s6d_session *s);
int s6d_write_floor(const s6d_session *s, const s6d_rt *rt);

#endif
