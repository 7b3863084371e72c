/* Leg-space PI(D) baseline (docs/model.md §5, "PID baseline"); see s6d_pid.h. */
#include "s6d_pid.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "s6d_format.h"
#include "s6d_pid_config.h"

static const char *const PID_AXES[6] = {"x", "y", "alpha", "theta_x", "theta_y", "z"};

static int pid_fail(s6d_error *err, const char *fmt, ...)
{
    va_list ap;
    if (err != NULL) {
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return S6D_ERROR;
}

S6D_API void s6d_pid_default_params(s6d_pid_params *p)
{
    p->sample_time = S6D_PID_NOMINAL_SAMPLE_TIME;
    p->tuning = S6D_PID_TUNING_MARGINS;
    p->loop_delay_samples = 0;
    memcpy(p->k_i, S6D_PID_MARGINS[0].k_i, sizeof p->k_i);
    memcpy(p->k_p, S6D_PID_DEFAULT_K_P, sizeof p->k_p);
    p->parameter_overrides = "";
}

/* The settings checks of controller/settings.py::PIDSettings that the FMU can reach. */
static int pid_check_params(const s6d_pid_params *p, s6d_error *err)
{
    char v[S6D_FORMAT_MAX];
    int i;
    if (!(p->sample_time > 0.0) || !isfinite(p->sample_time)) {
        s6d_format_repr(p->sample_time, v);
        return pid_fail(err, "sample_time = %s s must be a finite number > 0", v);
    }
    if (p->tuning != S6D_PID_TUNING_MARGINS && p->tuning != S6D_PID_TUNING_PAPER) {
        return pid_fail(err, "tuning = %d must be 1 (margins) or 2 (paper)", p->tuning);
    }
    if (p->loop_delay_samples < 0) {
        return pid_fail(err, "loop_delay_samples = %ld must be an integer >= 0", p->loop_delay_samples);
    }
    for (i = 0; i < 6; ++i) {
        if (!(p->k_i[i] >= 0.0) || !isfinite(p->k_i[i])) {
            s6d_format_repr(p->k_i[i], v);
            return pid_fail(err, "k_i_%d = %s V/(m.s) must be a finite number >= 0", i + 1, v);
        }
        if (!(p->k_p[i] >= 0.0) || !isfinite(p->k_p[i])) {
            s6d_format_repr(p->k_p[i], v);
            return pid_fail(err, "k_p[%d] = %s V/m must be a finite number >= 0", i, v);
        }
    }
    return S6D_OK;
}

/* Index of the generated design for this overrides text, or -1. */
static long pid_find_design(const char *overrides)
{
    long d;
    const char *text = overrides != NULL ? overrides : "";
    for (d = 0; d < S6D_PID_N_DESIGNS; ++d) {
        if (strcmp(S6D_PID_DESIGNS[d].parameter_overrides, text) == 0) {
            return d;
        }
    }
    return -1;
}

static const double *pid_margins_gains(size_t design, double ts, long delay)
{
    size_t i;
    for (i = 0; i < S6D_PID_N_MARGINS; ++i) {
        const s6d_pid_margins_gains *g = &S6D_PID_MARGINS[i];
        if (g->design == design && g->sample_time == ts && g->loop_delay_samples == delay) {
            return g->k_i;
        }
    }
    return NULL;
}

/* The refusal of a margins combination the build did not compute: what there is, and how to get it. */
static int pid_missing_gains(const s6d_pid_params *p, size_t design, s6d_error *err)
{
    char have[160] = "none", ts[S6D_FORMAT_MAX], set[200];
    size_t i, n = 0, m;
    for (i = 0; i < S6D_PID_N_MARGINS && n + 24 < sizeof have; ++i) {
        const s6d_pid_margins_gains *g = &S6D_PID_MARGINS[i];
        if (g->design == design && g->sample_time == p->sample_time) {
            n += (size_t)snprintf(have + n, sizeof have - n, "%s%ld", n ? ", " : "", g->loop_delay_samples);
        }
    }
    s6d_format_repr(p->sample_time, ts);
    m = (size_t)snprintf(set, sizeof set, " loop_delay_samples=%ld", p->loop_delay_samples);
    if (p->sample_time != S6D_PID_NOMINAL_SAMPLE_TIME) {
        m += (size_t)snprintf(set + m, sizeof set - m, " sample_time=%s", ts);
    }
    if (design != 0) {
        snprintf(set + m, sizeof set - m, " parameter_overrides='%s'", S6D_PID_DESIGNS[design].parameter_overrides);
    }
    return pid_fail(err,
                    "tuning = 1 (margins): no generated gains for loop_delay_samples = %ld at sample_time = %s s "
                    "(generated delays there: %s); generate them with %s%s",
                    p->loop_delay_samples, ts, have, S6D_PID_REBUILD_COMMAND, set);
}

/* The gains as fmus/adapters/controllers.py::PID._build chooses them. */
static int pid_pick_gains(const s6d_pid_params *p, size_t design, double k_i[6], s6d_error *err)
{
    const double *rule = S6D_PID_MARGINS[0].k_i, *g;
    int i, explicit_gains = 0;
    for (i = 0; i < 6; ++i) {
        explicit_gains |= p->k_i[i] != rule[i]; /* user-set gains win over the tuning rule */
    }
    if (explicit_gains || (p->tuning == S6D_PID_TUNING_MARGINS && p->loop_delay_samples == 0 &&
                           p->sample_time == S6D_PID_NOMINAL_SAMPLE_TIME && design == 0)) {
        g = p->k_i;
    } else if (p->tuning == S6D_PID_TUNING_PAPER) {
        g = S6D_PID_DESIGNS[design].k_i_paper;
    } else {
        g = pid_margins_gains(design, p->sample_time, p->loop_delay_samples);
        if (g == NULL) {
            return pid_missing_gains(p, design, err);
        }
    }
    memcpy(k_i, g, 6 * sizeof *k_i);
    return S6D_OK;
}

S6D_API int s6d_pid_init(s6d_pid *pid, const s6d_pid_params *p, s6d_error *err)
{
    const s6d_pid_design *d;
    long design;
    int i;
    if (pid_check_params(p, err) != S6D_OK) {
        return S6D_ERROR;
    }
    design = pid_find_design(p->parameter_overrides);
    if (design < 0) {
        return pid_fail(err,
                        "parameter_overrides = '%s': no design generated for this text; generate it with "
                        "%s parameter_overrides='%s'",
                        p->parameter_overrides, S6D_PID_REBUILD_COMMAND, p->parameter_overrides);
    }
    if (pid_pick_gains(p, (size_t)design, pid->k_i, err) != S6D_OK) {
        return S6D_ERROR;
    }
    d = &S6D_PID_DESIGNS[design];
    memcpy(pid->T, d->T, sizeof pid->T);
    memcpy(pid->u_min, d->u_min, sizeof pid->u_min);
    memcpy(pid->u_max, d->u_max, sizeof pid->u_max);
    memcpy(pid->k_p, p->k_p, sizeof pid->k_p);
    pid->V_bias = d->V_bias;
    pid->sample_time = p->sample_time;
    pid->use_p = 0;
    for (i = 0; i < 6; ++i) {
        pid->kiTs[i] = pid->k_i[i] * p->sample_time;
        pid->use_p |= pid->k_p[i] != 0.0;
    }
    s6d_pid_reset(pid);
    return S6D_OK;
}

S6D_API void s6d_pid_reset(s6d_pid *pid)
{
    int i;
    for (i = 0; i < 6; ++i) {
        pid->u[i] = pid->V_bias;
        pid->e_prev[i] = 0.0;
    }
}

S6D_API int s6d_pid_check_step(const s6d_pid *pid, double h, s6d_error *err)
{
    char a[S6D_FORMAT_MAX], b[S6D_FORMAT_MAX];
    if (!(fabs(h - pid->sample_time) <= S6D_PID_STEP_TOLERANCE * pid->sample_time)) {
        s6d_format_repr(h, a);
        s6d_format_repr(pid->sample_time, b);
        return pid_fail(err,
                        "communication step %s s differs from sample_time = %s s; set sample_time to the step to "
                        "run at another rate",
                        a, b);
    }
    return S6D_OK;
}

static int pid_check_pose(const char *name, const double v[6], s6d_error *err)
{
    char s[S6D_FORMAT_MAX];
    int i;
    for (i = 0; i < 6; ++i) {
        if (!isfinite(v[i])) {
            s6d_format_repr(v[i], s);
            return pid_fail(err, "PID step: %s[%d] (%s) = %s is not a finite number", name, i, PID_AXES[i], s);
        }
    }
    return S6D_OK;
}

S6D_API int s6d_pid_step(s6d_pid *pid, const double r[6], const double q[6], double u[6], s6d_error *err)
{
    double d[6], e, v;
    int i, j;
    if (pid_check_pose("reference_pose", r, err) != S6D_OK || pid_check_pose("measured_pose", q, err) != S6D_OK) {
        return S6D_ERROR;
    }
    for (j = 0; j < 6; ++j) {
        d[j] = r[j] - q[j];
    }
    for (i = 0; i < 6; ++i) {
        e = pid->T[6 * i] * d[0];
        for (j = 1; j < 6; ++j) {
            e += pid->T[6 * i + j] * d[j];
        }
        v = pid->u[i] + pid->kiTs[i] * e;
        if (pid->use_p) {
            v += pid->k_p[i] * (e - pid->e_prev[i]);
        }
        pid->e_prev[i] = e;
        v = v < pid->u_min[i] ? pid->u_min[i] : v;
        pid->u[i] = v > pid->u_max[i] ? pid->u_max[i] : v;
        u[i] = pid->u[i];
    }
    return S6D_OK;
}

S6D_API size_t s6d_pid_fields(s6d_pid *pid, s6d_field *out)
{
    out[0].name = "u";
    out[0].type = S6D_F64;
    out[0].count = 6;
    out[0].data = pid->u;
    out[1].name = "e_prev";
    out[1].type = S6D_F64;
    out[1].count = 6;
    out[1].data = pid->e_prev;
    return S6D_PID_NFIELDS;
}
