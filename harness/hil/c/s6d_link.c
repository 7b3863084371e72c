/* See s6d_link.h; the rules are harness/hil/link.py's and harness/hil/pacing.py's (PhaseAligner). */
#include "s6d_link.h"

#include <arpa/inet.h>
#include <errno.h>
#include <netdb.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define RCVBUF_BYTES (4 << 20)

int64_t s6d_now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

static int64_t realtime_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_REALTIME, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

/* --- the phase estimate ------------------------------------------------------------------ */

void s6d_aligner_init(s6d_aligner *a, int64_t period_ns) {
    memset(a, 0, sizeof *a);
    a->period_ns = period_ns;
    a->first_block = 64;
    a->block = 1000;
    a->gain_num = 1;
    a->gain_den = 2;
    a->deadband_ns = 3000;
}

int s6d_aligner_add(s6d_aligner *a, int64_t theta) {
    if (!a->has_block_min || theta < a->block_min) a->block_min = theta, a->has_block_min = 1;
    if (!a->has_theta || (a->blocks == 0 && theta < a->theta_ns)) a->theta_ns = theta, a->has_theta = 1;
    a->n++;
    if (a->n >= (a->blocks == 0 ? a->first_block : a->block)) {
        a->theta_ns = a->block_min;
        a->has_block_min = 0;
        a->n = 0;
        a->blocks++;
        return 1;
    }
    return 0;
}

static int64_t floor_mod(int64_t a, int64_t p) {
    int64_t r = a % p;
    return r < 0 ? r + p : r;
}

int64_t s6d_aligner_error(const s6d_aligner *a, int64_t epoch_ns) {
    if (!a->has_theta) return 0;
    int64_t p = a->period_ns;
    return floor_mod(a->theta_ns - epoch_ns + p / 2, p) - p / 2;
}

int64_t s6d_aligner_correction(s6d_aligner *a, int64_t epoch_ns) {
    int64_t e = s6d_aligner_error(a, epoch_ns), shift = 0;
    if (a->blocks <= 1) {
        shift = e;
    } else if (llabs(e) > a->deadband_ns) {
        int64_t cap = a->period_ns / 10;
        shift = e * a->gain_num / a->gain_den;
        shift = shift > cap ? cap : shift < -cap ? -cap : shift;
    }
    if (shift && a->ncorrections < S6D_MAX_CORRECTIONS) a->corrections[a->ncorrections++] = shift;
    return shift;
}

/* --- the socket ----------------------------------------------------------------------------- */

static int resolve(const char *host, int port, struct sockaddr_in *out) {
    struct addrinfo hints = {0}, *res = NULL;
    hints.ai_family = AF_INET;
    hints.ai_socktype = SOCK_DGRAM;
    if (getaddrinfo(host, NULL, &hints, &res) || !res) return -1;
    memcpy(out, res->ai_addr, sizeof *out);
    out->sin_port = htons((uint16_t)port);
    freeaddrinfo(res);
    return 0;
}

int s6d_link_open(s6d_link *l, const char *bind_host, int bind_port, const char *peer_host, int peer_port,
                  int n_send, int n_recv, int64_t window, int resync_after, int64_t *epoch_ns, int64_t period_ns,
                  char *err, size_t err_len) {
    struct sockaddr_in me;
    int one = 1, rcv = RCVBUF_BYTES;
    memset(l, 0, sizeof *l);
    l->fd = -1;
    l->codec.n_send = n_send;
    l->codec.n_recv = n_recv;
    l->epoch_ns = epoch_ns;
    l->period_ns = period_ns;
    snprintf(l->peer_text, sizeof l->peer_text, "%s:%d", peer_host, peer_port);
    s6d_aligner_init(&l->aligner, period_ns);
    if (s6d_seq_init(&l->seq, window, resync_after)) {
        snprintf(err, err_len, "sequence window %lld / resync %d: not valid", (long long)window, resync_after);
        return -1;
    }
    if (resolve(peer_host, peer_port, &l->peer)) {
        snprintf(err, err_len, "--peer %s: cannot resolve (the native runner speaks IPv4)", l->peer_text);
        return -1;
    }
    if (resolve(bind_host, bind_port, &me)) {
        snprintf(err, err_len, "--bind %s:%d: cannot resolve (the native runner speaks IPv4)", bind_host, bind_port);
        return -1;
    }
    l->fd = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    if (l->fd < 0) {
        snprintf(err, err_len, "--bind %s:%d: cannot open a UDP socket: %s", bind_host, bind_port, strerror(errno));
        return -1;
    }
    if (setsockopt(l->fd, SOL_SOCKET, SO_RCVBUFFORCE, &rcv, sizeof rcv))
        setsockopt(l->fd, SOL_SOCKET, SO_RCVBUF, &rcv, sizeof rcv);
    setsockopt(l->fd, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one);
    if (bind(l->fd, (struct sockaddr *)&me, sizeof me)) {
        snprintf(err, err_len, "--bind %s:%d: cannot bind a UDP socket: %s", bind_host, bind_port, strerror(errno));
        return -1;
    }
    socklen_t len = sizeof me;
    getsockname(l->fd, (struct sockaddr *)&me, &len);
    char host[INET_ADDRSTRLEN];
    inet_ntop(AF_INET, &me.sin_addr, host, sizeof host);
    snprintf(l->bound_text, sizeof l->bound_text, "%s:%d", host, ntohs(me.sin_port));
    l->rt_minus_mono_ns = realtime_ns() - s6d_now_ns();
    return 0;
}

void s6d_link_send(s6d_link *l, const unsigned char *data, size_t n) {
    if (sendto(l->fd, data, n, 0, (struct sockaddr *)&l->peer, sizeof l->peer) == (ssize_t)n)
        l->sent++;
    else
        l->send_errors++;
}

static void note_foreign(s6d_link *l, const struct sockaddr_in *a) {
    char t[64], host[INET_ADDRSTRLEN];
    l->foreign++;
    if (l->nforeign_sources >= S6D_FOREIGN_SOURCES) return;
    inet_ntop(AF_INET, &a->sin_addr, host, sizeof host);
    snprintf(t, sizeof t, "%s:%d", host, ntohs(a->sin_port));
    for (int i = 0; i < l->nforeign_sources; i++)
        if (!strcmp(l->foreign_sources[i], t)) return;
    memcpy(l->foreign_sources[l->nforeign_sources++], t, sizeof t);
}

/* One datagram: -1 (ICMP error or nothing left), else its length; *arrival_ns: the kernel's stamp. */
static ssize_t receive(s6d_link *l, struct sockaddr_in *from, int64_t *arrival_ns) {
    struct iovec iov = {l->rx, sizeof l->rx};
    char control[128];
    struct msghdr m = {0};
    m.msg_name = from;
    m.msg_namelen = sizeof *from;
    m.msg_iov = &iov;
    m.msg_iovlen = 1;
    m.msg_control = control;
    m.msg_controllen = sizeof control;
    ssize_t n = recvmsg(l->fd, &m, 0);
    if (n < 0) return errno == EAGAIN || errno == EWOULDBLOCK ? -2 : -1;
    *arrival_ns = 0;
    for (struct cmsghdr *c = CMSG_FIRSTHDR(&m); c; c = CMSG_NXTHDR(&m, c)) {
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS) {
            struct timespec ts;
            memcpy(&ts, CMSG_DATA(c), sizeof ts);
            *arrival_ns = (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec - l->rt_minus_mono_ns;
        }
    }
    return n;
}

static int from_peer(const s6d_link *l, const struct sockaddr_in *a) {
    return a->sin_port == l->peer.sin_port && a->sin_addr.s_addr == l->peer.sin_addr.s_addr;
}

static int take(s6d_link *l, size_t n, int64_t now_ns, int64_t arrival_ns) {
    double f[S6D_HEADER + 64];
    int reason = s6d_check(&l->codec, l->rx, n, f);
    if (reason != R_GOOD) {
        l->malformed[reason]++;
        return 0;
    }
    l->linked = 1;
    l->received++;
    if (s6d_seq_take(&l->seq, (int64_t)f[2]) != SQ_NEWEST) return 0;
    memcpy(l->newest, f, sizeof(double) * (size_t)(S6D_HEADER + l->codec.n_recv));
    l->has_newest = 1;
    l->fresh++;
    if (l->seq.resyncs != l->resyncs_seen) { /* a restarted peer: its clock restarted too */
        s6d_aligner old = l->aligner;
        l->resyncs_seen = l->seq.resyncs;
        s6d_aligner_init(&l->aligner, l->period_ns);
        memcpy(l->aligner.corrections, old.corrections, sizeof old.corrections);
        l->aligner.ncorrections = old.ncorrections;
    }
    int64_t sent_ns = (int64_t)(f[4] * 1e9);
    int64_t at = arrival_ns > 0 && arrival_ns <= now_ns ? arrival_ns : now_ns;
    if (s6d_aligner_add(&l->aligner, at - sent_ns)) l->align_blocks_done++;
    int64_t theta = l->aligner.has_theta ? l->aligner.theta_ns : at - sent_ns, p = l->period_ns;
    int64_t e = *l->epoch_ns, rel = sent_ns + theta - e;
    int64_t due = e + ((rel >= 0 ? rel / p : -((-rel + p - 1) / p)) + 1) * p;
    if (at > due) l->late++; /* by its arrival (the kernel's stamp): the link's lateness, not our wake-up's */
    return 1;
}

int s6d_link_poll(s6d_link *l, int64_t now_ns) {
    int got = 0;
    for (;;) {
        struct sockaddr_in from;
        int64_t arrival;
        ssize_t n = receive(l, &from, &arrival);
        if (n == -2) return got;
        if (n < 0) continue; /* ICMP port unreachable: the peer is not there (yet) */
        if (!from_peer(l, &from)) {
            note_foreign(l, &from);
            continue;
        }
        if (!l->linked && s6d_first_check(&l->codec, l->rx, (size_t)n, l->peer_text, l->mismatch, sizeof l->mismatch))
            return -1;
        got += take(l, (size_t)n, now_ns, arrival);
    }
}

int s6d_link_discard(s6d_link *l) {
    for (;;) {
        struct sockaddr_in from;
        int64_t arrival;
        ssize_t n = receive(l, &from, &arrival);
        if (n == -2) return 0;
        if (n < 0) continue;
        if (!from_peer(l, &from)) {
            note_foreign(l, &from);
            continue;
        }
        if (!l->linked && s6d_first_check(&l->codec, l->rx, (size_t)n, l->peer_text, l->mismatch, sizeof l->mismatch))
            return -1;
    }
}

int64_t s6d_link_newest_seq(const s6d_link *l) { return l->seq.newest; }

long s6d_link_kernel_drops(const s6d_link *l) {
    struct stat st;
    char buf[512], inode[32];
    if (fstat(l->fd, &st)) return -1;
    snprintf(inode, sizeof inode, "%lu", (unsigned long)st.st_ino);
    FILE *f = fopen("/proc/net/udp", "r");
    if (!f) return -1;
    long drops = -1;
    while (fgets(buf, sizeof buf, f)) {
        char *cols[16], *save = NULL;
        int n = 0;
        for (char *t = strtok_r(buf, " \n", &save); t && n < 16; t = strtok_r(NULL, " \n", &save)) cols[n++] = t;
        if (n >= 13 && !strcmp(cols[9], inode)) drops = strtol(cols[12], NULL, 10);
    }
    fclose(f);
    return drops;
}

void s6d_link_close(s6d_link *l) {
    if (l->fd >= 0) close(l->fd);
    l->fd = -1;
    s6d_seq_free(&l->seq);
}
