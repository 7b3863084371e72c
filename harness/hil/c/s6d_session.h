/* One run of the native runner against its peer: connect, periods, safe state (docs/interfaces.md §7);
 * the phases and rules of harness/hil/session.py, on absolute deadlines (s6d_pace.c). */
#ifndef S6D_SESSION_H
#define S6D_SESSION_H

#include <signal.h>
#include <stdint.h>

#include "s6d_fmu.h"
#include "s6d_link.h"
#include "s6d_plan.h"
#include "s6d_safe.h"

#define S6D_ROW_HEAD 6 /* period, step, status, peer_seq, jitter_ns, step_ns (−1: not timed) */
#define S6D_CHUNK_ROWS 65536
#define S6D_MAX_CHUNKS 4096

extern volatile sig_atomic_t s6d_stop_signal;

typedef struct {
    const s6d_plan *p;
    s6d_fmu fmu;
    int fmu_ready;
    s6d_link link;
    s6d_watchdog wd;
    s6d_injector inj;
    int64_t epoch_ns, T, spin_ns;
    int64_t k, j, k0, seq, fmu_steps, misses, stale, last_fresh, align_done;
    int64_t first_start, last_end, connect_peer_datagrams;
    int status, running, connected, finished_sent;
    int quiet; /* s6d_wait leaves the socket alone (the VM floor) */
    double h;
    double recv_vals[S6D_MAX_SIG], send_vals[S6D_MAX_SIG], ref_vals[S6D_MAX_SIG];
    double recv_buf[S6D_MAX_SIG], send_buf[S6D_MAX_SIG], last_good[S6D_MAX_SIG];
    double *ref_rows;
    int64_t n_ref_rows;
    char end_status[32], end_reason[1024];
    int has_fmu_log;
    double *chunks[S6D_MAX_CHUNKS];
    int64_t nrows;
    int row_width;
    unsigned char out[8 * (S6D_HEADER + S6D_MAX_SIG)];
} s6d_session;

int64_t s6d_wait(s6d_session *s, int64_t deadline_ns, int *mismatch);

int s6d_session_setup(s6d_session *s, const s6d_plan *p, char *err, size_t err_len);
int s6d_connect(s6d_session *s, char *err, size_t err_len);
void s6d_run(s6d_session *s);
void s6d_finish(s6d_session *s);
void s6d_set_end(s6d_session *s, const char *status, const char *reason);
/* Inputs (when fresh: the newest values), reference row, doStep, outputs read and checked. */
int s6d_step(s6d_session *s, int fresh);
/* One row of the records: period, step, status, peer sequence, timing, values held and sent. */
void s6d_record(s6d_session *s, int64_t jitter_ns, int64_t steptime_ns);

#endif
