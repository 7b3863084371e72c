/* See s6d_dcp.h. PDU layouts (little-endian, no length indicator on UDP):
 *   request:  type_id u8 | pdu_seq_id u16 | receiver u8 | …   (STC_*: state_id u8 at 4)
 *   RSP_ack:  0xB0 | sender u8 | resp_seq_id u16
 *   RSP_nack: 0xB1 | sender | resp_seq_id u16 | exp_seq_id u16 | error_code u16
 *   RSP_state_ack: 0xB2 | sender | resp_seq_id u16 | state_id u8
 *   RSP_error_ack: 0xB3 | sender | resp_seq_id u16 | error_code u16
 *   NTF_state_changed: 0xE0 | sender | state_id
 *   DAT_input_output: 0xF0 | pdu_seq_id u16 | data_id u16 | payload (float64 per pos)
 * Inputs are DCP value references 0 … n_recv − 1 (the receive list), outputs n_recv … (the
 * send list), as `stage6dof hil dcpx` writes them into the slave description. */
#include "s6d_dcp.h"

#include <arpa/inet.h>
#include <errno.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

enum { ALIVE = 0, CONFIGURATION, PREPARING, PREPARED, CONFIGURING, CONFIGURED, INITIALIZING, INITIALIZED,
       SENDING_I, SYNCHRONIZING, SYNCHRONIZED, RUNNING, COMPUTING, COMPUTED, SENDING_D, STOPPING, STOPPED,
       ERROR_HANDLING, ERROR_RESOLVED, N_STATES };
static const char *const state_names[N_STATES] = {
    "ALIVE", "CONFIGURATION", "PREPARING", "PREPARED", "CONFIGURING", "CONFIGURED", "INITIALIZING",
    "INITIALIZED", "SENDING_I", "SYNCHRONIZING", "SYNCHRONIZED", "RUNNING", "COMPUTING", "COMPUTED",
    "SENDING_D", "STOPPING", "STOPPED", "ERROR_HANDLING", "ERROR_RESOLVED"};

enum { STC_REGISTER = 0x01, STC_DEREGISTER, STC_PREPARE, STC_CONFIGURE, STC_INITIALIZE, STC_RUN, STC_DO_STEP,
       STC_SEND_OUTPUTS, STC_STOP, STC_RESET, CFG_TIME_RES = 0x20, CFG_STEPS, CFG_INPUT, CFG_OUTPUT, CFG_CLEAR,
       CFG_TARGET_NET, CFG_SOURCE_NET, CFG_PARAMETER, CFG_TUNABLE, CFG_PARAM_NET, CFG_LOGGING, CFG_SCOPE,
       INF_STATE = 0x80, INF_ERROR, INF_LOG, RSP_ACK = 0xB0, RSP_NACK, RSP_STATE_ACK, RSP_ERROR_ACK,
       NTF_STATE_CHANGED = 0xE0, DAT_INPUT_OUTPUT = 0xF0 };

enum { E_GENERIC = 0x1001, E_NOT_ALLOWED = 0x1003, E_LENGTH = 0x2001, E_MAJOR = 0x2005, E_MINOR = 0x2006,
       E_NETWORK = 0x2007, E_OP_MODE = 0x2008, E_SOURCE_TYPE = 0x200B, E_START_TIME = 0x200C,
       E_STATE_ID = 0x200D, E_STEPS = 0x200E, E_TIME_RES = 0x200F, E_TRANSPORT = 0x2010, E_UUID = 0x2011,
       E_VR = 0x2012, E_SEQ = 0x2013, E_GAP_IN = 0x3001, E_GAP_OUT = 0x3002, E_NW_IN = 0x3004, E_NW_OUT = 0x3005,
       E_NO_STEPS = 0x3008, E_NOT_SUPPORTED = 0x4005 };

#define MAX_NACK_KINDS 32
#define FLOAT64 9
#define OP_HRT 0
#define OP_SRT 1

typedef struct {
    s6d_session *s;
    int ctl, dat;
    struct sockaddr_in master, target, source;
    int has_master, has_target, has_source, has_seq;
    uint8_t id, uuid[16];
    int state, steps_set, in_configured, out_configured;
    uint16_t seq, in_id, out_id, dat_out_seq, dat_in_seq;
    uint32_t res_num, res_den, steps;
    int n_in, n_out, in_map[S6D_MAX_SIG], out_map[S6D_MAX_SIG];
    int has_dat_in;
    int64_t epoch_ns, start_ns, dat_in, dat_old, dat_bad, pdus, foreign, sessions;
    uint16_t nack_code[MAX_NACK_KINDS];
    int64_t nack_count[MAX_NACK_KINDS];
    int n_nack_kinds;
    uint16_t error;
    char visited[N_STATES * 16 + 64];
    int done;
    unsigned char rx[2048], tx[1024];
} dcp;

static uint16_t u16(const unsigned char *p) { return (uint16_t)(p[0] | p[1] << 8); }
static uint32_t u32(const unsigned char *p) { return (uint32_t)u16(p) | (uint32_t)u16(p + 2) << 16; }
static uint64_t u64(const unsigned char *p) { return (uint64_t)u32(p) | (uint64_t)u32(p + 4) << 32; }
static void put16(unsigned char *p, uint16_t v) { p[0] = (unsigned char)v, p[1] = (unsigned char)(v >> 8); }

/* --- responses ---------------------------------------------------------------------------- */

static void reply(dcp *d, const struct sockaddr_in *to, size_t n) {
    sendto(d->ctl, d->tx, n, 0, (const struct sockaddr *)to, sizeof *to);
}

static void ack(dcp *d, const struct sockaddr_in *to, uint16_t seq) {
    d->tx[0] = RSP_ACK, d->tx[1] = d->id;
    put16(d->tx + 2, seq);
    reply(d, to, 4);
}

static void nack(dcp *d, const struct sockaddr_in *to, uint16_t seq, uint16_t code) {
    int i = 0;
    while (i < d->n_nack_kinds && d->nack_code[i] != code) i++;
    if (i == d->n_nack_kinds && i < MAX_NACK_KINDS) d->nack_code[d->n_nack_kinds++] = code;
    if (i < MAX_NACK_KINDS) d->nack_count[i]++;
    d->tx[0] = RSP_NACK, d->tx[1] = d->id;
    put16(d->tx + 2, seq);
    put16(d->tx + 4, (uint16_t)(d->seq + 1));
    put16(d->tx + 6, code);
    reply(d, to, 8);
}

static void enter(dcp *d, int state) {
    d->state = state;
    size_t n = strlen(d->visited);
    snprintf(d->visited + n, sizeof d->visited - n, "%s%s", n ? "," : "", state_names[state]);
    if (!d->has_master) return;
    d->tx[0] = NTF_STATE_CHANGED, d->tx[1] = d->id, d->tx[2] = (unsigned char)state;
    reply(d, &d->master, 3);
}

/* --- configuration -------------------------------------------------------------------------- */

static void clear_config(dcp *d) {
    d->steps_set = d->in_configured = d->out_configured = 0;
    d->has_target = d->has_source = d->has_dat_in = 0;
    d->n_in = d->n_out = 0;
    for (int i = 0; i < S6D_MAX_SIG; i++) d->in_map[i] = d->out_map[i] = -1;
    d->res_num = 1;
    d->res_den = (uint32_t)(1e9 / (double)d->s->T + 0.5); /* the FMU's step as the resolution, steps 1 */
    d->steps = 1;
    if (d->dat >= 0) close(d->dat);
    d->dat = -1;
}

static int step_matches(const dcp *d, uint32_t steps, uint32_t num, uint32_t den) {
    return den && (int64_t)((double)steps * num * 1e9 / den + 0.5) == d->s->T;
}

static uint16_t cfg_network(dcp *d, const unsigned char *p, int target) {
    uint16_t data_id = u16(p + 4);
    if (p[6] != 0) return E_TRANSPORT; /* UDP_IPv4 only */
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_port = htons(u16(p + 7));
    a.sin_addr.s_addr = htonl(u32(p + 9));
    if (!a.sin_port) return E_NETWORK;
    if (target) {
        if (d->out_configured && data_id != d->out_id) return E_NETWORK;
        d->target = a, d->has_target = 1, d->out_id = data_id;
    } else {
        if (d->in_configured && data_id != d->in_id) return E_NETWORK;
        d->source = a, d->has_source = 1, d->in_id = data_id;
    }
    return 0;
}

static uint16_t cfg_io(dcp *d, const unsigned char *p, int input) {
    uint16_t data_id = u16(p + 4), pos = u16(p + 6);
    uint64_t vr = u64(p + 8);
    int n_recv = d->s->p->recv.nsig, n_send = d->s->p->send.nsig;
    if (pos >= S6D_MAX_SIG) return E_VR;
    if (input) {
        if (vr >= (uint64_t)n_recv) return E_VR;
        if (p[16] != FLOAT64) return E_SOURCE_TYPE;
        if (d->in_configured && data_id != d->in_id) return E_VR;
        d->in_id = data_id, d->in_configured = 1, d->in_map[pos] = (int)vr;
        if (pos + 1 > d->n_in) d->n_in = pos + 1;
    } else {
        if (vr < (uint64_t)n_recv || vr >= (uint64_t)(n_recv + n_send)) return E_VR;
        if (d->out_configured && data_id != d->out_id) return E_VR;
        d->out_id = data_id, d->out_configured = 1, d->out_map[pos] = (int)vr - n_recv;
        if (pos + 1 > d->n_out) d->n_out = pos + 1;
    }
    return 0;
}

static uint16_t configure(dcp *d, const unsigned char *p, int type) {
    switch (type) {
    case CFG_TIME_RES:
        if (!step_matches(d, d->steps, u32(p + 4), u32(p + 8))) return E_TIME_RES;
        d->res_num = u32(p + 4), d->res_den = u32(p + 8);
        return 0;
    case CFG_STEPS:
        if (!step_matches(d, u32(p + 4), d->res_num, d->res_den)) return E_STEPS;
        d->steps = u32(p + 4), d->steps_set = 1;
        return 0;
    case CFG_INPUT: return cfg_io(d, p, 1);
    case CFG_OUTPUT: return cfg_io(d, p, 0);
    case CFG_CLEAR: clear_config(d); return 0;
    case CFG_TARGET_NET: return cfg_network(d, p, 1);
    case CFG_SOURCE_NET: return cfg_network(d, p, 0);
    default: return E_NOT_SUPPORTED;
    }
}

/* Checked at STC_prepare: every position filled, network information for every data id. */
static uint16_t incomplete(const dcp *d) {
    for (int i = 0; i < d->n_in; i++)
        if (d->in_map[i] < 0) return E_GAP_IN;
    for (int i = 0; i < d->n_out; i++)
        if (d->out_map[i] < 0) return E_GAP_OUT;
    if (d->in_configured && !d->has_source) return E_NW_IN;
    if (d->out_configured && !d->has_target) return E_NW_OUT;
    if (d->out_configured && !d->steps_set) return E_NO_STEPS;
    return 0;
}

/* --- the state machine ------------------------------------------------------------------------- */

static int open_data(dcp *d) {
    d->dat = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    if (d->dat < 0) return -1;
    struct sockaddr_in a = d->source;
    if (!d->has_source) { /* outputs only: any port */
        memset(&a, 0, sizeof a);
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    }
    return bind(d->dat, (struct sockaddr *)&a, sizeof a);
}

static void error_state(dcp *d, uint16_t code) {
    d->error = code;
    enter(d, ERROR_HANDLING);
    enter(d, ERROR_RESOLVED);
}

static void send_outputs(dcp *d) {
    if (!d->out_configured || !d->has_target) return;
    d->tx[0] = DAT_INPUT_OUTPUT;
    put16(d->tx + 1, d->dat_out_seq++);
    put16(d->tx + 3, d->out_id);
    for (int i = 0; i < d->n_out; i++) s6d_put_le(d->tx + 5 + 8 * i, d->s->send_buf[d->out_map[i]]);
    sendto(d->dat >= 0 ? d->dat : d->ctl, d->tx, 5 + 8 * (size_t)d->n_out, 0, (struct sockaddr *)&d->target,
           sizeof d->target);
}

static int fmu_start(dcp *d, char *err, size_t n) {
    s6d_session *s = d->s;
    if (s->fmu_ready) { /* a reset session: a fresh instance */
        s->fmu.ops->release(&s->fmu);
        s->fmu_ready = 0;
    }
    s->j = s->k = s->fmu_steps = s->nrows = 0;
    return s6d_session_setup(s, s->p, err, n);
}

static uint16_t transition(dcp *d, int type, const unsigned char *p, size_t len) {
    char err[1024] = "";
    switch (type) {
    case STC_PREPARE: {
        uint16_t why = incomplete(d);
        if (why) return why;
        return 0;
    }
    case STC_RUN: {
        int64_t start_s = (int64_t)u64(p + 5);
        int64_t now_rt = (int64_t)time(NULL);
        if (start_s != 0 && start_s < now_rt) return E_START_TIME;
        d->start_ns = start_s ? start_s * 1000000000 - d->s->link.rt_minus_mono_ns : 0;
        return 0;
    }
    default: (void)len; (void)err; return 0;
    }
}

/* What a state-change request does once acknowledged (the slave's own transitions included). */
static void perform(dcp *d, int type) {
    char err[1024] = "";
    s6d_session *s = d->s;
    switch (type) {
    case STC_DEREGISTER:
        clear_config(d);
        d->has_master = d->has_seq = 0;
        d->state = ALIVE;
        strncat(d->visited, ",ALIVE", sizeof d->visited - strlen(d->visited) - 1);
        if (s->p->exit_on_deregister) d->done = 1;
        return;
    case STC_PREPARE:
        enter(d, PREPARING);
        if (open_data(d)) return error_state(d, E_NETWORK);
        return enter(d, PREPARED);
    case STC_CONFIGURE:
        enter(d, CONFIGURING);
        if (fmu_start(d, err, sizeof err)) {
            s6d_set_end(s, "error", err[0] ? err : s->end_reason);
            return error_state(d, E_GENERIC);
        }
        return enter(d, CONFIGURED);
    case STC_INITIALIZE: enter(d, INITIALIZING); return enter(d, INITIALIZED);
    case STC_SEND_OUTPUTS: enter(d, SENDING_I); send_outputs(d); return enter(d, CONFIGURED);
    case STC_RUN:
        if (d->state == CONFIGURED) {
            d->epoch_ns = d->start_ns ? d->start_ns : s6d_now_ns();
            s->k = 0;
            return enter(d, SYNCHRONIZING);
        }
        d->epoch_ns = d->start_ns ? d->start_ns : s6d_now_ns();
        s->k = 0;
        s->first_start = 0;
        s6d_set_end(s, "completed", "the master stopped the run");
        return enter(d, RUNNING);
    case STC_STOP:
        enter(d, STOPPING);
        if (s->fmu_ready) s->fmu.ops->terminate(&s->fmu);
        return enter(d, STOPPED);
    case STC_RESET:
        clear_config(d);
        return enter(d, CONFIGURATION);
    default: return;
    }
}

static int allowed(int state, int type) {
    switch (type) {
    case STC_REGISTER: return state == ALIVE;
    case STC_DEREGISTER: return state == CONFIGURATION || state == STOPPED || state == ERROR_RESOLVED;
    case STC_PREPARE: return state == CONFIGURATION;
    case STC_CONFIGURE: return state == PREPARED;
    case STC_INITIALIZE: return state == CONFIGURED;
    case STC_SEND_OUTPUTS: return state == INITIALIZED;
    case STC_RUN: return state == CONFIGURED || state == SYNCHRONIZED;
    case STC_STOP:
        return state >= PREPARING && state <= SENDING_D; /* the Operational superstate */
    case STC_RESET: return state == STOPPED || state == ERROR_RESOLVED;
    default: return type >= CFG_TIME_RES && type <= CFG_SCOPE ? state == CONFIGURATION : 1;
    }
}

static size_t expected_length(int type) {
    switch (type) {
    case STC_REGISTER: return 24;
    case STC_RUN: return 13;
    case STC_DO_STEP: return 9;
    case CFG_TIME_RES: return 12;
    case CFG_STEPS: return 10;
    case CFG_INPUT: return 17;
    case CFG_OUTPUT: return 16;
    case CFG_TARGET_NET:
    case CFG_SOURCE_NET: return 13;
    case CFG_CLEAR:
    case INF_STATE:
    case INF_ERROR: return 4;
    default: return type >= STC_DEREGISTER && type <= STC_RESET ? 5 : 0; /* 0: any (not supported) */
    }
}

static uint16_t check_register(dcp *d, const unsigned char *p) {
    if (memcmp(p + 5, d->uuid, 16)) return E_UUID;
    if (p[21] != OP_SRT && p[21] != OP_HRT) return E_OP_MODE;
    if (p[22] != 1) return E_MAJOR;
    if (p[23] != 0) return E_MINOR;
    return 0;
}

static void information(dcp *d, const struct sockaddr_in *from, int type, uint16_t seq) {
    d->tx[0] = type == INF_STATE ? RSP_STATE_ACK : RSP_ERROR_ACK;
    d->tx[1] = d->id;
    put16(d->tx + 2, seq);
    if (type == INF_STATE) {
        d->tx[4] = (unsigned char)d->state;
        return reply(d, from, 5);
    }
    put16(d->tx + 4, d->error);
    reply(d, from, 6);
}

static int from_master(const dcp *d, const struct sockaddr_in *a) {
    return a->sin_port == d->master.sin_port && a->sin_addr.s_addr == d->master.sin_addr.s_addr;
}

/* One control PDU: the checks in the standard's order, then ACK and the transition, or a NACK. */
static void handle(dcp *d, const unsigned char *p, size_t n, const struct sockaddr_in *from) {
    d->pdus++;
    if (d->has_master && !from_master(d, from)) {
        d->foreign++;
        return;
    }
    if (n < 4) {
        d->dat_bad++; /* no sequence id to answer */
        return;
    }
    int type = p[0];
    uint16_t seq = u16(p + 1);
    if (d->state != ALIVE && p[3] != d->id) return; /* another slave's */
    size_t want = expected_length(type);
    int known = want || type == CFG_PARAMETER || type == CFG_TUNABLE || type == CFG_PARAM_NET ||
                type == CFG_LOGGING || type == CFG_SCOPE || type == INF_LOG;
    if (!known) return nack(d, from, seq, E_NOT_SUPPORTED);
    if (want && n != want) return nack(d, from, seq, E_LENGTH);
    if (d->has_seq && seq != (uint16_t)(d->seq + 1) && type != INF_STATE && type != INF_ERROR)
        return nack(d, from, seq, E_SEQ);
    if (type == INF_STATE || type == INF_ERROR) return information(d, from, type, seq);
    if (!want || type == STC_DO_STEP) return nack(d, from, seq, E_NOT_SUPPORTED);
    if (!allowed(d->state, type)) return nack(d, from, seq, E_NOT_ALLOWED);
    if (type <= STC_RESET && p[4] != d->state) return nack(d, from, seq, E_STATE_ID);
    uint16_t why = type == STC_REGISTER ? check_register(d, p)
                   : type >= CFG_TIME_RES ? configure(d, p, type)
                                          : transition(d, type, p, n);
    if (why) return nack(d, from, seq, why);
    d->seq = seq;
    d->has_seq = 1;
    if (type == STC_REGISTER) {
        d->id = p[3];
        d->master = *from;
        d->has_master = 1;
        d->sessions++;
        ack(d, from, seq);
        return enter(d, CONFIGURATION);
    }
    ack(d, from, seq);
    perform(d, type);
}

/* --- data ------------------------------------------------------------------------------------ */

static void take_data(dcp *d, const unsigned char *p, size_t n) {
    if (n < 5 || p[0] != DAT_INPUT_OUTPUT || u16(p + 3) != d->in_id || n != 5 + 8 * (size_t)d->n_in) {
        d->dat_bad++;
        return;
    }
    uint16_t seq = u16(p + 1);
    if (d->has_dat_in && (int16_t)(seq - d->dat_in_seq) <= 0) { /* older or repeated: never applied */
        d->dat_old++;
        return;
    }
    double v[S6D_MAX_SIG];
    for (int i = 0; i < d->n_in; i++) {
        v[i] = s6d_get_le(p + 5 + 8 * i);
        if (v[i] - v[i] != 0.0) {
            d->dat_bad++;
            return;
        }
    }
    for (int i = 0; i < d->n_in; i++) d->s->link.newest[S6D_HEADER + d->in_map[i]] = v[i];
    d->s->link.fresh++;
    d->s->link.has_newest = 1;
    d->dat_in_seq = seq;
    d->has_dat_in = 1;
    d->dat_in++;
}

static void drain(dcp *d) {
    for (;;) {
        struct sockaddr_in from;
        socklen_t len = sizeof from;
        ssize_t n = recvfrom(d->ctl, d->rx, sizeof d->rx, MSG_DONTWAIT, (struct sockaddr *)&from, &len);
        if (n < 0) break;
        handle(d, d->rx, (size_t)n, &from);
    }
    while (d->dat >= 0) {
        ssize_t n = recv(d->dat, d->rx, sizeof d->rx, MSG_DONTWAIT);
        if (n < 0) break;
        take_data(d, d->rx, (size_t)n);
    }
}

/* Until deadline dl: sleep, then spin the last spin_ns, reading both sockets. */
static int64_t pace(dcp *d, int64_t dl) {
    int64_t now = s6d_now_ns();
    drain(d);
    if (dl - d->s->spin_ns > now) {
        struct timespec ts = {(time_t)((dl - d->s->spin_ns) / 1000000000), (long)((dl - d->s->spin_ns) % 1000000000)};
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
    }
    while ((now = s6d_now_ns()) < dl) drain(d);
    drain(d);
    return now;
}

static void running_period(dcp *d) {
    s6d_session *s = d->s;
    int64_t dl = d->epoch_ns + s->k * s->T, start = pace(d, dl);
    if (d->state != RUNNING) return;
    int fresh = s->link.fresh != s->last_fresh;
    s->last_fresh = s->link.fresh;
    if (!fresh) s->stale++;
    if (s->j == 0) s->first_start = start;
    if (s->p->n_steps < 0 || s->j < s->p->n_steps) {
        if (s->fmu_ready && s6d_step(s, fresh)) {
            error_state(d, E_GENERIC);
            return;
        }
    }
    send_outputs(d);
    int64_t end = s6d_now_ns();
    s->link.seq.newest = d->dat_in - 1; /* rows: how many inputs arrived (the peer's count) */
    s6d_record(s, start - dl, end - start);
    if (end > dl + s->T) s->misses++;
    s->last_end = end;
    s->k++;
    s->j++;
}

static void synchronizing_period(dcp *d) {
    s6d_session *s = d->s;
    pace(d, d->epoch_ns + s->k * s->T);
    if (d->state != SYNCHRONIZING && d->state != SYNCHRONIZED) return;
    send_outputs(d);
    s->k++;
    if (d->state == SYNCHRONIZING && (d->has_dat_in || !d->in_configured)) enter(d, SYNCHRONIZED);
}

static void idle(dcp *d) {
    struct pollfd fds[2] = {{d->ctl, POLLIN, 0}, {d->dat, POLLIN, 0}};
    poll(fds, d->dat >= 0 ? 2 : 1, 10);
    drain(d);
}

/* --- results --------------------------------------------------------------------------------- */

static int report(const dcp *d, const s6d_rt *rt) {
    const s6d_session *s = d->s;
    FILE *f = fopen(s->p->out_json, "w");
    if (!f) return -1;
    fprintf(f, "{\"status\":\"%s\",\"reason\":\"", s->end_status);
    for (const char *c = s->end_reason; *c; c++) fprintf(f, *c == '"' || *c == '\\' ? "\\%c" : "%c", *c);
    fprintf(f, "\",\"transport\":\"DCP 1.0 UDP_IPv4\",\"state\":\"%s\",\"states_visited\":\"%s\",", state_names[d->state],
            d->visited);
    fprintf(f, "\"steps\":%lld,\"fmu_steps\":%lld,\"deadline_misses\":%lld,\"stale_periods\":%lld,",
            (long long)s->j, (long long)s->fmu_steps, (long long)s->misses, (long long)s->stale);
    fprintf(f, "\"first_start_ns\":%lld,\"last_end_ns\":%lld,\"rows\":%lld,\"row_width\":%d,",
            (long long)s->first_start, (long long)s->last_end, (long long)s->nrows, s->row_width);
    fprintf(f, "\"pdus\":%lld,\"foreign\":%lld,\"sessions\":%lld,\"dat_in\":%lld,\"dat_old\":%lld,\"dat_bad\":%lld,",
            (long long)d->pdus, (long long)d->foreign, (long long)d->sessions, (long long)d->dat_in,
            (long long)d->dat_old, (long long)d->dat_bad);
    fprintf(f, "\"dat_out\":%u,\"time_resolution\":[%u,%u],\"steps_per_period\":%u,\"nacks\":{", d->dat_out_seq,
            d->res_num, d->res_den, d->steps);
    for (int i = 0; i < d->n_nack_kinds; i++)
        fprintf(f, "%s\"0x%04X\":%lld", i ? "," : "", d->nack_code[i], (long long)d->nack_count[i]);
    fprintf(f, "},\"realtime\":{\"scheduler\":\"%s\",\"floor_periods\":%lld,\"floor_misses\":%lld}}\n", rt->sched,
            (long long)rt->floor_periods, (long long)rt->floor_misses);
    return fclose(f);
}

static int hex_uuid(const char *text, uint8_t *out) {
    if (strlen(text) != 32) return -1;
    for (int i = 0; i < 16; i++) {
        unsigned v;
        if (sscanf(text + 2 * i, "%2x", &v) != 1) return -1;
        out[i] = (uint8_t)v;
    }
    return 0;
}

int s6d_dcp_serve(s6d_session *s, s6d_rt *rt) {
    static dcp d;
    memset(&d, 0, sizeof d);
    d.s = s;
    d.ctl = s->link.fd;
    d.dat = -1;
    s->T = s->p->step_ns;
    s->spin_ns = s->p->spin_ns;
    s->h = s->p->step_s;
    s->row_width = S6D_ROW_HEAD + s->p->recv.nsig + s->p->send.nsig;
    s6d_set_end(s, "completed", "deregistered");
    if (hex_uuid(s->p->dcp_uuid, d.uuid)) {
        s6d_set_end(s, "error", "the plan's DCP uuid is not 32 hex digits");
        return report(&d, rt) ? 1 : 0;
    }
    clear_config(&d);
    enter(&d, ALIVE);
    fprintf(stderr, "stage6dof hil: DCP slave alive on %s\n", s->link.bound_text);
    fflush(stderr);
    while (!d.done && !s6d_stop_signal) {
        if (d.state == RUNNING)
            running_period(&d);
        else if (d.state == SYNCHRONIZING || d.state == SYNCHRONIZED)
            synchronizing_period(&d);
        else
            idle(&d);
    }
    if (s6d_stop_signal) s6d_set_end(s, "interrupted", s6d_stop_signal == SIGTERM ? "SIGTERM" : "SIGINT (Ctrl-C)");
    if (d.dat >= 0) close(d.dat);
    int bad = s6d_write_rows(s) | report(&d, rt);
    return bad ? 1 : 0;
}
