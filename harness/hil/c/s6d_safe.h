/* The runner's watchdog, safe-state ramp and fault injection: the rules of harness/hil/watchdog.py
 * and harness/hil/inject.py (docs/interfaces.md §7), so both bridges end a silent link alike. */
#ifndef S6D_SAFE_H
#define S6D_SAFE_H

#include <stddef.h>
#include <stdint.h>


typedef struct {
    int64_t period;
    char event[16];
    char reason[512];
    double silent_s;
} s6d_event;

typedef struct {
    int controller;
    int64_t watchdog_periods, hold_periods, period_ns, limit_ns, hold_ns;
    double step_s;
    int state, finished, has_last_valid;
    int64_t last_valid_ns, silent_ns, hold_start_ns;
    int nramp;
    const int *slots;
    const double *bias, *du;
    s6d_event *events; /* grown as needed: a transition is rare, and every one is kept */
    int nevents, cap_events;
} s6d_watchdog;

void s6d_wd_init(s6d_watchdog *w, int controller, int64_t watchdog_periods, int64_t hold_periods, int64_t period_ns,
                 int nramp, const int *slots, const double *bias, const double *du);
int s6d_wd_tick(s6d_watchdog *w, int64_t period, int fresh, int peer_stopped, int64_t now_ns);
void s6d_wd_advance_ramp(s6d_watchdog *w, int64_t period, double *buf);
void s6d_wd_fail(s6d_watchdog *w, int64_t period, const char *reason);
void s6d_wd_abandon(s6d_watchdog *w, int64_t period, const char *reason);

#define S6D_LOG_LIMIT 200000

typedef struct {
    unsigned char data[8 * 80];
    size_t n;
} s6d_dgram;

typedef struct {
    double p_drop, p_dup, p_reorder, spike_rate;
    int64_t spike_periods, stall_until;
    uint64_t rng, seed;
    int active, has_held;
    s6d_dgram held;
    s6d_dgram *queue;
    size_t nqueue, cap;
    int64_t offered, dropped, duplicated, reordered, spikes, delayed;
    int64_t *log[3];
    size_t nlog[3];
    double drop, duplicate, reorder;
} s6d_injector;

typedef void (*s6d_send_fn)(void *ctx, const unsigned char *data, size_t n);

int s6d_inj_init(s6d_injector *j, double drop, double duplicate, double reorder, int64_t spike_periods,
                 double spike_rate, uint64_t seed);
void s6d_inj_send(s6d_injector *j, const unsigned char *data, size_t n, int64_t period, int64_t seq, s6d_send_fn send,
                  void *ctx);
void s6d_inj_flush(s6d_injector *j, s6d_send_fn send, void *ctx);

#endif
