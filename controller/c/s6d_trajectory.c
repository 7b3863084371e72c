/* The experiments E1-E10 (docs/model.md §6) and the Trajectory FMU's output rule
 * (docs/interfaces.md §2); see s6d_trajectory.h. Each scenario function is the scalar form of
 * its vectorised twin in controller/catalogue.py, operation for operation. */
#include "s6d_trajectory.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "s6d_format.h"
#include "s6d_trajectory_config.h"

typedef void (*traj_base_fn)(double t, double out[6]);

/* np.mod(a, b) (npy_divmod's remainder: the sign of b). */
static double traj_mod(double a, double b)
{
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0) != (m < 0)) {
            m += b;
        }
    } else {
        m = b < 0 ? -0.0 : 0.0;
    }
    return m;
}

/* np.clip(np.floor(x).astype(int64), 0, top), clamped before the conversion. */
static int traj_floor_clip(double x, int top)
{
    double f = floor(x);
    return f < 0.0 ? 0 : (f > (double)top ? top : (int)f);
}

/* E1: one step per axis (x, y, z) within its segment (_e1). */
static void traj_e1(double t, double out[6])
{
    int i;
    for (i = 0; i < S6D_TRAJ_E1_N; ++i) {
        out[S6D_TRAJ_E1_AXIS[i]] = (t >= S6D_TRAJ_E1_TIME[i] && t < S6D_TRAJ_E1_END[i]) ? S6D_TRAJ_E1_SIZE : 0.0;
    }
}

/* E2: DOF j = n // 2 at ±stroke/2, n = clip(floor(t / hold), 0, 11): two holds per DOF (_e2). */
static void traj_e2(double t, double out[6])
{
    int n = traj_floor_clip(t / S6D_TRAJ_E2_HOLD_S, 11), j = n / 2;
    out[j] = (n % 2 == 0 ? 0.5 : -0.5) * S6D_TRAJ_E2_STROKE[j];
}

/* E3: axis a = floor(t / seg) at level i · step[a] (_e3). */
static void traj_e3(double t, double out[6])
{
    double a = floor(t / S6D_TRAJ_E3_SEGMENT_S);
    int i;
    if (a >= 0.0 && a < 6.0) {
        i = traj_floor_clip((t - a * S6D_TRAJ_E3_SEGMENT_S) / S6D_TRAJ_E3_HOLD_S, S6D_TRAJ_E3_COUNT);
        out[(int)a] = (double)i * S6D_TRAJ_E3_STEP[(int)a];
    }
}

/* E4: Y sine (_sine). */
static void traj_e4(double t, double out[6])
{
    out[S6D_TRAJ_E4_AXIS] = S6D_TRAJ_E4_AMP * sin(S6D_TRAJ_SINE_OMEGA * t);
}

/* E5: XY circle (_circle). */
static void traj_e5(double t, double out[6])
{
    out[S6D_TRAJ_E5_FIRST] = S6D_TRAJ_CIRCLE_RADIUS * cos(S6D_TRAJ_CIRCLE_OMEGA * t);
    out[S6D_TRAJ_E5_SECOND] = S6D_TRAJ_CIRCLE_RADIUS * sin(S6D_TRAJ_CIRCLE_OMEGA * t);
}

/* E6: axis a = floor(t / L) sine from its segment's start (_e6). */
static void traj_e6(double t, double out[6])
{
    double a = floor(t / S6D_TRAJ_E6_AXIS_S);
    if (a >= 0.0 && a < 6.0) {
        out[(int)a] = S6D_TRAJ_E6_AMP[(int)a] * sin(S6D_TRAJ_SINE_OMEGA * (t - a * S6D_TRAJ_E6_AXIS_S));
    }
}

/* E7: YZ circle (_circle). */
static void traj_e7(double t, double out[6])
{
    out[S6D_TRAJ_E7_FIRST] = S6D_TRAJ_CIRCLE_RADIUS * cos(S6D_TRAJ_CIRCLE_OMEGA * t);
    out[S6D_TRAJ_E7_SECOND] = S6D_TRAJ_CIRCLE_RADIUS * sin(S6D_TRAJ_CIRCLE_OMEGA * t);
}

/* E8: eq (21) in XY (_e8). */
static void traj_e8(double t, double out[6])
{
    const double a = S6D_TRAJ_E8_SLOW_AMP, b = S6D_TRAJ_E8_FAST_AMP;
    const double w = S6D_TRAJ_E8_OMEGA, w8 = S6D_TRAJ_E8_OMEGA8;
    out[0] = a * sin(w * t - S6D_TRAJ_HALF_PI) + b * sin(w8 * t - S6D_TRAJ_HALF_PI);
    out[1] = a * sin(w * t) + b * sin(w8 * t);
}

/* E9: XZ pentagon at constant speed along its 5 edges, e = the edge, u along it (_e9). */
static void traj_e9(double t, double out[6])
{
    double s = traj_mod(t, S6D_TRAJ_E9_LAP_S) / S6D_TRAJ_E9_LAP_S * 5;
    double f = floor(s);
    int e = f < 4.0 ? (int)f : 4;
    double u = s - e;
    out[0] = S6D_TRAJ_E9_VX[e] + u * (S6D_TRAJ_E9_VX[e + 1] - S6D_TRAJ_E9_VX[e]);
    out[5] = S6D_TRAJ_E9_VZ[e] + u * (S6D_TRAJ_E9_VZ[e + 1] - S6D_TRAJ_E9_VZ[e]);
}

/* E10: helix, eq (22) (_e10). */
static void traj_e10(double t, double out[6])
{
    double tc = t < 0.0 ? 0.0 : (t > S6D_TRAJ_E10_DURATION_S ? S6D_TRAJ_E10_DURATION_S : t);
    out[0] = S6D_TRAJ_E10_RADIUS * sin(S6D_TRAJ_E10_OMEGA * t);
    out[1] = -S6D_TRAJ_E10_RADIUS * cos(S6D_TRAJ_E10_OMEGA * t);
    out[5] = S6D_TRAJ_E10_RISE_RATE * tc;
}

static const traj_base_fn TRAJ_SCENARIOS[S6D_TRAJ_MAX_SCENARIO + 1] = {
    NULL, traj_e1, traj_e2, traj_e3, traj_e4, traj_e5, traj_e6, traj_e7, traj_e8, traj_e9, traj_e10,
};

/* ------------------------------------------------------------------------------------ */

static int traj_fail(s6d_error *err, const char *fmt, ...)
{
    va_list ap;
    if (err != NULL) {
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return S6D_ERROR;
}

static int traj_finite(const char *name, double v, s6d_error *err)
{
    char s[S6D_FORMAT_MAX];
    if (!isfinite(v)) {
        s6d_format_repr(v, s);
        return traj_fail(err, "%s = %s is not a finite number", name, s);
    }
    return S6D_OK;
}

static int traj_check_params(const s6d_trajectory_params *p, s6d_error *err)
{
    static const char *const centre[6] = {"x_centre",       "y_centre",       "alpha_centre",
                                          "theta_x_centre", "theta_y_centre", "z_centre"};
    char s[S6D_FORMAT_MAX];
    int i;
    if (p->scenario < 0 || p->scenario > S6D_TRAJ_MAX_SCENARIO) {
        return traj_fail(err, "scenario = %d must be 0 (CSV) or an experiment 1 ... %d", p->scenario,
                         S6D_TRAJ_MAX_SCENARIO);
    }
    if (traj_finite("amplitude_scale", p->amplitude_scale, err) ||
        traj_finite("frequency_scale", p->frequency_scale, err)) {
        return S6D_ERROR;
    }
    if (!(p->frequency_scale > 0.0)) {
        s6d_format_repr(p->frequency_scale, s);
        return traj_fail(err, "frequency_scale must be > 0, got %s", s);
    }
    for (i = 0; i < 6; ++i) {
        if (traj_finite(centre[i], p->centre[i], err)) {
            return S6D_ERROR;
        }
    }
    if (p->lead_samples < 0) {
        return traj_fail(err, "lead_samples = %ld must be an integer >= 0", p->lead_samples);
    }
    if (!(p->sample_time > 0.0) || !isfinite(p->sample_time)) {
        s6d_format_repr(p->sample_time, s);
        return traj_fail(err, "sample_time = %s s must be a finite number > 0", s);
    }
    if (!(isfinite(p->ramp_in_s) && p->ramp_in_s >= 0.0)) {
        s6d_format_repr(p->ramp_in_s, s);
        return traj_fail(err, "ramp-in time must be a finite number >= 0 s, got %s", s);
    }
    if (p->scenario == 0 && (p->reference_csv == NULL || p->reference_csv[0] == '\0')) {
        return traj_fail(err, "scenario = 0 (CSV) needs reference_csv, which is empty");
    }
    return S6D_OK;
}

S6D_API void s6d_trajectory_default_params(s6d_trajectory_params *p)
{
    int i;
    p->scenario = 5;
    p->reference_csv = "";
    p->amplitude_scale = 1.0;
    p->frequency_scale = 1.0;
    for (i = 0; i < 6; ++i) {
        p->centre[i] = 0.0;
    }
    p->lead_samples = 0;
    p->sample_time = S6D_TRAJ_NOMINAL_SAMPLE_TIME;
    p->ramp_in_s = 0.0;
}

static void traj_configure(s6d_trajectory *tr, const s6d_trajectory_params *p);

S6D_API int s6d_trajectory_init(s6d_trajectory *tr, const s6d_trajectory_params *p, s6d_error *err)
{
    tr->csv.n = 0;
    tr->csv.times = tr->csv.poses = NULL;
    if (traj_check_params(p, err) != S6D_OK) {
        return S6D_ERROR;
    }
    if (p->scenario == 0 && s6d_csvref_load(&tr->csv, p->reference_csv, err) != S6D_OK) {
        return S6D_ERROR;
    }
    traj_configure(tr, p);
    return S6D_OK;
}

S6D_API int s6d_trajectory_init_table(s6d_trajectory *tr, const s6d_trajectory_params *p, s6d_csvref *table,
                                      s6d_error *err)
{
    tr->csv = *table;
    table->n = 0;
    table->times = table->poses = NULL;
    if (traj_check_params(p, err) != S6D_OK) {
        s6d_csvref_free(&tr->csv);
        return S6D_ERROR;
    }
    if (p->scenario != 0) {
        s6d_csvref_free(&tr->csv);
    }
    traj_configure(tr, p);
    return S6D_OK;
}

static void traj_configure(s6d_trajectory *tr, const s6d_trajectory_params *p)
{
    int i;
    tr->scenario = p->scenario;
    tr->amplitude_scale = p->amplitude_scale;
    tr->frequency_scale = p->frequency_scale;
    tr->identity = p->amplitude_scale == 1.0 && p->frequency_scale == 1.0;
    for (i = 0; i < 6; ++i) {
        tr->centre[i] = p->centre[i];
        tr->identity &= p->centre[i] == 0.0;
    }
    tr->lead_samples = p->lead_samples;
    tr->sample_time = p->sample_time;
    tr->ramp_in_s = p->ramp_in_s;
    s6d_trajectory_start(tr, 0.0);
}

S6D_API void s6d_trajectory_free(s6d_trajectory *tr)
{
    s6d_csvref_free(&tr->csv);
}

S6D_API void s6d_trajectory_start(s6d_trajectory *tr, double t0)
{
    tr->t0 = t0;
    tr->h = 0.0;
}

S6D_API int s6d_trajectory_first_step(s6d_trajectory *tr, double h, s6d_error *err)
{
    char a[S6D_FORMAT_MAX], b[S6D_FORMAT_MAX];
    if (!(h > 0.0) || !isfinite(h)) {
        s6d_format_repr(h, a);
        return traj_fail(err, "communication step %s s must be a finite number > 0", a);
    }
    if (tr->lead_samples > 0 && fabs(h - tr->sample_time) > S6D_TRAJ_STEP_TOLERANCE * tr->sample_time) {
        s6d_format_repr(h, a);
        s6d_format_repr(tr->sample_time, b);
        return traj_fail(err, "communication step %s s differs from sample_time = %s s with lead_samples > 0", a, b);
    }
    tr->h = h;
    return S6D_OK;
}

/* c + a · base(f · t) (references.transformed); the identity is base itself. */
S6D_API void s6d_trajectory_reference(const s6d_trajectory *tr, double t, double r[6])
{
    double base[6] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    double tb = tr->identity ? t : t * tr->frequency_scale;
    int i;
    if (tr->scenario == 0) {
        s6d_csvref_eval(&tr->csv, tb, base);
    } else {
        TRAJ_SCENARIOS[tr->scenario](tb, base);
    }
    for (i = 0; i < 6; ++i) {
        r[i] = tr->identity ? base[i] : tr->centre[i] + tr->amplitude_scale * base[i];
    }
    if (tr->ramp_in_s > 0.0) { /* references.ramp_in: p0 + s(t/S)(r − p0), p0 home, s the quintic smoothstep */
        double u = t / tr->ramp_in_s;
        double v = u < 0.0 ? 0.0 : (u > 1.0 ? 1.0 : u);
        double w = v * v * v * (10.0 + v * (-15.0 + 6.0 * v));
        for (i = 0; i < 6; ++i) {
            r[i] = 0.0 + w * (r[i] - 0.0);
        }
    }
}

static double traj_step(const s6d_trajectory *tr)
{
    return tr->h > 0.0 ? tr->h : tr->sample_time;
}

S6D_API void s6d_trajectory_at_step(const s6d_trajectory *tr, long long k, double r[6])
{
    s6d_trajectory_reference(tr, tr->t0 + (double)(k + tr->lead_samples) * traj_step(tr), r);
}

S6D_API void s6d_trajectory_output(const s6d_trajectory *tr, double t, double r[6])
{
    const double h = traj_step(tr);
    const double k = nearbyint((t - tr->t0) / h); /* Python's round(): half to even */
    if (fabs(t - (tr->t0 + k * h)) <= S6D_TRAJ_GRID_TOLERANCE * h && fabs(k) < 9.0e15) {
        s6d_trajectory_at_step(tr, (long long)k, r);
    } else {
        s6d_trajectory_reference(tr, t + (double)tr->lead_samples * h, r);
    }
}

S6D_API size_t s6d_trajectory_fields(s6d_trajectory *tr, s6d_field *out)
{
    out[0].name = "t0";
    out[0].type = S6D_F64;
    out[0].count = 1;
    out[0].data = &tr->t0;
    out[1].name = "h";
    out[1].type = S6D_F64;
    out[1].count = 1;
    out[1].data = &tr->h;
    if (tr->scenario != 0) {
        return 2;
    }
    out[2].name = "table_times";
    out[2].type = S6D_F64;
    out[2].count = tr->csv.n;
    out[2].data = tr->csv.times;
    out[3].name = "table_poses";
    out[3].type = S6D_F64;
    out[3].count = 6 * tr->csv.n;
    out[3].data = tr->csv.poses;
    return 4;
}
