/* What the native runner is told to do: the plan file harness/hil/runner.py writes (one
 * "key values…" line each; text values hex-encoded so that no path or string needs quoting). */
#ifndef S6D_PLAN_H
#define S6D_PLAN_H

#include <stddef.h>
#include <stdint.h>

#define S6D_MAX_SIG 64
#define S6D_MAX_PARAMS 64
#define S6D_TEXT 1024

typedef struct {
    int nvr;                    /* value references of one set/get call */
    unsigned vr[S6D_MAX_SIG];
    int nvalues;                /* values of that call (FMI 3.0 arrays: more than nvr) */
    double init[S6D_MAX_SIG];   /* the values before the first set (start values) */
    int nsig;                   /* signals, in datagram order */
    int index[S6D_MAX_SIG];     /* signal i is value index[i] of the call */
    char name[S6D_MAX_SIG][64];
} s6d_io;

typedef struct {
    char type;
    unsigned vr;
    char text[S6D_TEXT];
} s6d_param;

typedef struct {
    int fmi_version;
    char binary[S6D_TEXT], model_identifier[256], token[256], resources[S6D_TEXT];
    int controller;
    int64_t step_ns;
    double step_s;
    int64_t n_steps; /* -1: until the peer stops */
    int stop_defined;
    double stop_s;
    int64_t watchdog_periods, hold_periods;
    int follower;
    double connect_timeout_s;
    int64_t start_after;
    char bind_host[64], peer_host[64];
    int bind_port, peer_port;
    int nparams;
    s6d_param params[S6D_MAX_PARAMS];
    s6d_io recv, send, ref;
    char reference[S6D_TEXT];
    int nramp;
    int ramp_slot[S6D_MAX_SIG];
    double ramp_bias[S6D_MAX_SIG], ramp_du[S6D_MAX_SIG];
    double drop, duplicate, reorder, spike_rate;
    int64_t spike_periods;
    uint64_t seed;
    int64_t spin_ns;
    int cpu, mlock, fifo_priority;
    double floor_s;
    int warm_up;
    int64_t window;
    int resync_after;
    char out_json[S6D_TEXT], out_rows[S6D_TEXT], out_floor[S6D_TEXT];
    int transport;          /* 0: the §7 datagram; 1: DCP 1.0 over UDP_IPv4 (s6d_dcp.c) */
    char dcp_uuid[64];      /* 32 hex digits: the slave's uuid */
    int exit_on_deregister; /* DCP: end the process when the master deregisters */
} s6d_plan;

/* 0, or -1 with err filled (the line and what is wrong with it). */
int s6d_plan_read(const char *path, s6d_plan *p, char *err, size_t err_len);

#endif
