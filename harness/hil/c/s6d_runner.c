/* s6d_runner PLAN: one native FMI 2.0 / 3.0 FMU served in real time over the HIL datagram
 * (docs/interfaces.md §7; docs/hil-realtime.md). No Python in this process: harness/hil/runner.py
 * writes the plan, starts this program and reads its results.
 *
 * Order: real-time set-up (CPU pin, mlockall, SCHED_FIFO: each refusal said plainly and kept in the
 * results), socket bound, FMU instantiated, parameters, initialisation, warm-up; the VM floor (an
 * empty loop at the run's rate for floor_s seconds on the same deadlines); connect; run; stop. */
#include <errno.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <signal.h>
#include <sys/prctl.h>
#include <unistd.h>

#include "s6d_dcp.h"
#include "s6d_report.h"

static void on_signal(int sig) { s6d_stop_signal = sig; }

static int realtime_setup(const s6d_plan *p, s6d_rt *rt, char *err, size_t n) {
    prctl(PR_SET_TIMERSLACK, 1UL, 0UL, 0UL, 0UL); /* wake on the deadline, not up to 50 µs after it */
    snprintf(rt->cpu, sizeof rt->cpu, "not pinned");
    snprintf(rt->mlock, sizeof rt->mlock, "not asked");
    snprintf(rt->sched, sizeof rt->sched, "SCHED_OTHER (not asked)");
    if (p->cpu >= 0) {
        cpu_set_t set;
        CPU_ZERO(&set);
        CPU_SET(p->cpu, &set);
        if (sched_setaffinity(0, sizeof set, &set)) {
            snprintf(err, n, "--cpu %d: cannot pin the runner: %s", p->cpu, strerror(errno));
            return -1;
        }
        snprintf(rt->cpu, sizeof rt->cpu, "pinned to CPU %d", p->cpu);
    }
    if (p->mlock) {
        if (mlockall(MCL_CURRENT | MCL_FUTURE))
            snprintf(rt->mlock, sizeof rt->mlock, "refused by the system: mlockall: %s (memory may page)",
                     strerror(errno));
        else
            snprintf(rt->mlock, sizeof rt->mlock, "locked (mlockall current and future)");
    }
    if (p->fifo_priority > 0) {
        struct sched_param sp = {.sched_priority = p->fifo_priority};
        if (sched_setscheduler(0, SCHED_FIFO, &sp))
            snprintf(rt->sched, sizeof rt->sched,
                     "SCHED_OTHER: SCHED_FIFO priority %d refused by the system: %s (needs CAP_SYS_NICE or an "
                     "rtprio limit)", p->fifo_priority, strerror(errno));
        else
            snprintf(rt->sched, sizeof rt->sched, "SCHED_FIFO priority %d", p->fifo_priority);
    }
    if (strstr(rt->mlock, "refused") || strstr(rt->sched, "refused"))
        fprintf(stderr, "stage6dof hil: %s; %s\n", strstr(rt->mlock, "refused") ? rt->mlock : "memory as asked",
                rt->sched);
    return 0;
}

/* The VM floor: an empty loop paced like the run for floor_s, its lateness per period. */
static void measure_floor(s6d_session *s, s6d_rt *rt) {
    int64_t n = (int64_t)(s->p->floor_s * 1e9) / s->T;
    if (n <= 0) return;
    rt->floor_jitter = malloc(sizeof(int64_t) * (size_t)n);
    if (!rt->floor_jitter) return;
    int bad;
    s->quiet = 1;
    int64_t epoch = s6d_now_ns();
    for (int64_t k = 0; k < n && !s6d_stop_signal; k++) {
        int64_t dl = epoch + k * s->T, start = s6d_wait(s, dl, &bad), end = s6d_now_ns();
        rt->floor_jitter[k] = start - dl;
        if (end > dl + s->T) rt->floor_misses++;
        rt->floor_periods = k + 1;
    }
    s->quiet = 0;
}

static int finish(s6d_session *s, s6d_rt *rt, const char *error) {
    if (s->fmu_ready) {
        if (!error && strcmp(s->end_status, "error")) s->fmu.ops->terminate(&s->fmu);
        s->fmu.ops->release(&s->fmu);
    }
    int bad = s6d_write_rows(s) | s6d_write_floor(s, rt) | s6d_write_report(s, rt, error);
    s6d_link_close(&s->link);
    if (bad) fprintf(stderr, "s6d_runner: cannot write the results %s\n", s->p->out_json);
    return bad ? 1 : 0;
}

/* DCP: the FMU is instantiated at STC_configure; the floor first, on the step of the plan. */
static int serve_dcp(s6d_session *s, s6d_rt *rt) {
    s->T = s->p->step_ns;
    s->spin_ns = s->p->spin_ns;
    measure_floor(s, rt);
    int bad = s6d_dcp_serve(s, rt) | s6d_write_floor(s, rt);
    if (s->fmu_ready) s->fmu.ops->release(&s->fmu);
    s6d_link_close(&s->link);
    return bad;
}

int main(int argc, char **argv) {
    static s6d_plan plan;
    static s6d_session s;
    static s6d_rt rt;
    char err[1024] = "";
    /* The runner lives no longer than the process that started it: killed with it, as the Python
     * bridge would be, so the peer's watchdog (not a runner left running) sees the side go. */
    const pid_t parent = getppid();
    if (prctl(PR_SET_PDEATHSIG, SIGKILL) != 0 || getppid() != parent) {
        return 2;
    }
    if (argc != 2) {
        fprintf(stderr, "usage: s6d_runner PLAN (written by harness/hil/runner.py)\n");
        return 2;
    }
    if (s6d_plan_read(argv[1], &plan, err, sizeof err)) {
        fprintf(stderr, "s6d_runner: %s\n", err);
        return 2;
    }
    signal(SIGTERM, on_signal);
    signal(SIGINT, on_signal);
    s.p = &plan;
    s.link.fd = -1;
    if (realtime_setup(&plan, &rt, err, sizeof err)) return finish(&s, &rt, err);
    if (s6d_link_open(&s.link, plan.bind_host, plan.bind_port, plan.peer_host, plan.peer_port, plan.send.nsig,
                      plan.recv.nsig, plan.window, plan.resync_after, &s.epoch_ns, plan.step_ns, err, sizeof err))
        return finish(&s, &rt, err);
    if (plan.transport == 1) return serve_dcp(&s, &rt);
    if (s6d_session_setup(&s, &plan, err, sizeof err)) return finish(&s, &rt, err[0] ? err : s.end_reason);
    measure_floor(&s, &rt);
    if (s6d_connect(&s, err, sizeof err)) {
        s6d_finish(&s);
        return finish(&s, &rt, err);
    }
    if (s.running) s6d_run(&s);
    else if (s6d_stop_signal) s6d_set_end(&s, "interrupted", s6d_stop_signal == SIGTERM ? "SIGTERM" : "SIGINT (Ctrl-C) before the run started");
    s6d_finish(&s);
    return finish(&s, &rt, NULL);
}
