/* See s6d_safe.h. */
#include "s6d_safe.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "s6d_wire.h"

void s6d_wd_init(s6d_watchdog *w, int controller, int64_t watchdog_periods, int64_t hold_periods, int64_t period_ns,
                 int nramp, const int *slots, const double *bias, const double *du) {
    memset(w, 0, sizeof *w);
    w->controller = controller;
    w->watchdog_periods = watchdog_periods;
    w->hold_periods = hold_periods;
    w->period_ns = period_ns;
    w->step_s = (double)period_ns * 1e-9;
    w->limit_ns = watchdog_periods * period_ns;
    w->hold_ns = hold_periods * period_ns;
    w->state = ST_RUNNING;
    w->nramp = nramp;
    w->slots = slots;
    w->bias = bias;
    w->du = du;
}

static void event(s6d_watchdog *w, int64_t period, const char *ev, const char *reason) {
    if (w->nevents == w->cap_events) {
        int cap = w->cap_events ? 2 * w->cap_events : 64;
        s6d_event *grown = realloc(w->events, sizeof(s6d_event) * (size_t)cap);
        if (!grown) return;
        w->events = grown;
        w->cap_events = cap;
    }
    s6d_event *e = &w->events[w->nevents++];
    e->period = period;
    snprintf(e->event, sizeof e->event, "%s", ev);
    snprintf(e->reason, sizeof e->reason, "%s", reason);
    e->silent_s = (double)w->silent_ns * 1e-9;
}

static void start_ramp(s6d_watchdog *w, int64_t period, const char *why) {
    char r[512];
    w->state = ST_RAMPING;
    snprintf(r, sizeof r, "%.400s; ramping to the bias within the Δu bounds", why);
    event(w, period, "ramp", r);
}

int s6d_wd_tick(s6d_watchdog *w, int64_t period, int fresh, int peer_stopped, int64_t now_ns) {
    char r[512];
    if (fresh || !w->has_last_valid) w->last_valid_ns = now_ns, w->has_last_valid = 1;
    w->silent_ns = now_ns - w->last_valid_ns;
    double ms = (double)w->silent_ns * 1e-6;
    if (w->state == ST_RUNNING) {
        if (peer_stopped && w->controller) {
            start_ramp(w, period, "peer reported stopped");
        } else if (w->silent_ns >= w->limit_ns) {
            w->state = ST_HOLDING;
            w->hold_start_ns = now_ns;
            snprintf(r, sizeof r, "no valid datagram for %.2f ms (watchdog %lld periods)", ms,
                     (long long)w->watchdog_periods);
            event(w, period, "hold", r);
        }
    } else if (w->state == ST_HOLDING) {
        if (peer_stopped && w->controller) {
            start_ramp(w, period, "peer reported stopped");
        } else if (fresh) {
            w->state = ST_RUNNING;
            event(w, period, "recovered", "valid datagrams again during the hold");
        } else if (now_ns - w->hold_start_ns >= w->hold_ns) {
            snprintf(r, sizeof r, "no valid datagram for %.2f ms (watchdog %lld + hold %lld periods)", ms,
                     (long long)w->watchdog_periods, (long long)w->hold_periods);
            if (w->controller) {
                start_ramp(w, period, r);
            } else {
                w->state = ST_STOPPED;
                w->finished = 1;
                event(w, period, "stopped", r);
            }
        }
    }
    return w->state;
}

void s6d_wd_advance_ramp(s6d_watchdog *w, int64_t period, double *buf) {
    int done = 1;
    for (int i = 0; i < w->nramp; i++) {
        double v = buf[w->slots[i]], d = w->bias[i] - v, du = w->du[i];
        if (d > du) {
            buf[w->slots[i]] = v + du;
            done = 0;
        } else if (d < -du) {
            buf[w->slots[i]] = v - du;
            done = 0;
        } else {
            buf[w->slots[i]] = w->bias[i]; /* also a NaN slot: set to its target */
        }
    }
    if (done) {
        w->state = ST_STOPPED;
        w->finished = 1;
        event(w, period, "stopped", "every voltage at the bias");
    }
}

void s6d_wd_fail(s6d_watchdog *w, int64_t period, const char *reason) {
    if (w->finished) return;
    if (w->controller && w->nramp > 0) {
        if (w->state != ST_RAMPING) start_ramp(w, period, reason);
    } else {
        w->state = ST_STOPPED;
        w->finished = 1;
        event(w, period, "stopped", reason);
    }
}

void s6d_wd_abandon(s6d_watchdog *w, int64_t period, const char *reason) {
    w->state = ST_STOPPED;
    w->finished = 1;
    event(w, period, "stopped", reason);
}

/* --- fault injection ----------------------------------------------------------------------- */

static double uniform(s6d_injector *j) { /* splitmix64 → [0, 1) */
    uint64_t z = (j->rng += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return (double)(z >> 11) * (1.0 / 9007199254740992.0);
}

int s6d_inj_init(s6d_injector *j, double drop, double duplicate, double reorder, int64_t spike_periods,
                 double spike_rate, uint64_t seed) {
    memset(j, 0, sizeof *j);
    j->drop = drop;
    j->duplicate = duplicate;
    j->reorder = reorder;
    j->p_drop = drop;
    j->p_dup = drop + duplicate;
    j->p_reorder = drop + duplicate + reorder;
    j->spike_periods = spike_periods;
    j->spike_rate = spike_rate;
    j->seed = j->rng = seed;
    j->stall_until = -1;
    j->active = drop > 0 || duplicate > 0 || reorder > 0 || (spike_rate > 0 && spike_periods > 0);
    if (!j->active) return 0;
    j->cap = (size_t)(spike_periods > 0 ? 2 * spike_periods + 8 : 8);
    j->queue = malloc(sizeof(s6d_dgram) * j->cap);
    for (int i = 0; i < 3; i++) j->log[i] = malloc(sizeof(int64_t) * S6D_LOG_LIMIT);
    return j->queue && j->log[0] && j->log[1] && j->log[2] ? 0 : -1;
}

static void logseq(s6d_injector *j, int which, int64_t seq) {
    if (j->nlog[which] < S6D_LOG_LIMIT) j->log[which][j->nlog[which]++] = seq;
}

static void enqueue(s6d_injector *j, const s6d_dgram *d, s6d_send_fn send, void *ctx) {
    if (j->nqueue == j->cap) { /* a full queue goes out rather than grow in the loop */
        for (size_t i = 0; i < j->nqueue; i++) send(ctx, j->queue[i].data, j->queue[i].n);
        j->nqueue = 0;
    }
    j->queue[j->nqueue++] = *d;
}

static void release(s6d_injector *j, s6d_send_fn send, void *ctx) {
    for (size_t i = 0; i < j->nqueue; i++) send(ctx, j->queue[i].data, j->queue[i].n);
    j->nqueue = 0;
}

void s6d_inj_send(s6d_injector *j, const unsigned char *data, size_t n, int64_t period, int64_t seq, s6d_send_fn send,
                  void *ctx) {
    s6d_dgram items[3], b;
    int nitems = 0;
    j->offered++;
    if (j->nqueue && period >= j->stall_until) release(j, send, ctx);
    double u = uniform(j);
    if (u < j->p_drop) {
        j->dropped++;
        logseq(j, 0, seq);
        return;
    }
    b.n = n < sizeof b.data ? n : sizeof b.data;
    memcpy(b.data, data, b.n);
    if (u < j->p_dup) {
        j->duplicated++;
        logseq(j, 1, seq);
        items[nitems++] = b;
        items[nitems++] = b;
    } else if (u < j->p_reorder && !j->has_held) {
        j->reordered++;
        logseq(j, 2, seq);
        j->held = b;
        j->has_held = 1;
    } else {
        items[nitems++] = b;
    }
    if (nitems && j->has_held) { /* the held one goes right after the first of these */
        if (nitems == 2) items[2] = items[1];
        items[1] = j->held;
        nitems++;
        j->has_held = 0;
    }
    if (j->spike_rate > 0 && period >= j->stall_until && uniform(j) < j->spike_rate) {
        j->spikes++;
        j->stall_until = period + j->spike_periods;
    }
    for (int i = 0; i < nitems; i++) {
        if (period < j->stall_until) {
            j->delayed++;
            enqueue(j, &items[i], send, ctx);
        } else {
            send(ctx, items[i].data, items[i].n);
        }
    }
}

void s6d_inj_flush(s6d_injector *j, s6d_send_fn send, void *ctx) {
    release(j, send, ctx);
    if (j->has_held) {
        j->has_held = 0;
        send(ctx, j->held.data, j->held.n);
    }
}
