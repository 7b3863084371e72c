/* See s6d_report.h. */
#include "s6d_report.h"

#include <stdio.h>
#include <string.h>

static void jstr(FILE *f, const char *s) {
    fputc('"', f);
    for (const unsigned char *p = (const unsigned char *)s; *p; p++) {
        if (*p == '"' || *p == '\\')
            fprintf(f, "\\%c", *p);
        else if (*p < 0x20)
            fprintf(f, "\\u%04x", *p);
        else
            fputc(*p, f);
    }
    fputc('"', f);
}

static void jkey(FILE *f, const char *k, int *first) {
    if (!*first) fputc(',', f);
    *first = 0;
    jstr(f, k);
    fputc(':', f);
}

static void counts(FILE *f, const s6d_link *l) {
    int first = 1;
    const s6d_seq *q = &l->seq;
    int64_t mal = 0;
    fputc('{', f);
#define N(k, v) jkey(f, k, &first), fprintf(f, "%lld", (long long)(v))
    N("sent", l->sent);
    N("send_errors", l->send_errors);
    N("received", l->received);
    N("received_unique", s6d_seq_unique(q));
    N("lost", s6d_seq_lost(q));
    N("late", l->late);
    N("duplicate", q->duplicate);
    N("out_of_order", q->out_of_order);
    N("out_of_window", s6d_seq_out_of_window(q));
    N("resyncs", q->resyncs);
    jkey(f, "synchronised", &first), fputs(q->synced ? "true" : "false", f);
    for (int i = 0; i < R_N; i++) mal += l->malformed[i];
    N("malformed", mal);
    jkey(f, "malformed_by_reason", &first);
    for (int i = 0; i < R_N; i++) fprintf(f, "%s\"%s\":%lld", i ? "," : "{", s6d_reason_names[i], (long long)l->malformed[i]);
    fputc('}', f);
    jkey(f, "malformed_header_fields", &first);
    for (int i = 0; i < F_N; i++)
        fprintf(f, "%s\"%s\":%ld", i ? "," : "{", s6d_field_names[i], l->codec.header_fields[i]);
    fputc('}', f);
    N("foreign", l->foreign);
    jkey(f, "foreign_sources", &first);
    fputc('[', f);
    for (int i = 0; i < l->nforeign_sources; i++) {
        if (i) fputc(',', f);
        jstr(f, l->foreign_sources[i]);
    }
    fputc(']', f);
    long drops = s6d_link_kernel_drops(l);
    jkey(f, "kernel_drops", &first);
    drops < 0 ? fputs("null", f) : fprintf(f, "%ld", drops);
    jkey(f, "first_peer_seq", &first);
    q->has_first_ever ? fprintf(f, "%lld", (long long)q->first_ever) : fputs("null", f);
    jkey(f, "newest_peer_seq", &first);
    q->newest >= 0 ? fprintf(f, "%lld", (long long)q->newest) : fputs("null", f);
    fputc('}', f);
}

static void injected(FILE *f, const s6d_injector *j) {
    static const char *const logs[3] = {"dropped", "duplicated", "reordered"};
    int first = 1;
    if (!j->active) {
        fputs("null", f);
        return;
    }
    fputc('{', f);
    N("seed", j->seed);
    jkey(f, "drop", &first), fprintf(f, "%.17g", j->drop);
    jkey(f, "reorder", &first), fprintf(f, "%.17g", j->reorder);
    jkey(f, "duplicate", &first), fprintf(f, "%.17g", j->duplicate);
    N("spike_periods", j->spike_periods);
    jkey(f, "spike_rate", &first), fprintf(f, "%.17g", j->spike_rate);
    N("offered", j->offered);
    N("dropped", j->dropped);
    N("duplicated", j->duplicated);
    N("reordered", j->reordered);
    N("spikes", j->spikes);
    N("delayed", j->delayed);
    jkey(f, "seqs", &first);
    for (int i = 0; i < 3; i++) {
        fprintf(f, "%s\"%s\":[", i ? "," : "{", logs[i]);
        for (size_t n = 0; n < j->nlog[i]; n++) fprintf(f, "%s%lld", n ? "," : "", (long long)j->log[i][n]);
        fputc(']', f);
    }
    fputs("}}", f);
}

static void events(FILE *f, const s6d_watchdog *w) {
    fputc('[', f);
    for (int i = 0; i < w->nevents; i++) {
        const s6d_event *e = &w->events[i];
        fprintf(f, "%s{\"time_s\":%.17g,\"period\":%lld,\"event\":", i ? "," : "", (double)e->period * w->step_s,
                (long long)e->period);
        jstr(f, e->event);
        fputs(",\"reason\":", f);
        jstr(f, e->reason);
        fprintf(f, ",\"silent_s\":%.17g}", e->silent_s);
    }
    fputc(']', f);
}

static void fmu_log(FILE *f, const s6d_fmu *m) {
    int n = m->log_n < S6D_LOG_LINES ? m->log_n : S6D_LOG_LINES;
    fputc('[', f);
    for (int i = 0; i < n; i++) {
        if (i) fputc(',', f);
        jstr(f, m->log[(m->log_n - n + i) % S6D_LOG_LINES]);
    }
    fputc(']', f);
}

int s6d_write_report(const s6d_session *s, const s6d_rt *rt, const char *error) {
    FILE *f = fopen(s->p->out_json, "w");
    if (!f) return -1;
    int first = 1;
    const s6d_link *l = &s->link;
    fputc('{', f);
    jkey(f, "status", &first), jstr(f, error ? "error" : s->end_status);
    jkey(f, "reason", &first), jstr(f, error ? error : s->end_reason);
    jkey(f, "running", &first), fputs(s->running ? "true" : "false", f);
    jkey(f, "final_status", &first), fprintf(f, "%d", s->status);
    N("steps", s->j);
    N("fmu_steps", s->fmu_steps);
    N("first_start_ns", s->first_start);
    N("last_end_ns", s->last_end);
    N("deadline_misses", s->misses);
    N("stale_periods", s->stale);
    N("rows", s->nrows);
    N("row_width", s->row_width);
    N("connect_periods", s->k0);
    N("connect_peer_datagrams", s->connect_peer_datagrams);
    jkey(f, "connected", &first), fputs(s->connected ? "true" : "false", f);
    jkey(f, "bind", &first), jstr(f, l->bound_text);
    jkey(f, "peer", &first), jstr(f, l->peer_text);
    jkey(f, "datagrams", &first), counts(f, l);
    jkey(f, "injected", &first), injected(f, &s->inj);
    jkey(f, "safe_state_events", &first), events(f, &s->wd);
    jkey(f, "phase_error_ns", &first);
    l->aligner.has_theta ? fprintf(f, "%lld", (long long)s6d_aligner_error(&l->aligner, s->epoch_ns)) : fputs("null", f);
    jkey(f, "corrections_ns", &first);
    fputc('[', f);
    for (int i = 0; i < l->aligner.ncorrections; i++)
        fprintf(f, "%s%lld", i ? "," : "", (long long)l->aligner.corrections[i]);
    fputc(']', f);
    jkey(f, "fmu_log", &first);
    s->has_fmu_log ? fmu_log(f, &s->fmu) : fputs("null", f);
    jkey(f, "realtime", &first);
    fputs("{\"cpu\":", f), jstr(f, rt->cpu);
    fputs(",\"mlock\":", f), jstr(f, rt->mlock);
    fputs(",\"scheduler\":", f), jstr(f, rt->sched);
    fprintf(f, ",\"spin_us\":%.17g", (double)s->spin_ns * 1e-3);
    fprintf(f, ",\"floor_periods\":%lld,\"floor_misses\":%lld}", (long long)rt->floor_periods,
            (long long)rt->floor_misses);
    fputs("}\n", f);
#undef N
    return fclose(f);
}

int s6d_write_rows(const s6d_session *s) {
    FILE *f = fopen(s->p->out_rows, "wb");
    if (!f) return -1;
    for (int64_t r = 0; r < s->nrows; r += S6D_CHUNK_ROWS) {
        int64_t n = s->nrows - r < S6D_CHUNK_ROWS ? s->nrows - r : S6D_CHUNK_ROWS;
        fwrite(s->chunks[r / S6D_CHUNK_ROWS], sizeof(double) * (size_t)s->row_width, (size_t)n, f);
    }
    return fclose(f);
}

int s6d_write_floor(const s6d_session *s, const s6d_rt *rt) {
    FILE *f = fopen(s->p->out_floor, "wb");
    if (!f) return -1;
    if (rt->floor_jitter) fwrite(rt->floor_jitter, sizeof(int64_t), (size_t)rt->floor_periods, f);
    return fclose(f);
}
