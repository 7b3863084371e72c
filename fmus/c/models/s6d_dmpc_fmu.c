/* The DMPC FMU's native model: the C DMPC (controller/c/s6d_dmpc.h, OSQP's generated C
 * behind it) behind the native hooks (s6d_native.h), with the Python adapter's variables
 * (DMPC_vars.h; fmus/adapters/controllers.py::DMPC).
 *
 * Spec docs/model.md §5; docs/interfaces.md §1 (the step must equal sample_time at every step),
 * §2 (preview), §5 (solver_status, qp_iterations, bound_active).
 *
 * r_w, u_min, u_max, du_max_in, du_max_out, preview_samples (up to the generated
 * S6D_DMPC_L_MAX) and the learning's learning_period, learning_gain and
 * learning_q_halfwidth (docs/tracking.md §3) are run-time parameters. Np, Nc,
 * loop_delay_samples, sample_time and
 * the design model (parameter_overrides) are fixed when the FMU is generated
 * (s6d_dmpc_config.h, s6d_dmpc_fmu_config.h): another value is refused at initialisation
 * with the command that generates an FMU for it. Otherwise the checks and messages are
 * the Python adapter's and DMPCSettings', in their order.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "DMPC_vars.h"
#include "s6d_dmpc.h"
#include "s6d_dmpc_fmu_config.h"
#include "s6d_format.h"
#include "s6d_native.h"

#define DMPCFMU_STEP_TOLERANCE 1e-9 /* |h − sample_time| / sample_time (docs/interfaces.md §1) */

static int dmpcfmu_fail(s6d_error *err, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err->msg, sizeof err->msg, fmt, ap);
    va_end(ap);
    return S6D_ERROR;
}

static size_t dmpcfmu_size(void)
{
    return s6d_dmpc_size();
}

/* Appends "text" to buf (of n bytes, NUL-terminated), truncating. */
static void dmpcfmu_append(char *buf, size_t n, const char *text)
{
    size_t used = strlen(buf);
    if (used + 1 < n) {
        snprintf(buf + used, n - used, "%s", text);
    }
}

/* One fixed parameter: a mismatch is added to `what` ("Np = 30 is fixed at 40") and to
 * `set` (" Np=30"); `unit` follows a Real's values (an Integer has none). */
static void dmpcfmu_fixed(const char *name, double value, double fixed, const char *unit, char *what, char *set,
                          size_t n)
{
    char a[S6D_FORMAT_MAX], b[S6D_FORMAT_MAX], item[2 * S6D_FORMAT_MAX + 64];
    if (value == fixed) {
        return;
    }
    if (unit == NULL) {
        snprintf(a, sizeof a, "%.0f", value);
        snprintf(b, sizeof b, "%.0f", fixed);
        unit = "";
    } else {
        s6d_format_repr(value, a);
        s6d_format_repr(fixed, b);
    }
    snprintf(item, sizeof item, "%s%s = %s%s is fixed at %s%s", what[0] ? ", " : "", name, a, unit, b, unit);
    dmpcfmu_append(what, n, item);
    snprintf(item, sizeof item, " %s=%s", name, a);
    dmpcfmu_append(set, n, item);
}

/* What the generation fixed, and the largest preview: each value another than the
 * generated one named, with the --set that generates an FMU for all of them. */
static int dmpcfmu_check_generation(const s6d_table *t, s6d_error *err)
{
    char what[256] = "", set[256] = "", item[S6D_FORMAT_MAX + 96];
    const char *text = t->str[S6D_VR_parameter_overrides];
    const double *v = t->num;
    dmpcfmu_fixed("Np", v[S6D_VR_Np], S6D_DMPC_NP, NULL, what, set, sizeof what);
    dmpcfmu_fixed("Nc", v[S6D_VR_Nc], S6D_DMPC_NC, NULL, what, set, sizeof what);
    dmpcfmu_fixed("loop_delay_samples", v[S6D_VR_loop_delay_samples], S6D_DMPC_LOOP_DELAY_SAMPLES, NULL, what, set,
                  sizeof what);
    dmpcfmu_fixed("sample_time", v[S6D_VR_sample_time], S6D_DMPC_SAMPLE_TIME, " s", what, set, sizeof what);
    if (strcmp(text, S6D_DMPC_FMU_OVERRIDES) != 0) {
        snprintf(item, sizeof item, "%sparameter_overrides = '%.40s%s' is fixed at '%s'", what[0] ? ", " : "", text,
                 strlen(text) > 40 ? "..." : "", S6D_DMPC_FMU_OVERRIDES);
        dmpcfmu_append(what, sizeof what, item);
        dmpcfmu_append(set, sizeof set, " parameter_overrides='");
        dmpcfmu_append(set, sizeof set, text);
        dmpcfmu_append(set, sizeof set, "'");
    }
    if (v[S6D_VR_preview_samples] > S6D_DMPC_L_MAX && v[S6D_VR_preview_samples] <= v[S6D_VR_Np]) {
        snprintf(item, sizeof item, "%spreview_samples = %.0f exceeds the largest preview %d",
                 what[0] ? ", " : "", v[S6D_VR_preview_samples], S6D_DMPC_L_MAX);
        dmpcfmu_append(what, sizeof what, item);
        snprintf(item, sizeof item, " preview_samples_max=%.0f", v[S6D_VR_preview_samples]);
        dmpcfmu_append(set, sizeof set, item);
    }
    if (what[0]) {
        return dmpcfmu_fail(err, "%s in this native FMU; generate one with: %s%s", what, S6D_DMPC_FMU_SET_COMMAND,
                            set);
    }
    return S6D_OK;
}

/* DMPCSettings' checks of the learning settings (docs/tracking.md §3), in its order. */
static int dmpcfmu_check_learning(const s6d_table *t, s6d_error *err)
{
    const double *v = t->num;
    const double n = v[S6D_VR_learning_period], m = v[S6D_VR_learning_q_halfwidth], g = v[S6D_VR_learning_gain];
    const double need = v[S6D_VR_preview_samples] + m;
    char a[S6D_FORMAT_MAX];
    if (m > S6D_DMPC_LEARN_M_MAX) {
        return dmpcfmu_fail(err, "setting 'learning_q_halfwidth' must lie in 0 … %d, got %.0f", S6D_DMPC_LEARN_M_MAX,
                            m);
    }
    s6d_format_repr(g, a);
    if (!(g > 0)) {
        return dmpcfmu_fail(err, "setting 'learning_gain' must be > 0, got %s", a);
    }
    if (!(g < 2)) {
        return dmpcfmu_fail(err, "setting 'learning_gain' must lie in (0, 2), got %s", a);
    }
    if (n != 0 && n <= need) {
        return dmpcfmu_fail(err, "setting 'learning_period' = %.0f must be 0 (off) or exceed preview_samples + "
                            "learning_q_halfwidth = %.0f", n, need);
    }
    return S6D_OK;
}

/* DMPCSettings' checks of the run-time values, in its order and with its messages. */
static int dmpcfmu_check_settings(const s6d_table *t, s6d_error *err)
{
    const double *v = t->num;
    const double du[2] = {v[S6D_VR_du_max_in], v[S6D_VR_du_max_out]};
    char a[S6D_FORMAT_MAX];
    if (!(v[S6D_VR_r_w] > 0)) {
        s6d_format_repr(v[S6D_VR_r_w], a);
        return dmpcfmu_fail(err, "setting 'r_w' must be > 0, got %s", a);
    }
    for (int i = 0; i < 2; ++i) {
        if (!(du[i] > 0)) {
            s6d_format_repr(du[i], a);
            return dmpcfmu_fail(err, "setting 'du_max' must be > 0, got %s", a);
        }
    }
    if (!(v[S6D_VR_u_min] <= S6D_DMPC_V_BIAS && S6D_DMPC_V_BIAS <= v[S6D_VR_u_max])) {
        s6d_format_repr(S6D_DMPC_V_BIAS, a);
        return dmpcfmu_fail(err, "setting 'V_bias' = %s lies outside u_min..u_max", a);
    }
    if (v[S6D_VR_preview_samples] > v[S6D_VR_Np]) {
        return dmpcfmu_fail(err, "setting 'preview_samples' = %.0f must not exceed Np = %.0f",
                            v[S6D_VR_preview_samples], v[S6D_VR_Np]);
    }
    return dmpcfmu_check_learning(t, err);
}

static int dmpcfmu_check(const s6d_table *t, s6d_error *err)
{
    const double *v = t->num;
    char a[S6D_FORMAT_MAX], b[S6D_FORMAT_MAX];
    if (!(v[S6D_VR_u_min] < v[S6D_VR_u_max])) { /* the adapter's own check comes first */
        s6d_format_repr(v[S6D_VR_u_min], a);
        s6d_format_repr(v[S6D_VR_u_max], b);
        return dmpcfmu_fail(err, "u_min = %s must be below u_max = %s", a, b);
    }
    if (dmpcfmu_check_generation(t, err) != S6D_OK) {
        return S6D_ERROR;
    }
    return dmpcfmu_check_settings(t, err);
}

static int dmpcfmu_build(void *alg, const s6d_table *t, double start_time, s6d_error *err)
{
    const double *v = t->num;
    s6d_dmpc_config cfg;
    (void)start_time;
    if (dmpcfmu_check(t, err) != S6D_OK) {
        s6d_error_prefix(err, "DMPC: ");
        return S6D_ERROR;
    }
    s6d_dmpc_default_config(&cfg);
    cfg.r_w = v[S6D_VR_r_w];
    for (int i = 0; i < 6; ++i) {
        cfg.u_min[i] = v[S6D_VR_u_min];
        cfg.u_max[i] = v[S6D_VR_u_max];
        cfg.du_max[i] = i < 3 ? v[S6D_VR_du_max_in] : v[S6D_VR_du_max_out];
    }
    cfg.preview_samples = (int)v[S6D_VR_preview_samples];
    cfg.force_qp = 0;
    cfg.max_iter = (int)v[S6D_VR_qp_max_iter];
    cfg.learning_period = (int)v[S6D_VR_learning_period];
    cfg.learning_gain = v[S6D_VR_learning_gain];
    cfg.learning_q_halfwidth = (int)v[S6D_VR_learning_q_halfwidth];
    if (s6d_dmpc_init(alg, &cfg, err) != S6D_OK) {
        s6d_error_prefix(err, "DMPC: ");
        return S6D_ERROR;
    }
    return S6D_OK;
}

/* V = u(k) (V_bias before the first step: the controller's initial output), and the
 * last step's status. */
static void dmpcfmu_publish(void *alg, s6d_table *t, long long steps)
{
    const s6d_dmpc *d = alg;
    int status, iterations, bound;
    (void)steps;
    memcpy(&t->num[S6D_VR_V_1], d->u_prev, 6 * sizeof(double));
    s6d_dmpc_status(d, &status, &iterations, &bound);
    t->num[S6D_VR_solver_status] = status;
    t->num[S6D_VR_qp_iterations] = iterations;
    t->num[S6D_VR_bound_active] = bound != 0;
}

static int dmpcfmu_step(void *alg, s6d_table *t, double time, double h, long long steps, s6d_error *err)
{
    const double ts = t->num[S6D_VR_sample_time];
    char a[S6D_FORMAT_MAX], b[S6D_FORMAT_MAX];
    double V[6];
    (void)time, (void)steps;
    if (!(fabs(h - ts) <= DMPCFMU_STEP_TOLERANCE * ts)) {
        s6d_format_repr(h, a);
        s6d_format_repr(ts, b);
        dmpcfmu_fail(err, "communication step %s s differs from sample_time = %s s; set sample_time to the step to "
                     "run at another rate", a, b);
        s6d_error_prefix(err, "DMPC: ");
        return S6D_ERROR;
    }
    if (s6d_dmpc_step(alg, &t->num[S6D_VR_x_ref], &t->num[S6D_VR_x_meas], V, err) != S6D_OK) {
        s6d_error_prefix(err, "DMPC: ");
        return S6D_ERROR;
    }
    return S6D_OK;
}

static size_t dmpcfmu_fields(void *alg, s6d_field *out, size_t cap)
{
    return s6d_dmpc_fields(alg, out, cap);
}

static int dmpcfmu_check_state(void *alg, s6d_error *err)
{
    return s6d_dmpc_check_state(alg, err);
}

S6D_MODEL_CLASS s6d_native_class S6D_NATIVE_MODEL = {
    S6D_VARS, S6D_NVARS, dmpcfmu_size, dmpcfmu_build, NULL, dmpcfmu_publish, dmpcfmu_step, dmpcfmu_fields,
    dmpcfmu_check_state, NULL,
};

/* The inputs and outputs are contiguous blocks in pose / leg order. */
typedef char dmpcfmu_refs_are_contiguous[(S6D_VR_z_ref - S6D_VR_x_ref + 1 == 6) ? 1 : -1];
typedef char dmpcfmu_meas_are_contiguous[(S6D_VR_z_meas - S6D_VR_x_meas + 1 == 6) ? 1 : -1];
typedef char dmpcfmu_volts_are_contiguous[(S6D_VR_V_6 - S6D_VR_V_1 + 1 == 6) ? 1 : -1];
