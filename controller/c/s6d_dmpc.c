/* The DMPC of the stage: the C twin of controller.dmpc.DMPC (docs/model.md §5).
 *
 * At sample k (docs/interfaces.md §1, §2):
 *   window  w = r(t_k) … r(t_k+L) (task space; the last L+1 references received, the
 *           missing older ones filled with the oldest held);
 *   observer ξ̂(k|k) = M_ξ ξ̂(k−1|k−1) + M_u (u(k−1) − V_b) + L_q q_meas(k)  (steady-state
 *           Kalman filter in filtered form, controller.observer);
 *   state   x(k) = [x̂_m(k|k) − x̂_m(k−1|k−1); C_m x̂_m(k|k)]  (eq 15);
 *   eq 20   ΔU = (ΦᵀQ̄Φ + r_w I)⁻¹ ΦᵀQ̄ (R_s − F x(k)) + K_ff w = K_w w − K_x x(k), R_s
 *           row block i holding the leg reference sT r(k + min(i, L)), Q̄ the tracking
 *           weights and K_ff the reference feedforward (docs/tracking.md §1, §2);
 *   learning (docs/tracking.md §3): the pushed reference carries the correction c
 *           learned for its phase; after the step this sample's error updates c;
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
#define DMPC_PI 3.141592653589793 /* Python's math.pi */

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
    cfg->max_iter = S6D_DMPC_DEFAULT_MAX_ITER;
    cfg->reference_feedforward = S6D_DMPC_DEFAULT_FEEDFORWARD;
    cfg->learning_period = S6D_DMPC_DEFAULT_LEARNING_PERIOD;
    cfg->learning_gain = S6D_DMPC_DEFAULT_LEARNING_GAIN;
    cfg->learning_q_halfwidth = S6D_DMPC_DEFAULT_LEARNING_Q_HALFWIDTH;
}

void s6d_dmpc_initial_output(double V[6]) {
    int i;
    for (i = 0; i < 6; i++) V[i] = S6D_DMPC_V_BIAS;
}

/* ------------------------------------------------------------------ initialisation */
/* The learning settings (DMPCSettings' checks, docs/tracking.md §3). */
static int dmpc_check_learning(const s6d_dmpc_config *c, s6d_error *err) {
    const int n = c->learning_period, need = c->preview_samples + c->learning_q_halfwidth;
    if (c->learning_q_halfwidth < 0 || c->learning_q_halfwidth > S6D_DMPC_LEARN_M_MAX)
        return dmpc_fail(err, "s6d_dmpc_init: learning_q_halfwidth must lie in 0 … %d, got %d", S6D_DMPC_LEARN_M_MAX,
                         c->learning_q_halfwidth);
    if (!(isfinite(c->learning_gain) && c->learning_gain > 0 && c->learning_gain < 2))
        return dmpc_fail(err, "s6d_dmpc_init: learning_gain must lie in (0, 2), got %.17g", c->learning_gain);
    if (n < 0 || n > S6D_DMPC_LEARN_N_MAX)
        return dmpc_fail(err, "s6d_dmpc_init: learning_period must lie in 0 … %d (the generated maximum), got %d",
                         S6D_DMPC_LEARN_N_MAX, n);
    if (n != 0 && n <= need)
        return dmpc_fail(err, "s6d_dmpc_init: learning_period = %d must be 0 (off) or exceed preview_samples + "
                              "learning_q_halfwidth = %d", n, need);
    return S6D_OK;
}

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
    if (c->max_iter < 1)
        return dmpc_fail(err, "s6d_dmpc_init: max_iter must be an integer >= 1, got %d", c->max_iter);
    if (c->reference_feedforward != 0 && c->reference_feedforward != 1)
        return dmpc_fail(err, "s6d_dmpc_init: reference_feedforward must be 0 or 1, got %d", c->reference_feedforward);
    return dmpc_check_learning(c, err);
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

/* Window slot j's weight in r(k+i), i = 0 … Np (controller.tracking.reference_selection_rows):
 * slot i inside the preview; beyond it slot L held, or with the feedforward on (L >= 1)
 * continued along the last previewed move, r(k+L) + (i − L)(r(k+L) − r(k+L−1)). */
static double dmpc_sel(const s6d_dmpc *d, int i, int j) {
    const int L = d->L;
    if (i <= L) return i == j ? 1.0 : 0.0;
    if (d->cfg.reference_feedforward && L >= 1) {
        if (j == L) return 1.0 + (i - L);
        if (j == L - 1) return -(double)(i - L);
        return 0.0;
    }
    return j == L ? 1.0 : 0.0;
}

/* The reference's move r(k+i+1) − r(k+i): slot j's weight (the feedforward's D). */
static double dmpc_move(const s6d_dmpc *d, int i, int j) { return dmpc_sel(d, i + 1, j) - dmpc_sel(d, i, j); }

/* X[:, slot j] += Σ_i w(i) M[:, block i] B for an NDU-row M (row stride `stride`), B 6 × 6. */
static void dmpc_add_slot(double X[NDU][S6D_DMPC_WINDOW_MAX], const double *M, int stride, const double *w, int nb,
                          const double B[6][6], int j) {
    double S[NDU][6] = {{0.0}};
    int a, c, e, i;
    for (i = 0; i < nb; i++) {
        if (w[i] == 0.0) continue;
        for (a = 0; a < NDU; a++)
            for (c = 0; c < 6; c++) S[a][c] += w[i] * M[a * stride + 6 * i + c];
    }
    for (a = 0; a < NDU; a++)
        for (e = 0; e < 6; e++) {
            double s = 0.0;
            for (c = 0; c < 6; c++) s += S[a][c] * B[c][e];
            X[a][6 * j + e] += s;
        }
}

/* K_x ← (Q̄Φ)ᵀ F; K_w ← (Q̄Φ)ᵀ Π (I ⊗ sT) − [feedforward] ΦᵀQ̄Φ_full D (I ⊗ G⁻¹sT), Π's
 * row block i − 1 (i = 1 … Np) and D's row block i (i = 0 … Np − 1) from dmpc_sel. */
static void dmpc_right_sides(s6d_dmpc *d) {
    double w[S6D_DMPC_NP];
    int a, b, r, i, j, L = d->L;
    for (a = 0; a < NDU; a++)
        for (b = 0; b < NX; b++) {
            double s = 0.0;
            for (r = 0; r < NY; r++) s += s6d_dmpc_QPhi[r][a] * s6d_dmpc_F[r][b];
            d->K_x[a][b] = s;
        }
    memset(d->K_w, 0, sizeof d->K_w);
    for (j = 0; j <= L; j++) {
        double S[NDU][6] = {{0.0}};
        int c, e;
        for (i = 1; i <= S6D_DMPC_NP; i++) {
            const double c_ij = dmpc_sel(d, i, j);
            if (c_ij == 0.0) continue;
            for (a = 0; a < NDU; a++)
                for (c = 0; c < 6; c++) S[a][c] += c_ij * s6d_dmpc_QPhi[6 * (i - 1) + c][a];
        }
        for (a = 0; a < NDU; a++)
            for (e = 0; e < 6; e++) {
                double s = 0.0;
                for (c = 0; c < 6; c++) s += S[a][c] * s6d_dmpc_sT[c][e];
                d->K_w[a][6 * j + e] = s;
            }
        if (!d->cfg.reference_feedforward || L == 0) continue;
        for (i = 0; i < S6D_DMPC_NP; i++) w[i] = -dmpc_move(d, i, j);
        dmpc_add_slot(d->K_w, &s6d_dmpc_PhiTQPhi_full[0][0], NY, w, S6D_DMPC_NP, s6d_dmpc_Gi_sT, j);
    }
}

/* K_w ← K_w + D_Nc (I ⊗ G⁻¹sT): the feedforward moves themselves (D's first Nc row blocks). */
static void dmpc_ff_moves(s6d_dmpc *d) {
    int i, j, r, e;
    for (i = 0; i < S6D_DMPC_NC; i++)
        for (j = 0; j <= d->L; j++) {
            const double m = dmpc_move(d, i, j);
            if (m == 0.0) continue;
            for (r = 0; r < 6; r++)
                for (e = 0; e < 6; e++) d->K_w[6 * i + r][6 * j + e] += m * s6d_dmpc_Gi_sT[r][e];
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
            G[i][j] = s6d_dmpc_PhiTQPhi[i][j] + (i == j ? d->cfg.r_w : 0.0);
            d->neg_P[i][j] = -(2.0 * G[i][j]);
        }
    if (!dmpc_cholesky(G))
        return dmpc_fail(err, "s6d_dmpc_init: PhiTQPhi + r_w I is not positive definite (r_w = %.17g)", d->cfg.r_w);
    dmpc_right_sides(d);
    dmpc_chol_solve(G, &d->K_x[0][0], NX, NX);
    dmpc_chol_solve(G, &d->K_w[0][0], 6 * (d->L + 1), S6D_DMPC_WINDOW_MAX);
    if (d->cfg.reference_feedforward && d->L > 0) dmpc_ff_moves(d);
    for (i = 0; i < 6; i++) {
        d->mid[i] = (d->cfg.u_min[i] + d->cfg.u_max[i]) / 2;
        d->half[i] = (d->cfg.u_max[i] - d->cfg.u_min[i]) / 2;
    }
    dmpc_transposes(d);
    return S6D_OK;
}

/* The Q filter's taps q_h ∝ cos²(π h / (2(m + 1))), summed left to right (controller.learning). */
static void dmpc_learning_taps(s6d_dmpc *d) {
    const int m = d->cfg.learning_q_halfwidth;
    double total = 0.0;
    int h;
    for (h = -m; h <= m; h++) {
        const double t = cos(DMPC_PI * h / (2.0 * (m + 1)));
        d->taps[h + m] = t * t;
    }
    for (h = 0; h <= 2 * m; h++) total += d->taps[h];
    for (h = 0; h <= 2 * m; h++) d->taps[h] = d->taps[h] / total;
}

int s6d_dmpc_init(s6d_dmpc *d, const s6d_dmpc_config *cfg, s6d_error *err) {
    if (dmpc_check_config(cfg, err) != S6D_OK) return S6D_ERROR;
    memset(d, 0, sizeof *d);
    d->cfg = *cfg;
    d->L = cfg->preview_samples;
    dmpc_learning_taps(d);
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
    d->learn_phase = d->learn_seen = 0;
    memset(d->learn_c, 0, sizeof d->learn_c);
    memset(d->learn_v, 0, sizeof d->learn_v);
}

/* ------------------------------------------------------------------ preview (docs/interfaces.md §2) */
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

static int dmpc_step_pushed(s6d_dmpc *d, const double reference_pose[6], const double measured_pose[6], double V[6],
                            s6d_error *err);

/* ------------------------------------------------------------------ learning (docs/tracking.md §3) */
/* r + c((k + L) mod N): the led reference with the correction learned for its phase. */
static void dmpc_learning_corrected(const s6d_dmpc *d, const double r[6], double out[6]) {
    const int64_t n = (d->learn_phase + d->L) % d->cfg.learning_period;
    int i;
    for (i = 0; i < 6; i++) out[i] = r[i] + d->learn_c[6 * n + i];
}

/* This sample's error e = (oldest − c(n)) − q updates v(n) and c(n − m); the phase advances. */
static void dmpc_learning_update(s6d_dmpc *d, const double q[6]) {
    const int64_t N = d->cfg.learning_period, m = d->cfg.learning_q_halfwidth, n = d->learn_phase;
    const int64_t j = ((n - m) % N + N) % N;
    double e[6], acc[6] = {0.0};
    int64_t h;
    int i;
    for (i = 0; i < 6; i++) {
        e[i] = d->preview[i] - d->learn_c[6 * n + i];
        e[i] -= q[i];
    }
    if (d->learn_seen < N) {
        d->learn_seen++;
        memset(e, 0, sizeof e);
    }
    for (i = 0; i < 6; i++) d->learn_v[6 * n + i] = d->learn_c[6 * n + i] + d->cfg.learning_gain * e[i];
    for (h = -m; h <= m; h++) {
        const double *v = &d->learn_v[6 * ((j + h + N) % N)];
        for (i = 0; i < 6; i++) acc[i] += d->taps[h + m] * v[i];
    }
    memcpy(&d->learn_c[6 * j], acc, sizeof acc);
    d->learn_phase = (n + 1) % N;
}

int s6d_dmpc_step(s6d_dmpc *d, const double reference_pose[6], const double measured_pose[6], double V[6],
                  s6d_error *err) {
    double r[6];
    if (dmpc_check_inputs(reference_pose, measured_pose, err) != S6D_OK) return S6D_ERROR;
    if (d->cfg.learning_period == 0) return dmpc_step_pushed(d, reference_pose, measured_pose, V, err);
    dmpc_learning_corrected(d, reference_pose, r);
    if (dmpc_step_pushed(d, r, measured_pose, V, err) != S6D_OK) return S6D_ERROR;
    dmpc_learning_update(d, measured_pose);
    return S6D_OK;
}

/* The step from the push on (inputs checked). */
static int dmpc_step_pushed(s6d_dmpc *d, const double reference_pose[6], const double measured_pose[6], double V[6],
                            s6d_error *err) {
    int feasible;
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

/* ------------------------------------------------------------------ state (docs/interfaces.md §5) */
/* The learning memory's rows: max(N, 1), as the Python's (controller.learning). */
static int dmpc_learning_rows(const s6d_dmpc *d) { return d->cfg.learning_period > 0 ? d->cfg.learning_period : 1; }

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
        {"learning_phase", S6D_I64, 1, &d->learn_phase},
        {"learning_seen", S6D_I64, 1, &d->learn_seen},
        {"learning_c", S6D_F64, (size_t)(6 * dmpc_learning_rows(d)), d->learn_c},
        {"learning_v", S6D_F64, (size_t)(6 * dmpc_learning_rows(d)), d->learn_v},
    };
    size_t k;
    for (k = 0; k < S6D_DMPC_N_FIELDS && k < cap; k++) out[k] = f[k];
    return S6D_DMPC_N_FIELDS;
}

static int dmpc_check_learning_state(const s6d_dmpc *d, s6d_error *err) {
    const int rows = dmpc_learning_rows(d);
    if (d->learn_phase < 0 || d->learn_phase >= rows)
        return dmpc_fail(err, "DMPC state: learning_phase must lie in 0 … %d, got %lld", rows - 1,
                         (long long)d->learn_phase);
    if (d->learn_seen < 0 || d->learn_seen > d->cfg.learning_period)
        return dmpc_fail(err, "DMPC state: learning_seen must lie in 0 … %d, got %lld", d->cfg.learning_period,
                         (long long)d->learn_seen);
    if (!dmpc_all_finite(d->learn_c, 6 * rows)) return dmpc_fail(err, "DMPC state: learning_c must be finite");
    if (!dmpc_all_finite(d->learn_v, 6 * rows)) return dmpc_fail(err, "DMPC state: learning_v must be finite");
    return S6D_OK;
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
    if (dmpc_check_learning_state(d, err) != S6D_OK) return S6D_ERROR;
    if (d->status[0] < 0 || d->status[0] > 3 || d->status[1] < 0 || (d->status[2] != 0 && d->status[2] != 1))
        return dmpc_fail(err, "DMPC state: status (%lld, %lld, %lld) is not a DMPC status",
                         (long long)d->status[0], (long long)d->status[1], (long long)d->status[2]);
    return S6D_OK;
}
