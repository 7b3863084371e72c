/* Reading the plan file (see s6d_plan.h). Every line is checked; an unknown key is an error. */
#include "s6d_plan.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int unhex(const char *hex, char *out, size_t n) {
    size_t len = strlen(hex);
    if (len % 2 || len / 2 >= n) return -1;
    for (size_t i = 0; i < len / 2; i++) {
        unsigned v;
        if (sscanf(hex + 2 * i, "%2x", &v) != 1) return -1;
        out[i] = (char)v;
    }
    out[len / 2] = 0;
    return 0;
}

static int text(char **save, char *out, size_t n) {
    char *tok = strtok_r(NULL, " \n", save);
    if (!tok) return -1;
    if (tok[0] == '-' && tok[1] == 0) { /* the empty text */
        out[0] = 0;
        return 0;
    }
    return unhex(tok, out, n);
}

static int num(char **save, double *x) {
    char *tok = strtok_r(NULL, " \n", save), *end;
    if (!tok) return -1;
    *x = strtod(tok, &end);
    return *end ? -1 : 0;
}

static int inum(char **save, int64_t *x) {
    double d;
    if (num(save, &d)) return -1;
    *x = (int64_t)d;
    return (double)*x == d ? 0 : -1;
}

static int io_line(const char *key, char **save, s6d_io *io) {
    int64_t n, v;
    double d;
    if (inum(save, &n) || n < 0 || n > S6D_MAX_SIG) return -1;
    if (!strcmp(key, "vrs")) {
        io->nvr = (int)n;
        for (int i = 0; i < n; i++) {
            if (inum(save, &v) || v < 0) return -1;
            io->vr[i] = (unsigned)v;
        }
    } else if (!strcmp(key, "init")) {
        io->nvalues = (int)n;
        for (int i = 0; i < n; i++) {
            if (num(save, &d)) return -1;
            io->init[i] = d;
        }
    } else if (!strcmp(key, "index")) {
        io->nsig = (int)n;
        for (int i = 0; i < n; i++) {
            if (inum(save, &v) || v < 0 || v >= io->nvalues) return -1;
            io->index[i] = (int)v;
        }
    } else if (!strcmp(key, "names")) {
        if (n != io->nsig) return -1;
        for (int i = 0; i < n; i++)
            if (text(save, io->name[i], sizeof io->name[i])) return -1;
    } else {
        return -1;
    }
    return 0;
}

static int line(s6d_plan *p, char *buf) {
    char *save = NULL, *key = strtok_r(buf, " \n", &save);
    int64_t i;
    double d;
    if (!key) return 0;
#define I(k, f)                                                                                                    \
    if (!strcmp(key, k)) return inum(&save, &i) ? -1 : ((f) = i, 0)
#define D(k, f)                                                                                                    \
    if (!strcmp(key, k)) return num(&save, &d) ? -1 : ((f) = d, 0)
#define T(k, f)                                                                                                    \
    if (!strcmp(key, k)) return text(&save, f, sizeof f)
    I("fmi_version", p->fmi_version);
    T("binary", p->binary);
    T("model_identifier", p->model_identifier);
    T("token", p->token);
    T("resources", p->resources);
    I("controller", p->controller);
    I("step_ns", p->step_ns);
    I("n_steps", p->n_steps);
    I("stop_defined", p->stop_defined);
    D("stop_s", p->stop_s);
    D("step_s", p->step_s);
    I("watchdog_periods", p->watchdog_periods);
    I("hold_periods", p->hold_periods);
    I("follower", p->follower);
    D("connect_timeout_s", p->connect_timeout_s);
    I("start_after", p->start_after);
    T("bind_host", p->bind_host);
    I("bind_port", p->bind_port);
    T("peer_host", p->peer_host);
    I("peer_port", p->peer_port);
    T("reference", p->reference);
    D("drop", p->drop);
    D("duplicate", p->duplicate);
    D("reorder", p->reorder);
    D("spike_rate", p->spike_rate);
    I("spike_periods", p->spike_periods);
    I("seed", p->seed);
    I("spin_ns", p->spin_ns);
    I("cpu", p->cpu);
    I("mlock", p->mlock);
    I("fifo_priority", p->fifo_priority);
    D("floor_s", p->floor_s);
    I("warm_up", p->warm_up);
    I("window", p->window);
    I("resync_after", p->resync_after);
    T("out_json", p->out_json);
    T("out_rows", p->out_rows);
    T("out_floor", p->out_floor);
    I("transport", p->transport);
    T("dcp_uuid", p->dcp_uuid);
    I("exit_on_deregister", p->exit_on_deregister);
#undef I
#undef D
#undef T
    if (!strcmp(key, "param")) {
        s6d_param *q = &p->params[p->nparams];
        char *type = strtok_r(NULL, " \n", &save);
        if (p->nparams >= S6D_MAX_PARAMS || !type || !strchr("ribs", type[0]) || inum(&save, &i) || i < 0) return -1;
        q->type = type[0];
        q->vr = (unsigned)i;
        if (text(&save, q->text, sizeof q->text)) return -1;
        p->nparams++;
        return 0;
    }
    if (!strcmp(key, "ramp")) {
        int n = p->nramp;
        if (n >= S6D_MAX_SIG || inum(&save, &i) || num(&save, &p->ramp_bias[n]) || num(&save, &p->ramp_du[n]))
            return -1;
        p->ramp_slot[n] = (int)i;
        p->nramp++;
        return 0;
    }
    if (!strncmp(key, "recv_", 5)) return io_line(key + 5, &save, &p->recv);
    if (!strncmp(key, "send_", 5)) return io_line(key + 5, &save, &p->send);
    if (!strncmp(key, "ref_", 4)) return io_line(key + 4, &save, &p->ref);
    return -1;
}

int s6d_plan_read(const char *path, s6d_plan *p, char *err, size_t err_len) {
    static char buf[1 << 16];
    memset(p, 0, sizeof *p);
    p->n_steps = -1;
    p->cpu = -1;
    p->window = 10000;
    p->resync_after = 10;
    FILE *f = fopen(path, "r");
    if (!f) {
        snprintf(err, err_len, "cannot open the plan %s", path);
        return -1;
    }
    int n = 0, bad = 0;
    while (!bad && fgets(buf, sizeof buf, f)) {
        n++;
        char copy[80];
        snprintf(copy, sizeof copy, "%.79s", buf);
        copy[strcspn(copy, "\n")] = 0;
        if (line(p, buf)) {
            snprintf(err, err_len, "plan %s line %d (%s): not a valid entry", path, n, copy);
            bad = 1;
        }
    }
    fclose(f);
    if (!bad && (p->step_ns < 1000 || p->send.nsig < 1 || (p->recv.nsig < 1 && !p->transport) || p->window < 1 || p->resync_after < 2)) {
        snprintf(err, err_len, "plan %s: step, signals or sequence window missing", path);
        bad = 1;
    }
    return bad ? -1 : 0;
}
