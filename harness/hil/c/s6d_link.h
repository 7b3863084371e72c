/* The UDP side of the native runner (docs/interfaces.md §7): the same receive bookkeeping as
 * harness/hil/link.py — peer filter, malformed reasons, sequence window, phase estimate, late. */
#ifndef S6D_LINK_H
#define S6D_LINK_H

#include <netinet/in.h>
#include <stdint.h>

#include "s6d_wire.h"

#define S6D_FOREIGN_SOURCES 8
#define S6D_MAX_CORRECTIONS 20

typedef struct {
    int64_t period_ns, first_block, block, gain_num, gain_den, deadband_ns;
    int has_theta, has_block_min;
    int64_t theta_ns, block_min, n, blocks;
    int64_t corrections[S6D_MAX_CORRECTIONS];
    int ncorrections;
} s6d_aligner;

typedef struct {
    int fd;
    struct sockaddr_in peer;
    char peer_text[96], bound_text[96];
    s6d_codec codec;
    s6d_seq seq;
    s6d_aligner aligner;
    int64_t *epoch_ns, period_ns; /* the session's schedule */
    int64_t rt_minus_mono_ns;     /* CLOCK_REALTIME − CLOCK_MONOTONIC: kernel arrival stamps */
    int64_t align_blocks_done, resyncs_seen;
    int linked, has_newest;
    double newest[S6D_HEADER + 64];
    int64_t fresh, received, late, foreign, send_errors, sent;
    int64_t malformed[R_N];
    char foreign_sources[S6D_FOREIGN_SOURCES][64];
    int nforeign_sources;
    char mismatch[512]; /* the peer's first datagram spoke another protocol */
    unsigned char rx[65536];
} s6d_link;

/* 0, or -1 with err. */
int s6d_link_open(s6d_link *l, const char *bind_host, int bind_port, const char *peer_host, int peer_port,
                  int n_send, int n_recv, int64_t window, int resync_after, int64_t *epoch_ns, int64_t period_ns,
                  char *err, size_t err_len);
void s6d_link_send(s6d_link *l, const unsigned char *data, size_t n);
/* Drain the socket; the number of datagrams that became the newest, or -1 on a protocol mismatch. */
int s6d_link_poll(s6d_link *l, int64_t now_ns);
/* Drop what queued before the loop started (checking the first datagram): -1 on a mismatch. */
int s6d_link_discard(s6d_link *l);
int64_t s6d_link_newest_seq(const s6d_link *l);
long s6d_link_kernel_drops(const s6d_link *l);
void s6d_link_close(s6d_link *l);

void s6d_aligner_init(s6d_aligner *a, int64_t period_ns);
int s6d_aligner_add(s6d_aligner *a, int64_t theta_ns);
int64_t s6d_aligner_error(const s6d_aligner *a, int64_t epoch_ns);
int64_t s6d_aligner_correction(s6d_aligner *a, int64_t epoch_ns);

int64_t s6d_now_ns(void);

#endif
