/* The PID FMU's native model: the C PID (controller/c/s6d_pid.h) behind the native hooks
 * (s6d_native.h), with the Python adapter's variables (PID_vars.h;
 * fmus/adapters/controllers.py::PID).
 *
 * Spec docs/model.md §5 (PID baseline); docs/interfaces.md §1 (the step must equal sample_time at
 * every step). The gains are chosen as the adapter chooses them (s6d_pid.h): k_i_1 …
 * k_i_6 when set, else the tuning rule's; the margins rule's gains come from the build
 * (s6d_pid_config.h), and a combination it did not generate is refused at initialisation
 * with the command that generates it. The state records are the Python PID's snapshot
 * ("u", "e").
 */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "PID_vars.h"
#include "s6d_format.h"
#include "s6d_native.h"
#include "s6d_pid.h"

static size_t pidfmu_size(void)
{
    return sizeof(s6d_pid);
}

static int pidfmu_build(void *alg, const s6d_table *t, double start_time, s6d_error *err)
{
    const double *v = t->num;
    s6d_pid_params p;
    (void)start_time;
    s6d_pid_default_params(&p); /* k_p: PIDSettings' default (no FMU parameter) */
    p.sample_time = v[S6D_VR_sample_time];
    p.tuning = (int)v[S6D_VR_tuning];
    p.loop_delay_samples = (long)v[S6D_VR_loop_delay_samples];
    for (int i = 0; i < 6; ++i) {
        p.k_i[i] = v[S6D_VR_k_i_1 + i];
    }
    p.parameter_overrides = t->str[S6D_VR_parameter_overrides];
    if (s6d_pid_init(alg, &p, err) != S6D_OK) {
        s6d_error_prefix(err, "PID: ");
        return S6D_ERROR;
    }
    return S6D_OK;
}

/* V = u(k−1) after step k (V_bias before the first: the controller's initial output). */
static void pidfmu_publish(void *alg, s6d_table *t, long long steps)
{
    (void)steps;
    memcpy(&t->num[S6D_VR_V_1], ((const s6d_pid *)alg)->u, 6 * sizeof(double));
}

static int pidfmu_step(void *alg, s6d_table *t, double time, double h, long long steps, s6d_error *err)
{
    double V[6];
    (void)time, (void)steps;
    if (s6d_pid_check_step(alg, h, err) != S6D_OK ||
        s6d_pid_step(alg, &t->num[S6D_VR_x_ref], &t->num[S6D_VR_x_meas], V, err) != S6D_OK) {
        s6d_error_prefix(err, "PID: ");
        return S6D_ERROR;
    }
    return S6D_OK;
}

/* The Python PID's snapshot names: "u" (u(k−1)) and "e" (e(k−1)). */
static size_t pidfmu_fields(void *alg, s6d_field *out, size_t cap)
{
    s6d_field f[S6D_PID_NFIELDS];
    size_t n = s6d_pid_fields(alg, f);
    f[1].name = "e";
    for (size_t i = 0; i < n && i < cap; ++i) {
        out[i] = f[i];
    }
    return n;
}

static int pidfmu_check_state(void *alg, s6d_error *err)
{
    const s6d_pid *pid = alg;
    for (int i = 0; i < 6; ++i) {
        if (!isfinite(pid->u[i]) || !isfinite(pid->e_prev[i])) {
            snprintf(err->msg, sizeof err->msg, "PID state: u and e must be finite (leg %d)", i + 1);
            return S6D_ERROR;
        }
    }
    for (int i = 0; i < 6; ++i) { /* state_records.MODEL_RULES["PID"]: u inside u_min … u_max */
        const double lo = pid->u_min[i], hi = pid->u_max[i], tol = 1e-9 * (hi - lo < 1.0 ? 1.0 : hi - lo);
        if (pid->u[i] < lo - tol || pid->u[i] > hi + tol) {
            char v[S6D_FORMAT_MAX], a[S6D_FORMAT_MAX], b[S6D_FORMAT_MAX];
            s6d_format_repr(pid->u[i], v);
            s6d_format_repr(lo, a);
            s6d_format_repr(hi, b);
            snprintf(err->msg, sizeof err->msg, "PID state: u[%d] = %s lies outside %s \xe2\x80\xa6 %s", i, v, a, b);
            return S6D_ERROR;
        }
    }
    return S6D_OK;
}

S6D_MODEL_CLASS s6d_native_class S6D_NATIVE_MODEL = {
    S6D_VARS, S6D_NVARS, pidfmu_size, pidfmu_build, NULL, pidfmu_publish, pidfmu_step, pidfmu_fields,
    pidfmu_check_state, NULL,
};

typedef char pidfmu_refs_are_contiguous[(S6D_VR_z_ref - S6D_VR_x_ref + 1 == 6) ? 1 : -1];
typedef char pidfmu_meas_are_contiguous[(S6D_VR_z_meas - S6D_VR_x_meas + 1 == 6) ? 1 : -1];
typedef char pidfmu_volts_are_contiguous[(S6D_VR_V_6 - S6D_VR_V_1 + 1 == 6) ? 1 : -1];
typedef char pidfmu_gains_are_contiguous[(S6D_VR_k_i_6 - S6D_VR_k_i_1 + 1 == 6) ? 1 : -1];
