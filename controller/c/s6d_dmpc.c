/* The DMPC of the stage: the C twin of controller.dmpc.DMPC (spec MODEL.md §5).
 *
 * At sample k (INTERFACES.md §1, §2):
 *   window  w = r(t_k) … r(t_k+L) (task space; the last L+1 references received, the
 *           missing older ones filled with the oldest held);
 *   observer ξ̂(k|k) = M_ξ ξ̂(k−1|k−1) + M_u (u(k−1) − V_b) + L_q q_meas(k)  (steady-state
 *           Kalman filter in filtered form, controller.observer);
 *   state   x(k) = [x̂_m(k|k) − x̂_m(k−1|k−1); C_m x̂_m(k|k)]  (eq 15);
 *   eq 20   ΔU = (ΦᵀΦ + r_w I)⁻¹ Φᵀ (R_s − F x(k)) = K_w w − K_x x(k), R_s row block i
 *           holding the leg reference sT r(k + min(i, L));
 *   eq 18   when ΔU keeps every cumulative u and every Δu of the horizon inside its
 *           bounds it is the constrained optimum (solver_status 0); otherwise OSQP
 *           (s6d_dmpc_osqp.c) solves P = 2(ΦᵀΦ + r_w I), q = −P ΔU, warm-started from
 *           the previous ΔU shifted by one move and the previous dual;
 *   u(k) = u(k−1) + Δu(k), the OSQP move clipped to its bounds (receding horizon).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "s6d_dmpc.h"
#include "s6d_dmpc_data.h"
#include "s6d_dmpc_osqp.h"
#include "s6d_linalg.h"

#define NDU S6D_DMPC_NDU
#define NX S6D_DMPC_NX
#define NXI S6D_DMPC_NXI
#define NM S6D_DMPC_NM
#define NY S6D_DMPC_NY

static int dmpc_fail(s6d_error *err, const char *fmt, ...) {
    if (err) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return S6D_ERROR;
}

size_t s6d_dmpc_size(void) { return sizeof(s6d_dmpc); }

void s6d_dmpc_default_config(s6d_dmpc_config *cfg) {
    static const double u_min[6] = S6D_DMPC_DEFAULT_U_MIN, u_max[6] = S6D_DMPC_DEFAULT_U_MAX;
    static const double du_max[6] = S6D_DMPC_DEFAULT_DU_MAX;
    cfg->r_w = S6D_DMPC_DEFAULT_R_W;
    memcpy(cfg->u_min, u_min, sizeof u_min);
    memcpy(cfg->u_max, u_max, sizeof u_max);
    memcpy(cfg->du_max, du_max, sizeof du_max);
    cfg->preview_samples = S6D_DMPC_DEFAULT_PREVIEW;
    cfg->force_qp = 0;
}

void s6d_dmpc_initial_output(double V[6]) {
    int i;
    for (i = 0; i < 6; i++) V[i] = S6D_DMPC_V_BIAS;
}

/* ------------------------------------------------------------------ initialisation */
static int dmpc_check_config(const s6d_dmpc_config *c, s6d_error *err) {
    int i;
    if (!(isfinite(c->r_w) && c->r_w > 0))
        return dmpc_fail(err, "s6d_dmpc_init: r_w must be a finite number > 0, got %.17g", c->r_w);
    for (i = 0; i < 6; i++) {
        if (!(isfinite(c->u_min[i]) && isfinite(c->u_max[i]) && c->u_min[i] < c->u_max[i]))
            return dmpc_fail(err, "s6d_dmpc_init: u_min[%d] = %.17g must lie below u_max[%d] = %.17g (finite)", i,
                             c->u_min[i], i, c->u_max[i]);
        if (!(c->u_min[i] <= S6D_DMPC_V_BIAS && S6D_DMPC_V_BIAS <= c->u_max[i]))
            return dmpc_fail(err, "s6d_dmpc_init: V_bias = %.17g lies outside u_min[%d] = %.17g … u_max[%d] = %.17g",
                             S6D_DMPC_V_BIAS, i, c->u_min[i], i, c->u_max[i]);
        if (!(isfinite(c->du_max[i]) && c->du_max[i] > 0))
            return dmpc_fail(err, "s6d_dmpc_init: du_max[%d] must be a finite number > 0, got %.17g", i, c->du_max[i]);
    }
    if (c->preview_samples < 0 || c->preview_samples > S6D_DMPC_L_MAX)
        return dmpc_fail(err, "s6d_dmpc_init: preview_samples must lie in 0 … %d (the generated L_max), got %d",
                         S6D_DMPC_L_MAX, c->preview_samples);
    if (c->force_qp != 0 && c->force_qp != 1)
        return dmpc_fail(err, "s6d_dmpc_init: force_qp must be 0 or 1, got %d", c->force_qp);
    return S6D_OK;
}

/* In-place Cholesky H = G Gᵀ (lower triangle of H overwritten by G); 0 if H is not SPD. */
static int dmpc_cholesky(double H[NDU][NDU]) {
    int i, j, k;
    for (j = 0; j < NDU; j++) {
        double s = H[j][j];
        for (k = 0; k < j; k++) s -= H[j][k] * H[j][k];
        if (!(s > 0)) return 0;
        H[j][j] = sqrt(s);
        for (i = j + 1; i < NDU; i++) {
            double t = H[i][j];
            for (k = 0; k < j; k++) t -= H[i][k] * H[j][k];
            H[i][j] = t / H[j][j];
        }
    }
    return 1;
}

/* X ← H⁻¹ X for the first ncols columns of the row-major NDU × stride matrix X. */
static void dmpc_chol_solve(double G[NDU][NDU], double *X, int ncols, int stride) {
    int c, i, k;
    for (c = 0; c < ncols; c++) {
        for (i = 0; i < NDU; i++) { /* G z = b */
            double s = X[i * stride + c];
            for (k = 0; k < i; k++) s -= G[i][k] * X[k * stride + c];
            X[i * stride + c] = s / G[i][i];
        }
        for (i = NDU - 1; i >= 0; i--) { /* Gᵀ x = z */
            double s = X[i * stride + c];
            for (k = i + 1; k < NDU; k++) s -= G[k][i] * X[k * stride + c];
            X[i * stride + c] = s / G[i][i];
        }
    }
}

/* K_x ← Φᵀ F; K_w ← Φᵀ Π (I ⊗ sT): window slot j weighs the row blocks i (1 … Np) with
 * min(i, L) = j (controller.dmpc: reference_selection). */
static void dmpc_right_sides(s6d_dmpc *d) {
    int a, b, r, i, j, c, e, L = d->L;
    for (a = 0; a < NDU; a++)
        for (b = 0; b < NX; b++) {
            double s = 0.0;
            for (r = 0; r < NY; r++) s += s6d_dmpc_Phi[r][a] * s6d_dmpc_F[r][b];
            d->K_x[a][b] = s;
        }
    memset(d->K_w, 0, sizeof d->K_w);
    for (j = 0; j <= L; j++) {
        double S[NDU][6] = {{0.0}};
        for (i = 1; i <= S6D_DMPC_NP; i++) {
            if ((i < L ? i : L) != j) continue;
            for (a = 0; a < NDU; a++)
                for (c = 0; c < 6; c++) S[a][c] += s6d_dmpc_Phi[6 * (i - 1) + c][a];
        }
        for (a = 0; a < NDU; a++)
            for (e = 0; e < 6; e++) {
                double s = 0.0;
                for (c = 0; c < 6; c++) s += S[a][c] * s6d_dmpc_sT[c][e];
                d->K_w[a][6 * j + e] = s;
            }
    }
}

/* The transposes of the step's matrices (dmpc_predict's column products). */
static void dmpc_transposes(s6d_dmpc *d) {
    int a, j;
    s6d_linalg_transpose(NXI, NXI, s6d_dmpc_M_xi[0], d->M_xi_t[0]);
    s6d_linalg_transpose(NXI, 6, s6d_dmpc_M_u[0], d->M_u_t[0]);
    s6d_linalg_transpose(NXI, 6, s6d_dmpc_L_q[0], d->L_q_t[0]);
    s6d_linalg_transpose(6, NM, s6d_dmpc_C_m[0], d->C_m_t[0]);
    s6d_linalg_transpose(NDU, NX, d->K_x[0], d->K_x_t[0]);
    for (a = 0; a < NDU; a++)
        for (j = 0; j < 6 * (d->L + 1); j++) d->K_w_t[j][a] = d->K_w[a][j];
}

/* Gains of eq 20 and the QP's P for r_w (H = ΦᵀΦ + r_w I, as the Python forms it). */
static int dmpc_gains(s6d_dmpc *d, s6d_error *err) {
    double G[NDU][NDU];
    int i, j;
    for (i = 0; i < NDU; i++)
        for (j = 0; j < NDU; j++) {
            G[i][j] = s6d_dmpc_PhiTPhi[i][j] + (i == j ? d->cfg.r_w : 0.0);
            d->neg_P[i][j] = -(2.0 * G[i][j]);
        }
    if (!dmpc_cholesky(G))
        return dmpc_fail(err, "s6d_dmpc_init: PhiTPhi + r_w I is not positive definite (r_w = %.17g)", d->cfg.r_w);
    dmpc_right_sides(d);
    dmpc_chol_solve(G, &d->K_x[0][0], NX, NX);
    dmpc_chol_solve(G, &d->K_w[0][0], 6 * (d->L + 1), S6D_DMPC_WINDOW_MAX);
    for (i = 0; i < 6; i++) {
        d->mid[i] = (d->cfg.u_min[i] + d->cfg.u_max[i]) / 2;
        d->half[i] = (d->cfg.u_max[i] - d->cfg.u_min[i]) / 2;
    }
    dmpc_transposes(d);
    return S6D_OK;
}

int s6d_dmpc_init(s6d_dmpc *d, const s6d_dmpc_config *cfg, s6d_error *err) {
    if (dmpc_check_config(cfg, err) != S6D_OK) return S6D_ERROR;
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    d->L = cfg->preview_samples;
    if (s6d_dmpc_osqp_clone(d, err) != S6D_OK) return S6D_ERROR;
    if (dmpc_gains(d, err) != S6D_OK) return S6D_ERROR;
    if (s6d_dmpc_osqp_set_cost(d, s6d_dmpc_A_x, S6D_DMPC_OSQP_A_NNZ, err) != S6D_OK) return S6D_ERROR;
    s6d_dmpc_reset(d);
    return S6D_OK;
}

void s6d_dmpc_reset(s6d_dmpc *d) {
    int i;
    memset(d->xi, 0, sizeof d->xi);
    for (i = 0; i < 6; i++) d->u_prev[i] = S6D_DMPC_V_BIAS;
    d->preview_count = 0;
    memset(d->preview, 0, sizeof d->preview);
    memset(d->du, 0, sizeof d->du);
    memset(d->y, 0, sizeof d->y);
    d->status[0] = d->status[1] = d->status[2] = 0;
    d->rho = S6D_DMPC_OSQP_RHO;
}

/* ------------------------------------------------------------------ preview (INTERFACES §2) */
static void dmpc_push(s6d_dmpc *d, const double r[6]) {
    int j, L = d->L;
    d->undo_count = d->preview_count;
    if (d->preview_count) {
        memcpy(d->dropped, d->preview, sizeof d->dropped);
        memmove(d->preview, d->preview + 6, sizeof(double) * 6 * L);
        memcpy(d->preview + 6 * L, r, sizeof(double) * 6);
        if (d->preview_count <= L) d->preview_count++;
    } else {
        for (j = 0; j <= L; j++) memcpy(d->preview + 6 * j, r, sizeof(double) * 6);
        d->preview_count = 1;
    }
}

static void dmpc_undo_push(s6d_dmpc *d) {
    d->preview_count = d->undo_count;
    if (d->preview_count) {
        memmove(d->preview + 6, d->preview, sizeof(double) * 6 * d->L);
        memcpy(d->preview, d->dropped, sizeof d->dropped);
    }
}

/* ------------------------------------------------------------------ one step */
/* ξ̂(k|k), x(k) and the unconstrained ΔU into the scratch (nothing committed); the
 * observer's constant term M_u (−V_b) is the generated xi_bias, as in the Python's gain.
 * Each entry is s6d_linalg_dot's sum (s6d_linalg_dot_cols on the transposes). */
static void dmpc_predict(s6d_dmpc *d, const double q[6]) {
    double mu[NXI], lq[NXI], kx[NDU];
    int i;
    s6d_linalg_dot_cols(NXI, NXI, d->M_xi_t[0], NXI, d->xi, d->xi_new);
    s6d_linalg_dot_cols(NXI, 6, d->M_u_t[0], NXI, d->u_prev, mu);
    s6d_linalg_dot_cols(NXI, 6, d->L_q_t[0], NXI, q, lq);
    for (i = 0; i < NXI; i++) {
        double s = d->xi_new[i];
        s += mu[i];
        s += s6d_dmpc_xi_bias[i];
        s += lq[i];
        d->xi_new[i] = s;
    }
    for (i = 0; i < NM; i++) d->x[i] = d->xi_new[i] - d->xi[i];
    s6d_linalg_dot_cols(6, NM, d->C_m_t[0], 6, d->xi_new, d->x + NM);
    s6d_linalg_dot_cols(NDU, (size_t)(6 * (d->L + 1)), d->K_w_t[0], NDU, d->preview, d->du_new);
    s6d_linalg_dot_cols(NDU, NX, d->K_x_t[0], NDU, d->x, kx);
    for (i = 0; i < NDU; i++) d->du_new[i] = d->du_new[i] - kx[i];
}

/* |a / b| <= 1 for b > 0, exactly as computed (a NaN fails): |a| <= fl(0.999999 b) <= b
 * already implies it, the division decides the rest. */
static int dmpc_within(double a, double b) {
    const double m = fabs(a);
    return m <= 0.999999 * b || m / b <= 1.0;
}

/* 1 if ΔU keeps every cumulative u and every Δu of the horizon inside the bounds, i.e.
 * every normalised constraint value |c| <= 1 (a NaN fails, as in the Python). */
static int dmpc_feasible(const s6d_dmpc *d) {
    int j, i, ok = 1;
    double ucum[6];
    memcpy(ucum, d->u_prev, sizeof ucum);
    for (j = 0; j < S6D_DMPC_NC; j++)
        for (i = 0; i < 6; i++) {
            double du = d->du_new[6 * j + i];
            ucum[i] += du;
            if (!(dmpc_within(ucum[i] - d->mid[i], d->half[i]) && dmpc_within(du, d->cfg.du_max[i]))) ok = 0;
        }
    return ok;
}

static int dmpc_all_finite(const double *v, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

static void dmpc_fast(s6d_dmpc *d, double V[6]) {
    int i;
    memcpy(d->xi, d->xi_new, sizeof d->xi);
    for (i = 0; i < 6; i++) V[i] = d->u_prev[i] = d->u_prev[i] + d->du_new[i];
    memcpy(d->du, d->du_new, sizeof d->du);
    memset(d->y, 0, sizeof d->y);
    d->status[0] = S6D_DMPC_FAST;
    d->status[1] = 0;
    d->status[2] = 0;
}

static double dmpc_clip(double v, double lo, double hi) {
    v = v < lo ? lo : v; /* np.minimum(np.maximum(v, lo), hi) */
    return v > hi ? hi : v;
}

/* The QP data of eq 18 for this step (controller.dmpc.DMPC._constrained). */
static void dmpc_qp_data(s6d_dmpc *d) {
    int a, b, i, j;
    for (j = 0; j < S6D_DMPC_NC; j++)
        for (i = 0; i < 6; i++) {
            d->l[6 * j + i] = d->cfg.u_min[i] - d->u_prev[i];
            d->u[6 * j + i] = d->cfg.u_max[i] - d->u_prev[i];
            d->l[NDU + 6 * j + i] = -d->cfg.du_max[i];
            d->u[NDU + 6 * j + i] = d->cfg.du_max[i];
        }
    for (a = 0; a < NDU; a++) {
        double s = 0.0;
        for (b = 0; b < NDU; b++) s += d->neg_P[a][b] * d->du_new[b];
        d->q[a] = s;
    }
    memcpy(d->x0, d->du + 6, sizeof(double) * (NDU - 6)); /* shifted ΔU, last move 0 */
    memset(d->x0 + NDU - 6, 0, sizeof(double) * 6);
}

static void dmpc_constrained(s6d_dmpc *d, int bound_active, double V[6]) {
    int64_t iters;
    int i, code;
    dmpc_qp_data(d);
    code = s6d_dmpc_osqp_solve(d, &iters);
    memcpy(d->xi, d->xi_new, sizeof d->xi);
    if (code == S6D_DMPC_FAILED) {
        memset(d->du, 0, sizeof d->du);
        memset(d->y, 0, sizeof d->y);
    } else {
        for (i = 0; i < 6; i++) {
            double du1 = dmpc_clip(d->qp_x[i], -d->cfg.du_max[i], d->cfg.du_max[i]);
            d->u_prev[i] = dmpc_clip(d->u_prev[i] + du1, d->cfg.u_min[i], d->cfg.u_max[i]);
        }
        memcpy(d->du, d->qp_x, sizeof d->du);
        memcpy(d->y, d->qp_y, sizeof d->y);
    }
    memcpy(V, d->u_prev, sizeof(double) * 6);
    d->status[0] = code;
    d->status[1] = iters;
    d->status[2] = bound_active;
}

static int dmpc_check_inputs(const double r[6], const double q[6], s6d_error *err) {
    int i;
    for (i = 0; i < 6; i++)
        if (!isfinite(r[i])) return dmpc_fail(err, "s6d_dmpc_step: reference_pose[%d] must be finite, got %g", i, r[i]);
    for (i = 0; i < 6; i++)
        if (!isfinite(q[i])) return dmpc_fail(err, "s6d_dmpc_step: measured_pose[%d] must be finite, got %g", i, q[i]);
    return S6D_OK;
}

int s6d_dmpc_step(s6d_dmpc *d, const double reference_pose[6], const double measured_pose[6], double V[6],
                  s6d_error *err) {
    int feasible;
    if (dmpc_check_inputs(reference_pose, measured_pose, err) != S6D_OK) return S6D_ERROR;
    dmpc_push(d, reference_pose);
    dmpc_predict(d, measured_pose);
    feasible = dmpc_feasible(d);
    if (feasible && !d->cfg.force_qp) {
        dmpc_fast(d, V);
        return S6D_OK;
    }
    if (!dmpc_all_finite(d->xi_new, NXI) || !dmpc_all_finite(d->du_new, NDU)) {
        dmpc_undo_push(d);
        return dmpc_fail(err, "s6d_dmpc_step: inputs out of range (the prediction overflowed): reference_pose[0] = "
                              "%g, measured_pose[0] = %g", reference_pose[0], measured_pose[0]);
    }
    dmpc_constrained(d, !feasible, V);
    return S6D_OK;
}

void s6d_dmpc_status(const s6d_dmpc *d, int *solver_status, int *qp_iterations, int *bound_active) {
    if (solver_status) *solver_status = (int)d->status[0];
    if (qp_iterations) *qp_iterations = (int)d->status[1];
    if (bound_active) *bound_active = (int)d->status[2];
}

/* ------------------------------------------------------------------ state (INTERFACES §5) */
size_t s6d_dmpc_fields(s6d_dmpc *d, s6d_field *out, size_t cap) {
    const s6d_field f[S6D_DMPC_N_FIELDS] = {
        {"xi", S6D_F64, NXI, d->xi},
        {"u_prev", S6D_F64, 6, d->u_prev},
        {"preview_count", S6D_I64, 1, &d->preview_count},
        {"preview_window", S6D_F64, (size_t)(6 * (d->L + 1)), d->preview},
        {"du", S6D_F64, NDU, d->du},
        {"y", S6D_F64, 2 * NDU, d->y},
        {"solver_status", S6D_I64, 1, &d->status[0]},
        {"qp_iterations", S6D_I64, 1, &d->status[1]},
        {"bound_active", S6D_I64, 1, &d->status[2]},
        {"rho", S6D_F64, 1, &d->rho},
    };
    size_t k;
    for (k = 0; k < S6D_DMPC_N_FIELDS && k < cap; k++) out[k] = f[k];
    return S6D_DMPC_N_FIELDS;
}

int s6d_dmpc_check_state(const s6d_dmpc *d, s6d_error *err) {
    if (d->preview_count < 0 || d->preview_count > d->L + 1)
        return dmpc_fail(err, "DMPC state: preview_count must lie in 0 … %d, got %lld", d->L + 1,
                         (long long)d->preview_count);
    if (!dmpc_all_finite(d->xi, NXI) || !dmpc_all_finite(d->u_prev, 6) || !dmpc_all_finite(d->du, NDU) ||
        !dmpc_all_finite(d->y, 2 * NDU) || !dmpc_all_finite(d->preview, 6 * (d->L + 1)))
        return dmpc_fail(err, "DMPC state: xi, u_prev, preview, du and y must be finite");
    for (int i = 0; i < 6; i++) { /* state_records.MODEL_RULES["DMPC"]: u_prev inside u_min … u_max */
        const double lo = d->cfg.u_min[i], hi = d->cfg.u_max[i], tol = 1e-9 * (hi - lo < 1.0 ? 1.0 : hi - lo);
        if (d->u_prev[i] < lo - tol || d->u_prev[i] > hi + tol)
            return dmpc_fail(err, "DMPC state: u_prev[%d] = %.17g lies outside %.17g \xe2\x80\xa6 %.17g", i,
                             d->u_prev[i], lo, hi);
    }
    if (!(isfinite(d->rho) && d->rho > 0))
        return dmpc_fail(err, "DMPC state: rho must be a finite number > 0, got %.17g", d->rho);
    if (d->status[0] < 0 || d->status[0] > 3 || d->status[1] < 0 || (d->status[2] != 0 && d->status[2] != 1))
        return dmpc_fail(err, "DMPC state: status (%lld, %lld, %lld) is not a DMPC status",
                         (long long)d->status[0], (long long)d->status[1], (long long)d->status[2]);
    return S6D_OK;
}
