/* See s6d_session.h; method by method the Python Session's (harness/hil/session.py). */
#include "s6d_session.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define STOP_DATAGRAMS 3
#define RAMP_PERIODS_MAX 1000000

volatile sig_atomic_t s6d_stop_signal = 0;

void s6d_set_end(s6d_session *s, const char *status, const char *reason) {
    snprintf(s->end_status, sizeof s->end_status, "%s", status);
    snprintf(s->end_reason, sizeof s->end_reason, "%s", reason);
}

/* --- pacing: sleep on the absolute deadline, then spin the last spin_ns polling the socket --- */

static void sleep_until(int64_t t_ns) {
    struct timespec ts = {(time_t)(t_ns / 1000000000), (long)(t_ns % 1000000000)};
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL)) {
        if (s6d_stop_signal) return;
    }
}

static int poll_link(s6d_session *s, int64_t now) { return s->quiet ? 0 : s6d_link_poll(&s->link, now) < 0; }

int64_t s6d_wait(s6d_session *s, int64_t dl, int *mismatch) {
    int64_t now = s6d_now_ns();
    *mismatch = 0;
    if (now >= dl) { /* late: start at once (catch-up) */
        *mismatch = poll_link(s, now);
        return now;
    }
    if (poll_link(s, now)) goto bad;
    if (dl - s->spin_ns > now) sleep_until(dl - s->spin_ns);
    now = s6d_now_ns();
    while (now < dl) {
        if (poll_link(s, now)) goto bad;
        now = s6d_now_ns();
    }
    if (poll_link(s, now)) goto bad;
    return now;
bad:
    *mismatch = 1;
    return s6d_now_ns();
}

/* --- records ------------------------------------------------------------------------------- */

void s6d_record(s6d_session *s, int64_t jitter, int64_t steptime) {
    int64_t c = s->nrows / S6D_CHUNK_ROWS, r = s->nrows % S6D_CHUNK_ROWS;
    if (c >= S6D_MAX_CHUNKS) return;
    if (!s->chunks[c] && !(s->chunks[c] = malloc(sizeof(double) * (size_t)(S6D_CHUNK_ROWS * s->row_width)))) return;
    double *row = s->chunks[c] + r * s->row_width;
    const s6d_plan *p = s->p;
    row[0] = (double)s->k;
    row[1] = (double)s->j;
    row[2] = (double)s->status;
    row[3] = (double)s6d_link_newest_seq(&s->link);
    row[4] = (double)jitter;
    row[5] = (double)steptime;
    memcpy(row + S6D_ROW_HEAD, s->recv_buf, sizeof(double) * (size_t)p->recv.nsig);
    memcpy(row + S6D_ROW_HEAD + p->recv.nsig, s->send_buf, sizeof(double) * (size_t)p->send.nsig);
    s->nrows++;
}

/* --- the FMU's side of a period ------------------------------------------------------------ */

static int fmu_error(s6d_session *s) {
    s6d_set_end(s, "error", s->fmu.err);
    s->has_fmu_log = 1;
    return -1;
}

static int check_outputs(s6d_session *s) {
    const s6d_io *io = &s->p->send;
    for (int i = 0; i < io->nsig; i++) {
        double v = s->send_buf[i];
        if (!isfinite(v)) {
            char r[256];
            snprintf(r, sizeof r, "FMU output %s = %s at step %lld: not a finite number", io->name[i],
                     isnan(v) ? "nan" : v > 0 ? "inf" : "-inf", (long long)s->j);
            s6d_set_end(s, "error", r);
            return -1;
        }
    }
    memcpy(s->last_good, s->send_buf, sizeof(double) * (size_t)io->nsig);
    return 0;
}

static int get_outputs(s6d_session *s) {
    const s6d_io *io = &s->p->send;
    if (s->fmu.ops->get_real(&s->fmu, io->vr, (size_t)io->nvr, s->send_vals, (size_t)io->nvalues))
        return fmu_error(s);
    for (int i = 0; i < io->nsig; i++) s->send_buf[i] = s->send_vals[io->index[i]];
    return check_outputs(s);
}

static int set_io(s6d_session *s, const s6d_io *io, double *vals, const double *sig) {
    for (int i = 0; i < io->nsig; i++) vals[io->index[i]] = sig[i];
    if (s->fmu.ops->set_real(&s->fmu, io->vr, (size_t)io->nvr, vals, (size_t)io->nvalues)) return fmu_error(s);
    return 0;
}

int s6d_step(s6d_session *s, int fresh) {
    const s6d_plan *p = s->p;
    if (fresh) {
        memcpy(s->recv_buf, s->link.newest + S6D_HEADER, sizeof(double) * (size_t)p->recv.nsig);
        if (set_io(s, &p->recv, s->recv_vals, s->recv_buf)) return -1;
    }
    if (p->controller && s->j < s->n_ref_rows && set_io(s, &p->ref, s->ref_vals, s->ref_rows + s->j * p->ref.nsig))
        return -1;
    if (s->fmu.ops->do_step(&s->fmu, (double)s->fmu_steps * s->h, s->h)) return fmu_error(s);
    s->fmu_steps++;
    return get_outputs(s);
}

/* --- set-up --------------------------------------------------------------------------------- */

static int read_reference(s6d_session *s, char *err, size_t n) {
    const s6d_plan *p = s->p;
    FILE *f = fopen(p->reference, "rb");
    if (!f) {
        snprintf(err, n, "cannot open the reference rows %s", p->reference);
        return -1;
    }
    fseek(f, 0, SEEK_END);
    long bytes = ftell(f);
    fseek(f, 0, SEEK_SET);
    size_t row = sizeof(double) * (size_t)p->ref.nsig;
    s->n_ref_rows = bytes > 0 ? (int64_t)((size_t)bytes / row) : 0;
    s->ref_rows = malloc((size_t)(s->n_ref_rows ? s->n_ref_rows : 1) * row);
    size_t got = s->ref_rows ? fread(s->ref_rows, row, (size_t)s->n_ref_rows, f) : 0;
    fclose(f);
    if (!s->ref_rows || (int64_t)got != s->n_ref_rows || s->n_ref_rows < p->n_steps) {
        snprintf(err, n, "the reference rows %s hold %lld rows, the run needs %lld", p->reference,
                 (long long)s->n_ref_rows, (long long)p->n_steps);
        return -1;
    }
    return 0;
}

static int warm_up(s6d_session *s) {
    if (s->p->warm_up <= 0) return 0;
    if (s->fmu.ops->save(&s->fmu)) return fmu_error(s);
    for (int i = 0; i < s->p->warm_up; i++)
        if (s->fmu.ops->do_step(&s->fmu, i * s->h, s->h)) return fmu_error(s);
    if (s->fmu.ops->restore(&s->fmu)) return fmu_error(s);
    return 0;
}

int s6d_session_setup(s6d_session *s, const s6d_plan *p, char *err, size_t n) {
    s->p = p;
    s->T = p->step_ns;
    s->h = p->step_s;
    s->spin_ns = p->spin_ns;
    s->status = ST_RUNNING;
    s->row_width = S6D_ROW_HEAD + p->recv.nsig + p->send.nsig;
    s6d_set_end(s, "completed", "duration reached");
    s6d_wd_init(&s->wd, p->controller, p->watchdog_periods, p->hold_periods, p->step_ns, p->nramp, p->ramp_slot,
                p->ramp_bias, p->ramp_du);
    if (s6d_inj_init(&s->inj, p->drop, p->duplicate, p->reorder, p->spike_periods, p->spike_rate, p->seed)) {
        snprintf(err, n, "out of memory for the fault injector");
        return -1;
    }
    if (p->controller && read_reference(s, err, n)) return -1;
    memcpy(s->recv_vals, p->recv.init, sizeof s->recv_vals);
    memcpy(s->ref_vals, p->ref.init, sizeof s->ref_vals);
    for (int i = 0; i < p->recv.nsig; i++) s->recv_buf[i] = p->recv.init[p->recv.index[i]];
    if (s6d_fmu_load(&s->fmu, p->fmi_version, p->binary, p->model_identifier, p->token, p->resources)) {
        snprintf(err, n, "%s", s->fmu.err);
        return -1;
    }
    s->fmu_ready = 1;
    for (int i = 0; i < p->nparams; i++)
        if (s->fmu.ops->set_param(&s->fmu, p->params[i].type, p->params[i].vr, p->params[i].text))
            return fmu_error(s);
    if (s->fmu.ops->init(&s->fmu, p->stop_defined, p->stop_s) || warm_up(s)) return fmu_error(s);
    return get_outputs(s);
}

/* --- connect -------------------------------------------------------------------------------- */

static void raw_send(void *ctx, const unsigned char *d, size_t n) { s6d_link_send((s6d_link *)ctx, d, n); }

static void send_status(s6d_session *s, int status) {
    int64_t now = s6d_now_ns();
    size_t n = s6d_pack(&s->link.codec, s->out, s->seq, s6d_link_newest_seq(&s->link), (double)(now - s->epoch_ns) * 1e-9,
                        status, s->send_buf);
    if (s->inj.active)
        s6d_inj_send(&s->inj, s->out, n, s->k, s->seq, raw_send, &s->link);
    else
        s6d_link_send(&s->link, s->out, n);
    s->seq++;
}

static void realign(s6d_session *s) {
    while (s->align_done < s->link.align_blocks_done) {
        s->align_done++;
        int64_t shift = s6d_aligner_correction(&s->link.aligner, s->epoch_ns);
        if (s->p->follower && shift) s->epoch_ns += shift;
    }
}

static void connect_timeout(s6d_session *s, char *err, size_t n) {
    s6d_link *l = &s->link;
    int64_t mal = 0;
    for (int i = 0; i < R_N; i++) mal += l->malformed[i];
    if (!l->linked)
        snprintf(err, n, "no valid datagram from the peer %s within %g s (listening on %s; malformed: %lld; from other "
                 "addresses: %lld)", l->peer_text, s->p->connect_timeout_s, l->bound_text, (long long)mal,
                 (long long)l->foreign);
    else if (!l->has_newest)
        snprintf(err, n, "the peer %s sent %lld valid datagrams within %g s but never %d with sequence numbers in "
                 "order: the link did not synchronise", l->peer_text, (long long)l->received,
                 s->p->connect_timeout_s, l->seq.resync_after);
    else
        snprintf(err, n, "the peer %s is linked but never started running within %g s: is it also aligning "
                 "(--align peer)? one side must lead", l->peer_text, s->p->connect_timeout_s);
}

int s6d_connect(s6d_session *s, char *err, size_t n) {
    s6d_link *l = &s->link;
    int bad = 0;
    if (s6d_link_discard(l) < 0) goto mismatch;
    s->epoch_ns = s6d_now_ns();
    int64_t end = s->epoch_ns + (int64_t)(s->p->connect_timeout_s * 1e9);
    for (;;) {
        int64_t now = s6d_wait(s, s->epoch_ns + s->k * s->T, &bad);
        if (bad) goto mismatch;
        if (s6d_stop_signal) break;
        realign(s);
        if (s->p->follower) {
            if (l->has_newest && l->newest[5] == ST_RUNNING) break;
        } else if (l->has_newest && l->received >= s->p->start_after && l->aligner.blocks) {
            send_status(s, ST_RUNNING);
            s->k++;
            break;
        }
        if (now > end) {
            connect_timeout(s, err, n);
            return -1;
        }
        send_status(s, ST_HOLDING);
        s->k++;
    }
    s->k0 = s->k;
    s->connect_peer_datagrams = l->received;
    s->last_fresh = l->has_newest ? l->fresh - 1 : l->fresh;
    s->connected = 1;
    if (s6d_stop_signal) return 0;
    s->running = 1;
    fprintf(stderr, "stage6dof hil: %s running (native runner)\n", s->p->controller ? "controller" : "plant");
    fflush(stderr);
    return 0;
mismatch:
    snprintf(err, n, "%s", l->mismatch);
    return -1;
}

/* --- run ------------------------------------------------------------------------------------- */

/* 1: go on; 0: the run ended (end_status); −1: an error (end_reason), to the safe-state path. */
static int period(s6d_session *s) {
    s6d_link *l = &s->link;
    int bad = 0;
    if (s6d_stop_signal) {
        s6d_set_end(s, "interrupted", s6d_stop_signal == SIGTERM ? "SIGTERM" : "SIGINT (Ctrl-C)");
        return 0;
    }
    int64_t dl = s->epoch_ns + s->k * s->T, start = s6d_wait(s, dl, &bad);
    if (bad) {
        s6d_set_end(s, "error", l->mismatch);
        return -1;
    }
    if (s->j == 0) s->first_start = start;
    int fresh = l->fresh != s->last_fresh;
    s->last_fresh = l->fresh;
    if (!fresh) s->stale++;
    int peer_stopped = l->has_newest && l->newest[5] == ST_STOPPED;
    if (peer_stopped && !s->p->controller) {
        s6d_set_end(s, "peer stopped", "the peer reported stopped");
        return 0;
    }
    int status = s6d_wd_tick(&s->wd, s->j, fresh, peer_stopped, start);
    if (status == ST_RUNNING || (status == ST_HOLDING && !s->p->controller)) {
        if (s6d_step(s, fresh)) return -1;
    } else if (status == ST_RAMPING) {
        s6d_wd_advance_ramp(&s->wd, s->j, s->send_buf);
        status = s->wd.state;
    } else if (fresh && s->p->controller) {
        memcpy(s->recv_buf, l->newest + S6D_HEADER, sizeof(double) * (size_t)s->p->recv.nsig);
    }
    s->status = status;
    send_status(s, status);
    if (l->align_blocks_done > s->align_done) realign(s);
    int64_t end = s6d_now_ns();
    s6d_record(s, start - dl, end - start);
    if (end > dl + s->T) s->misses++;
    s->last_end = end;
    s->k++;
    s->j++;
    if (s->wd.finished) {
        s6d_set_end(s, "safe state", s->wd.nevents ? s->wd.events[s->wd.nevents - 1].reason : "safe state");
        return 0;
    }
    return s->p->n_steps < 0 || s->j < s->p->n_steps;
}

static void ramp_out(s6d_session *s) {
    int bad = 0;
    for (int i = 0; i < RAMP_PERIODS_MAX; i++) {
        if (s->wd.finished) return;
        int64_t start = s6d_wait(s, s->epoch_ns + s->k * s->T, &bad);
        s6d_wd_advance_ramp(&s->wd, s->j, s->send_buf);
        s->status = s->wd.state;
        s6d_record(s, -1, -1);
        send_status(s, s->wd.state);
        s->last_end = s6d_now_ns();
        if (s->j == 0) s->first_start = start;
        s->k++;
        s->j++;
    }
    s6d_wd_abandon(&s->wd, s->j, "ramp abandoned: the ramp did not reach the bias within 1000000 periods");
}

/* The safe-state path after an error (Session.fail): controller ramps from the last good output. */
static void fail(s6d_session *s) {
    char why[1100];
    snprintf(why, sizeof why, "error: %s", s->end_reason);
    s6d_wd_fail(&s->wd, s->j, why);
    if (!(s->p->controller && s->p->nramp > 0)) {
        s->status = s->wd.state;
        return;
    }
    memcpy(s->send_buf, s->last_good, sizeof(double) * (size_t)s->p->send.nsig);
    ramp_out(s);
    s->status = s->wd.state;
}

void s6d_run(s6d_session *s) {
    int r;
    while ((r = period(s)) > 0) {
    }
    if (r < 0) fail(s);
}

void s6d_finish(s6d_session *s) {
    if (s->finished_sent) return;
    s->finished_sent = 1;
    if (s->inj.active) s6d_inj_flush(&s->inj, raw_send, &s->link);
    for (int i = 0; i < STOP_DATAGRAMS; i++) {
        size_t n = s6d_pack(&s->link.codec, s->out, s->seq, s6d_link_newest_seq(&s->link),
                            (double)(s6d_now_ns() - s->epoch_ns) * 1e-9, ST_STOPPED, s->send_buf);
        s6d_link_send(&s->link, s->out, n);
        s->seq++;
    }
    s6d_link_poll(&s->link, s6d_now_ns());
}
