/* See s6d_wire.h (docs/interfaces.md §7). Nothing here fails on any input: every comparison is on
 * doubles, an integer conversion happens only after the range check. */
#include "s6d_wire.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

const char *const s6d_reason_names[R_N] = {"short", "magic", "version", "count", "length", "header", "nan"};
const char *const s6d_field_names[F_N] = {"seq", "echo", "time", "status"};

double s6d_get_le(const unsigned char *p) {
    uint64_t u = 0;
    for (int i = 7; i >= 0; i--) u = (u << 8) | p[i];
    double d;
    memcpy(&d, &u, 8);
    return d;
}

void s6d_put_le(unsigned char *p, double d) {
    uint64_t u;
    memcpy(&u, &d, 8);
    for (int i = 0; i < 8; i++, u >>= 8) p[i] = (unsigned char)(u & 0xff);
}

static int counter(double x, double low) { return low <= x && x < S6D_COUNTER_LIMIT && x == floor(x); }

static int bad_header_field(const double *h) {
    if (!counter(h[2], 0.0)) return F_SEQ;
    if (!counter(h[3], -1.0)) return F_ECHO;
    if (!(0.0 <= h[4] && h[4] < S6D_COUNTER_LIMIT)) return F_TIME;
    if (!(h[5] == 0.0 || h[5] == 1.0 || h[5] == 2.0 || h[5] == 3.0)) return F_STATUS;
    return -1;
}

int s6d_check(s6d_codec *c, const unsigned char *buf, size_t nbytes, double *out) {
    double h[S6D_HEADER];
    size_t in_size = 8u * (size_t)(S6D_HEADER + c->n_recv);
    if (nbytes < 8 * S6D_HEADER || nbytes % 8) return R_SHORT;
    for (int i = 0; i < S6D_HEADER; i++) h[i] = s6d_get_le(buf + 8 * i);
    if (h[0] != S6D_MAGIC) return R_MAGIC;
    if (h[1] != S6D_VERSION) return R_VERSION;
    if (h[6] != (double)c->n_recv) return R_COUNT;
    if (nbytes != in_size) return nbytes < in_size ? R_SHORT : R_LENGTH;
    int bad = bad_header_field(h);
    if (bad >= 0) {
        c->header_fields[bad]++;
        return R_HEADER;
    }
    for (int i = 0; i < S6D_HEADER + c->n_recv; i++) out[i] = s6d_get_le(buf + 8 * i);
    for (int i = S6D_HEADER; i < S6D_HEADER + c->n_recv; i++)
        if (!isfinite(out[i])) return R_NAN;
    return R_GOOD;
}

static void num_text(double x, char *out, size_t n) {
    if (fabs(x) < S6D_COUNTER_LIMIT && x == floor(x))
        snprintf(out, n, "%lld", (long long)x);
    else
        snprintf(out, n, "%.17g", x);
}

int s6d_first_check(const s6d_codec *c, const unsigned char *buf, size_t nbytes, const char *peer, char *msg,
                    size_t msg_len) {
    char t[40];
    if (nbytes < 8 * S6D_HEADER) return 0;
    if (s6d_get_le(buf) != S6D_MAGIC) return 0;
    double version = s6d_get_le(buf + 8), n = s6d_get_le(buf + 48);
    if (version != S6D_VERSION) {
        if (!counter(version, 0.0)) return 0;
        num_text(version, t, sizeof t);
        snprintf(msg, msg_len,
                 "peer %s speaks HIL protocol version %s, this bridge speaks version 1 (docs/interfaces.md §7); "
                 "stopping",
                 peer, t);
        return 1;
    }
    if (n != (double)c->n_recv && counter(n, 0.0) && (double)nbytes == 8.0 * (S6D_HEADER + n)) {
        num_text(n, t, sizeof t);
        snprintf(msg, msg_len,
                 "peer %s sends %s values per datagram, this bridge receives %d (its receive signal list); the "
                 "two signal lists disagree; stopping",
                 peer, t, c->n_recv);
        return 1;
    }
    return 0;
}

size_t s6d_pack(const s6d_codec *c, unsigned char *out, int64_t seq, int64_t echo, double time_s, int status,
                const double *values) {
    double h[S6D_HEADER] = {S6D_MAGIC, S6D_VERSION, (double)seq, (double)echo, time_s, (double)status,
                            (double)c->n_send};
    for (int i = 0; i < S6D_HEADER; i++) s6d_put_le(out + 8 * i, h[i]);
    for (int i = 0; i < c->n_send; i++) s6d_put_le(out + 8 * (S6D_HEADER + i), values[i]);
    return 8u * (size_t)(S6D_HEADER + c->n_send);
}

/* --- the sequence tracker (harness/hil/sequence.py, the same rules) ------------------------- */

int s6d_seq_init(s6d_seq *s, int64_t window, int resync_after) {
    memset(s, 0, sizeof *s);
    if (window < 1 || resync_after < 2) return -1;
    s->window = window;
    s->resync_after = resync_after;
    int bits = 0;
    for (int64_t w = 2 * window; w; w >>= 1) bits++;
    if (bits < 12) bits = 12;
    s->slots_mask = ((int64_t)1 << bits) - 1;
    s->seen = malloc(sizeof(int64_t) * (size_t)(s->slots_mask + 1));
    s->run = malloc(sizeof(int64_t) * (size_t)resync_after);
    if (!s->seen || !s->run) return -1;
    for (int64_t i = 0; i <= s->slots_mask; i++) s->seen[i] = -1;
    s->newest = -1;
    return 0;
}

void s6d_seq_free(s6d_seq *s) {
    free(s->seen);
    free(s->run);
    s->seen = s->run = NULL;
}

static int64_t stretch_lost(const s6d_seq *s) {
    if (!s->has_first) return 0;
    int64_t l = s->newest - s->first + 1 - s->unique;
    return l > 0 ? l : 0;
}

static void synchronise(s6d_seq *s) {
    if (s->synced) {
        s->resyncs++;
        s->unique -= s->run_counted;
        s->lost_before += stretch_lost(s);
        s->unique_before += s->unique;
    } else {
        s->out_of_window_n += s->pending - s->run_len;
        s->first_ever = s->run[0];
        s->has_first_ever = 1;
        s->synced = 1;
    }
    for (int64_t i = 0; i <= s->slots_mask; i++) s->seen[i] = -1;
    s->first = s->run[0];
    s->has_first = 1;
    s->newest = s->run[s->run_len - 1];
    s->unique = s->run_len;
    for (int i = 0; i < s->run_len; i++) s->seen[s->run[i] & s->slots_mask] = s->run[i];
    s->run_len = 0;
    s->run_counted = 0;
}

/* Add v to the run of unaccepted arrivals; 1 when the link synchronised on it. */
static int extend(s6d_seq *s, int64_t v, int counted) {
    if (s->run_len && v - s->run[s->run_len - 1] > 0 && v - s->run[s->run_len - 1] <= s->window) {
        s->run[s->run_len++] = v;
        s->run_counted += counted;
    } else {
        s->run[0] = v;
        s->run_len = 1;
        s->run_counted = counted;
    }
    if (s->run_len < s->resync_after) return 0;
    synchronise(s);
    return 1;
}

int s6d_seq_take(s6d_seq *s, int64_t v) {
    if (!s->synced) {
        s->pending++;
        return extend(s, v, 0) ? SQ_NEWEST : SQ_PENDING;
    }
    int64_t d = v - s->newest;
    int code;
    if (d > 0 && d <= s->window) {
        s->run_len = 0;
        s->newest = v;
        s->seen[v & s->slots_mask] = v;
        s->unique++;
        return SQ_NEWEST;
    }
    if (-s->window <= d && d <= 0) {
        int64_t slot = v & s->slots_mask;
        if (s->seen[slot] == v) {
            s->duplicate++;
            code = SQ_DUPLICATE;
        } else {
            s->seen[slot] = v;
            s->unique++;
            s->out_of_order++;
            code = SQ_OUT_OF_ORDER;
        }
    } else {
        s->out_of_window_n++;
        code = SQ_OUT_OF_WINDOW;
    }
    return extend(s, v, code == SQ_OUT_OF_ORDER) ? SQ_NEWEST : code;
}

int64_t s6d_seq_lost(const s6d_seq *s) { return s->lost_before + stretch_lost(s); }
int64_t s6d_seq_unique(const s6d_seq *s) { return s->unique_before + s->unique; }
int64_t s6d_seq_out_of_window(const s6d_seq *s) { return s->out_of_window_n + (s->synced ? 0 : s->pending); }
