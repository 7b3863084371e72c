/* The HIL datagram and the peer's sequence numbers (docs/interfaces.md §7), for the native runner.
 * The same checks, in the same order, as harness/hil/datagram.py (Codec) and harness/hil/sequence.py
 * (SequenceTracker): the Python bridge and this runner count every datagram under the same reason. */
#ifndef S6D_WIRE_H
#define S6D_WIRE_H

#include <stddef.h>
#include <stdint.h>

#define S6D_MAGIC 6000001.0
#define S6D_VERSION 1.0
#define S6D_HEADER 7
#define S6D_COUNTER_LIMIT 9007199254740992.0 /* 2^53 */

enum { ST_RUNNING = 0, ST_HOLDING = 1, ST_RAMPING = 2, ST_STOPPED = 3 };
enum { R_GOOD = -1, R_SHORT = 0, R_MAGIC, R_VERSION, R_COUNT, R_LENGTH, R_HEADER, R_NAN, R_N };
enum { F_SEQ = 0, F_ECHO, F_TIME, F_STATUS, F_N };
enum { SQ_NEWEST = 0, SQ_DUPLICATE, SQ_OUT_OF_ORDER, SQ_OUT_OF_WINDOW, SQ_PENDING };

extern const char *const s6d_reason_names[R_N];

/* One little-endian float64 (whatever the host's byte order). */
double s6d_get_le(const unsigned char *p);
void s6d_put_le(unsigned char *p, double d);
extern const char *const s6d_field_names[F_N];

typedef struct {
    int n_send, n_recv;
    long header_fields[F_N];
} s6d_codec;

/* Unpack a datagram of nbytes into out (S6D_HEADER + n_recv doubles); R_GOOD or a reason. */
int s6d_check(s6d_codec *c, const unsigned char *buf, size_t nbytes, double *out);
/* 0, or 1 with msg filled when the peer's first datagram speaks another version or count. */
int s6d_first_check(const s6d_codec *c, const unsigned char *buf, size_t nbytes, const char *peer, char *msg,
                    size_t msg_len);
/* Our datagram: header + values, little-endian, into out (8 * (S6D_HEADER + n_send) bytes). */
size_t s6d_pack(const s6d_codec *c, unsigned char *out, int64_t seq, int64_t echo, double time_s, int status,
                const double *values);

typedef struct {
    int64_t window;
    int resync_after;
    int64_t slots_mask;
    int64_t *seen;
    int64_t *run;
    int run_len, run_counted;
    int synced;
    int64_t newest, first, first_ever;
    int has_first, has_first_ever;
    int64_t unique, unique_before, lost_before, pending;
    int64_t duplicate, out_of_order, out_of_window_n, resyncs;
} s6d_seq;

int s6d_seq_init(s6d_seq *s, int64_t window, int resync_after);
void s6d_seq_free(s6d_seq *s);
int s6d_seq_take(s6d_seq *s, int64_t v);
int64_t s6d_seq_lost(const s6d_seq *s);
int64_t s6d_seq_unique(const s6d_seq *s);
int64_t s6d_seq_out_of_window(const s6d_seq *s);

#endif
