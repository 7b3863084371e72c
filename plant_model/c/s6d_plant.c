/* The simulated stage (s6d_plant.h), the twin of plant_model.plant.StagePlant:
 * docs/model.md §1 (kinematics), §2 (dynamics, exact ZOH), §4 (hysteresis, creep, amplifier,
 * sensors); docs/interfaces.md §1 (any positive step, sub-steps), §4 (seeds). */
#include "s6d_plant.h"

#include <locale.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define PLANT_N S6D_PLANT_AXES
#define PLANT_NQ (2 * S6D_PLANT_AXES) /* structure states [q; q'] */

static const double PLANT_PI = 3.14159265358979323846;
static const char *const PLANT_AXIS[PLANT_N] = {"x", "y", "alpha", "theta_x", "theta_y", "z"};

static void plant_fail(s6d_error *err, const char *fmt, ...)
{
    va_list ap;
    if (err == NULL) {
        return;
    }
    va_start(ap, fmt);
    vsnprintf(err->msg, sizeof err->msg, fmt, ap);
    va_end(ap);
}

/* The shortest %g spelling of v that reads back as v (at most 17 digits). */
static const char *plant_num(char *buf, size_t cap, double v)
{
    int prec;
    if (isnan(v)) {
        snprintf(buf, cap, "nan"); /* no sign: as Python prints it */
        return buf;
    }
    if (v == floor(v) && fabs(v) < 1e6) { /* small integers as such: 10, not 1e+01 */
        snprintf(buf, cap, "%.0f", v);
        return buf;
    }
    for (prec = 1; prec <= 17; prec++) {
        snprintf(buf, cap, "%.*g", prec, v);
        if (strtod(buf, NULL) == v) {
            break;
        }
    }
    {
        /* printed as Python prints it whatever setlocale() the host made: a point, not ',' */
        char *point = strchr(buf, localeconv()->decimal_point[0]);
        if (point != NULL && localeconv()->decimal_point[1] == '\0') {
            *point = '.';
        }
    }
    return buf;
}

/* The first non-finite entry of a rows × cols matrix (leading dimension ld), named. */
static int plant_check_matrix(const double *F, int rows, int cols, int ld, const char *what, s6d_error *err)
{
    char b[32];
    int i, j;
    for (i = 0; i < rows; i++) {
        for (j = 0; j < cols; j++) {
            if (!isfinite(F[i * ld + j])) {
                plant_fail(err, "%s entry (%d, %d) = %s is not finite", what, i, j,
                           plant_num(b, sizeof b, F[i * ld + j]));
                return S6D_ERROR;
            }
        }
    }
    return S6D_OK;
}

S6D_API size_t s6d_plant_size(void)
{
    return sizeof(s6d_plant);
}

S6D_API size_t s6d_plant_params_size(void)
{
    return sizeof(s6d_plant_params);
}

/* ------------------------------------------------------------------ Bouc-Wen (docs/model.md §4) */

/* λ = β sgn dV + γ sgn h and α/λ (0 where λ = 0) for ++, +−, −+, −− (bouc_wen.BoucWenCoefficients). */
static void plant_bw_setup(s6d_plant *p)
{
    const double a = p->params.bw_alpha, b = p->params.bw_beta, g = p->params.bw_gamma;
    int k;
    p->bw_alpha = a;
    p->bw_lam[0] = b + g;
    p->bw_lam[1] = b - g;
    p->bw_lam[2] = -b + g;
    p->bw_lam[3] = -b - g;
    for (k = 0; k < 4; k++) {
        p->bw_al[k] = p->bw_lam[k] != 0.0 ? a / p->bw_lam[k] : 0.0;
    }
}

/* h after a monotone voltage change dv from h, exact (bouc_wen.advance_h): closed form
 * h + (h − α/λ)(e^(−λ dv) − 1) per segment, split once where h crosses 0. */
static double plant_advance_h(const s6d_plant *p, double h, double dv)
{
    const double alpha = p->bw_alpha;
    double lam, al, arg, dv0;
    if (dv > 0.0) {
        lam = p->bw_lam[h >= 0.0 ? 0 : 1];
        al = p->bw_al[h >= 0.0 ? 0 : 1];
        if (h < 0.0 && alpha > 0.0) { /* does h reach 0 within dv? then continue from 0 with (+, +) */
            if (lam == 0.0) {
                dv0 = -h / alpha;
            } else {
                arg = -lam * h / alpha;
                dv0 = arg > -1.0 ? log1p(arg) / lam : HUGE_VAL;
            }
            if (dv0 < dv) {
                h = 0.0, dv = dv - dv0, lam = p->bw_lam[0], al = p->bw_al[0];
            }
        }
    } else if (dv < 0.0) {
        lam = p->bw_lam[h <= 0.0 ? 3 : 2];
        al = p->bw_al[h <= 0.0 ? 3 : 2];
        if (h > 0.0 && alpha > 0.0) {
            if (lam == 0.0) {
                dv0 = -h / alpha;
            } else {
                arg = -lam * h / alpha;
                dv0 = arg > -1.0 ? log1p(arg) / lam : -HUGE_VAL;
            }
            if (dv0 > dv) {
                h = 0.0, dv = dv - dv0, lam = p->bw_lam[3], al = p->bw_al[3];
            }
        }
    } else {
        return h;
    }
    if (lam == 0.0) {
        return h + alpha * dv;
    }
    return h + (h - al) * expm1(-lam * dv);
}

/* κ (bouc_wen.loop_gain: periodic V_min ↔ V_max loop, tol 1e-15, at most 10000 cycles)
 * and h_0 (bouc_wen.initial_state: a first V_min → V_b ramp from h = 0). */
static void plant_bw_gain(s6d_plant *p)
{
    const double span = p->v_max - p->v_min;
    double h_lo = 0.0, h_hi;
    int k;
    for (k = 0; k < 10000; k++) {
        double next;
        h_hi = plant_advance_h(p, h_lo, span);
        next = plant_advance_h(p, h_hi, -span);
        if (fabs(next - h_lo) <= 1e-15 * fmax(1.0, fabs(next))) {
            h_lo = next;
            break;
        }
        h_lo = next;
    }
    h_hi = plant_advance_h(p, h_lo, span);
    p->kappa = span / (span - (h_hi - h_lo));
    p->h0 = plant_advance_h(p, 0.0, p->v_bias - p->v_min);
}

/* ------------------------------------------------------------------ dynamics (docs/model.md §1, §2) */

/* δ = T q (kinematics.leg_matrix). */
static void plant_leg_matrix(const s6d_plant_params *q, double *T)
{
    const double s3 = sqrt(3.0), r = q->r, R = q->R, Tz = q->Tz;
    const double rows[PLANT_N * PLANT_N] = {
        0.0,     1.0,  r,   Tz,          0.0,          0.0, /* d1 */
        s3 / 2,  -0.5, r,   -Tz / 2,     -s3 * Tz / 2, 0.0, /* d2 */
        -s3 / 2, -0.5, r,   -Tz / 2,     s3 * Tz / 2,  0.0, /* d3 */
        0.0,     0.0,  0.0, -s3 * R / 2, R / 2,        1.0, /* d4 */
        0.0,     0.0,  0.0, s3 * R / 2,  R / 2,        1.0, /* d5 */
        0.0,     0.0,  0.0, 0.0,         -R,           1.0, /* d6 */
    };
    memcpy(T, rows, sizeof rows);
}

/* T_t, the radial in-plane hinge deflections (kinematics.radial_matrix). */
static void plant_radial_matrix(const s6d_plant_params *q, double *Tt)
{
    const double s3 = sqrt(3.0), Tz = q->Tz;
    const double rows[3 * PLANT_N] = {
        1.0,  0.0,     0.0, 0.0,          -Tz,    0.0, /* */
        -0.5, -s3 / 2, 0.0, -s3 * Tz / 2, Tz / 2, 0.0, /* */
        -0.5, s3 / 2,  0.0, s3 * Tz / 2,  Tz / 2, 0.0, /* */
    };
    memcpy(Tt, rows, sizeof rows);
}

/* K = Tᵀ K_L T + k_t T_tᵀ T_t, k_a = k_ja + k_s,in, k_z = k_jz + k_s,out (dynamics.stiffness). */
static void plant_stiffness(const s6d_plant *p, double *K)
{
    const s6d_plant_params *q = &p->params;
    const double k_s_in = q->k_pzt_in * q->k_c_in / (q->k_pzt_in + q->k_c_in);
    const double k_s_out = q->k_pzt_out * q->k_c_out / (q->k_pzt_out + q->k_c_out);
    const double k_a = q->k_ja + k_s_in, k_z = q->k_jz + k_s_out;
    double KL[PLANT_N * PLANT_N] = {0.0}, Tt[3 * PLANT_N], TtT[PLANT_N * 3];
    double TT[PLANT_N * PLANT_N], M1[PLANT_N * PLANT_N], K1[PLANT_N * PLANT_N], K2[PLANT_N * PLANT_N];
    int i;
    for (i = 0; i < PLANT_N; i++) {
        KL[i * PLANT_N + i] = i < 3 ? k_a : k_z;
    }
    s6d_linalg_transpose(PLANT_N, PLANT_N, p->T, TT);
    s6d_linalg_matmul(PLANT_N, PLANT_N, PLANT_N, TT, KL, M1);
    s6d_linalg_matmul(PLANT_N, PLANT_N, PLANT_N, M1, p->T, K1);
    plant_radial_matrix(q, Tt);
    s6d_linalg_transpose(3, PLANT_N, Tt, TtT);
    for (i = 0; i < 3 * PLANT_N; i++) {
        TtT[i] = q->k_t * TtT[i];
    }
    s6d_linalg_matmul(PLANT_N, 3, PLANT_N, TtT, Tt, K2);
    for (i = 0; i < PLANT_N * PLANT_N; i++) {
        K[i] = K1[i] + K2[i];
    }
}

/* Modal damping C = M Φ diag(2 ζ ω) Φᵀ M with Φ the M-normalised modes of (K, M): with
 * M = S² diagonal, the symmetric problem S⁻¹ K S⁻¹ (lower triangle, as LAPACK's sygv
 * reads it) = V diag(ω²) Vᵀ and Φ = S⁻¹ V (dynamics.modes, StageDynamics.C). */
static int plant_damping(const s6d_plant *p, const double *m, const double *K, double *C, s6d_error *err)
{
    double Ks[PLANT_N * PLANT_N], V[PLANT_N * PLANT_N], work[PLANT_N * PLANT_N], w2[PLANT_N], s[PLANT_N];
    double Mm[PLANT_N * PLANT_N] = {0.0}, D[PLANT_N * PLANT_N] = {0.0}, Phi[PLANT_N * PLANT_N];
    double PhiT[PLANT_N * PLANT_N], T1[PLANT_N * PLANT_N], T2[PLANT_N * PLANT_N];
    int i, j;
    for (i = 0; i < PLANT_N; i++) {
        s[i] = sqrt(m[i]);
    }
    for (i = 0; i < PLANT_N; i++) {
        for (j = 0; j <= i; j++) {
            Ks[i * PLANT_N + j] = Ks[j * PLANT_N + i] = K[i * PLANT_N + j] / s[i] / s[j];
        }
    }
    if (s6d_linalg_sym_eig(PLANT_N, Ks, w2, V, work, err) != S6D_OK) {
        return S6D_ERROR;
    }
    for (i = 0; i < PLANT_N; i++) {
        const double f = sqrt(fmax(w2[i], 0.0)) / (2 * PLANT_PI); /* Hz, as dynamics.modes */
        D[i * PLANT_N + i] = 2 * p->params.zeta * (2 * PLANT_PI * f);
        Mm[i * PLANT_N + i] = m[i];
        for (j = 0; j < PLANT_N; j++) {
            Phi[i * PLANT_N + j] = V[i * PLANT_N + j] / s[i];
        }
    }
    s6d_linalg_transpose(PLANT_N, PLANT_N, Phi, PhiT);
    s6d_linalg_matmul(PLANT_N, PLANT_N, PLANT_N, Mm, Phi, T1);
    s6d_linalg_matmul(PLANT_N, PLANT_N, PLANT_N, T1, D, T2);
    s6d_linalg_matmul(PLANT_N, PLANT_N, PLANT_N, T2, PhiT, T1);
    s6d_linalg_matmul(PLANT_N, PLANT_N, PLANT_N, T1, Mm, C);
    return S6D_OK;
}

/* A_c = [[0, I], [−M⁻¹K, −M⁻¹C]], B_c = [0; M⁻¹ Tᵀ diag(k_s k_amp d_e)] (StageDynamics.continuous). */
static int plant_structure(s6d_plant *p, s6d_error *err)
{
    const s6d_plant_params *q = &p->params;
    const double m[PLANT_N] = {q->m_p, q->m_p, q->I_zp, q->I_x, q->I_y, q->m_z};
    const double k_s_in = q->k_pzt_in * q->k_c_in / (q->k_pzt_in + q->k_c_in);
    const double k_s_out = q->k_pzt_out * q->k_c_out / (q->k_pzt_out + q->k_c_out);
    double K[PLANT_N * PLANT_N], C[PLANT_N * PLANT_N];
    s6d_error inner;
    const int ns = p->ns;
    int i, j;
    plant_stiffness(p, K);
    if (plant_check_matrix(K, PLANT_N, PLANT_N, PLANT_N, "stiffness matrix K", err) != S6D_OK) {
        return S6D_ERROR;
    }
    if (plant_damping(p, m, K, C, &inner) != S6D_OK) {
        plant_fail(err, "modal damping: %s", inner.msg);
        return S6D_ERROR;
    }
    for (i = 0; i < PLANT_N; i++) {
        const double minv = 1.0 / m[i];
        p->A[i * ns + PLANT_N + i] = 1.0;
        for (j = 0; j < PLANT_N; j++) {
            const double gain = (j < 3 ? k_s_in : k_s_out) * q->k_amp[j] * q->d_e;
            p->A[(PLANT_N + i) * ns + j] = -minv * K[i * PLANT_N + j];
            p->A[(PLANT_N + i) * ns + PLANT_N + j] = -minv * C[i * PLANT_N + j];
            p->B[(PLANT_N + i) * PLANT_N + j] = minv * p->T[j * PLANT_N + i] * gain;
        }
    }
    return S6D_OK;
}

/* The creep lags appended to the structure (creep.creep_state_space; plant.StagePlant):
 * c' = −c/τ + (w/τ) u per leg and lag (leg-major), the structure driven by u + Σ c. */
static void plant_creep_block(s6d_plant *p)
{
    const int ns = p->ns, L = S6D_PLANT_CREEP_LAGS;
    int r, leg, i;
    for (leg = 0; leg < PLANT_N; leg++) {
        for (i = 0; i < L; i++) {
            const int c = PLANT_NQ + leg * L + i;
            for (r = 0; r < PLANT_NQ; r++) {
                p->A[r * ns + c] = p->B[r * PLANT_N + leg];
            }
            p->A[c * ns + c] = -1.0 / p->params.creep_tau[i];
            p->B[c * PLANT_N + leg] = p->params.creep_weight[i] / p->params.creep_tau[i];
        }
    }
}

/* ------------------------------------------------------------------ sensors (docs/model.md §4) */

/* I + E (sensors.misalignment_matrix: default_rng(misalignment_seed).uniform(−m, m, (6, 6))
 * masked to the off-diagonal entries of the translation and rotation blocks), σ, LSBs. */
static int plant_sensors(s6d_plant *p, s6d_error *err)
{
    static const int block[PLANT_N] = {0, 0, 1, 1, 1, 0}; /* x, y, z: translations; α, θx, θy: rotations */
    const s6d_plant_params *q = &p->params;
    const double m = q->misalignment_max;
    int i, j;
    for (i = 0; i < PLANT_N * PLANT_N; i++) {
        p->mis[i] = i % (PLANT_N + 1) == 0 ? 1.0 : 0.0;
    }
    if (q->misalignment && m != 0.0) {
        s6d_pcg64 g;
        if (s6d_rng_uniform_check(-m, m, err) != S6D_OK) {
            return S6D_ERROR;
        }
        s6d_rng_seed(&g, (uint64_t)q->misalignment_seed);
        for (i = 0; i < PLANT_N; i++) {
            for (j = 0; j < PLANT_N; j++) {
                const double e = s6d_rng_uniform(&g, -m, m);
                if (i != j && block[i] == block[j]) {
                    p->mis[i * PLANT_N + j] = 0.0 + e;
                }
            }
        }
    }
    p->code_min = -ldexp(1.0, (int)q->quant_bits - 1);
    p->code_max = ldexp(1.0, (int)q->quant_bits - 1) - 1.0;
    for (i = 0; i < PLANT_N; i++) {
        p->sigma[i] = p->noise ? q->noise_sigma[i] : 0.0;
        p->lsb[i] = 2.0 * q->quant_half_range[i] / ldexp(1.0, (int)q->quant_bits);
        p->scale[i] = p->quantisation ? 1.0 / p->lsb[i] : 1.0;
        p->scaled_sigma[i] = p->scale[i] * p->sigma[i];
    }
    return S6D_OK;
}

/* ------------------------------------------------------------------ step plans */

/* [Ad | Bd] = the first ns rows of exp([[A, B], [0, 0]]·dt) (dynamics.zoh) into p->E. */
static int plant_zoh(s6d_plant *p, double dt, s6d_error *err)
{
    const int ns = p->ns, nz = ns + PLANT_N;
    s6d_error inner;
    char b[32];
    int i, j;
    memset(p->blk, 0, sizeof(double) * (size_t)(nz * nz));
    for (i = 0; i < ns; i++) {
        for (j = 0; j < ns; j++) {
            p->blk[i * nz + j] = p->A[i * ns + j] * dt;
        }
        for (j = 0; j < PLANT_N; j++) {
            p->blk[i * nz + ns + j] = p->B[i * PLANT_N + j] * dt;
        }
    }
    if (s6d_linalg_expm((size_t)nz, p->blk, p->E, p->work, p->piv, &inner) != S6D_OK) {
        plant_fail(err, "exact ZOH for the sub-step dt = %s s: %s", plant_num(b, sizeof b, dt), inner.msg);
        return S6D_ERROR;
    }
    if (plant_check_matrix(p->E, ns, nz, nz, "discrete model [Ad | Bd]", &inner) != S6D_OK) {
        plant_fail(err, "exact ZOH for the sub-step dt = %s s: %s", plant_num(b, sizeof b, dt), inner.msg);
        return S6D_ERROR;
    }
    return S6D_OK;
}

/* [Ad | Bd] into the plan: structure rows by columns, the creep rows compressed. */
static void plant_compress(const s6d_plant *p, s6d_plant_plan *pl)
{
    const int ns = p->ns, nz = ns + PLANT_N;
    int i, j, k = 0;
    for (i = 0; i < PLANT_NQ; i++) {
        for (j = 0; j < nz; j++) {
            pl->dense[j * PLANT_NQ + i] = p->E[i * nz + j];
        }
    }
    for (i = PLANT_NQ; i < ns; i++) {
        pl->row_start[i] = k;
        for (j = 0; j < nz; j++) {
            const double v = p->E[i * nz + j];
            if (v != 0.0) {
                pl->col[k] = (uint16_t)j;
                pl->val[k++] = v;
            }
        }
    }
    pl->row_start[ns] = k;
}

/* The sub-steps of a step of length h (StagePlant._plan): *n = ceil(h/max_substep_s) of
 * *dt = h / *n each, at most S6D_PLANT_MAX_SUBSTEPS. */
static int plant_substeps(const s6d_plant *p, double h, long *n_out, double *dt, s6d_error *err)
{
    const double limit = p->params.max_substep_s;
    double n = ceil(h / limit * (1.0 - 1e-12)); /* the (1 − 1e-12) of StagePlant._plan */
    if (n < 1.0) {
        n = 1.0;
    }
    if (!(n <= S6D_PLANT_MAX_SUBSTEPS)) {
        char bh[32], bn[32], bl[32];
        snprintf(bn, sizeof bn, n < 1e15 ? "%.0f" : "%g", n);
        plant_fail(err,
                   "step h = %s s needs %s sub-steps of at most max_substep_s = %s s: more than "
                   "S6D_PLANT_MAX_SUBSTEPS = %d",
                   plant_num(bh, sizeof bh, h), bn, plant_num(bl, sizeof bl, limit), S6D_PLANT_MAX_SUBSTEPS);
        return S6D_ERROR;
    }
    *n_out = (long)n;
    *dt = h / n;
    return S6D_OK;
}

/* The plan of a sub-step of length dt: one matrix exponential (dynamics.zoh). */
static int plant_make_plan(s6d_plant *p, double dt, s6d_plant_plan *pl, s6d_error *err)
{
    int i;
    pl->dt = 0.0;
    if (plant_zoh(p, dt, err) != S6D_OK) {
        return S6D_ERROR;
    }
    plant_compress(p, pl);
    pl->a = exp(-p->two_pi_fc * dt);
    for (i = 0; i < PLANT_N; i++) {
        pl->ds[i] = p->slew[i] * dt;
    }
    pl->dt = dt;
    return S6D_OK;
}

/* The plan for a step of length h and its sub-step count *n. Plans are kept by sub-step
 * length: slot 0 holds max_substep_s's, made at initialisation, so every h = k ·
 * max_substep_s whose h / k rounds to it reuses it; another sub-step length costs one
 * matrix exponential here, into slots 1 … S6D_PLANT_PLANS − 1 (round robin; slot 0 is
 * never evicted), docs/worst-case.md §3. */
static const s6d_plant_plan *plant_plan(s6d_plant *p, double h, long *n, s6d_error *err)
{
    s6d_plant_plan *pl;
    double dt;
    int k;
    if (plant_substeps(p, h, n, &dt, err) != S6D_OK) {
        return NULL;
    }
    for (k = 0; k < S6D_PLANT_PLANS; k++) {
        if (p->plans[k].dt == dt) {
            return &p->plans[k];
        }
    }
    pl = &p->plans[p->next_plan];
    p->next_plan = p->next_plan % (S6D_PLANT_PLANS - 1) + 1;
    return plant_make_plan(p, dt, pl, err) == S6D_OK ? pl : NULL;
}

/* Spectral radius of the structure block Ad (12 × 12) below 1: some ‖Ad^(2^k)‖₁ < 1 with
 * k < 64 (ρ^(2^k) ≤ ‖Ad^(2^k)‖; a ρ within 2^-64 of 1 counts as 1). The creep block is
 * diagonal e^(−dt/τ) < 1 and [Ad | Bd] block triangular: its spectrum is the structure's and
 * the lags'. Ad is the top-left block of p->E after plant_zoh. */
static int plant_check_stable(s6d_plant *p, double dt, s6d_error *err)
{
    const int nz = p->ns + PLANT_N;
    double P[PLANT_NQ * PLANT_NQ], Q[PLANT_NQ * PLANT_NQ], norm = 0.0;
    int i, j, k;
    for (i = 0; i < PLANT_NQ; i++) {
        for (j = 0; j < PLANT_NQ; j++) {
            P[i * PLANT_NQ + j] = p->E[i * nz + j];
        }
    }
    for (k = 0; k < 64; k++) {
        norm = s6d_linalg_norm1(PLANT_NQ, PLANT_NQ, P);
        if (!isfinite(norm)) {
            break;
        }
        if (norm < 1.0) {
            return S6D_OK;
        }
        s6d_linalg_matmul(PLANT_NQ, PLANT_NQ, PLANT_NQ, P, P, Q);
        memcpy(P, Q, sizeof P);
    }
    {
        char b[32];
        plant_fail(err,
                   "the discrete structure matrix Ad at dt = %s s has spectral radius >= 1 (norm of Ad^(2^%d) = %g)",
                   plant_num(b, sizeof b, dt), k, norm);
    }
    return S6D_ERROR;
}

/* ------------------------------------------------------------------ init, reset */

/* "; parameter overrides: name = value, …" (or "; no parameter overrides") into buf. */
static void plant_overrides_text(const s6d_plant_params *q, char *buf, size_t cap)
{
    const s6d_param_entry *table = s6d_plant_param_table();
    size_t i, used = 0;
    int any = 0;
    buf[0] = '\0';
    for (i = 0; i < S6D_PLANT_PARAM_COUNT && used + 1 < cap; i++) {
        double v[16];
        size_t n, k;
        if (!q->overridden[i] || table[i].offset < 0) {
            continue;
        }
        n = s6d_plant_param_get(q, table[i].name, v, 16);
        used += (size_t)snprintf(buf + used, cap - used, "%s%s = %s", any ? ", " : "; parameter overrides: ",
                                 table[i].name, n > 1 ? "[" : "");
        for (k = 0; k < n && used + 1 < cap; k++) {
            char b[32];
            used += (size_t)snprintf(buf + used, cap - used, "%s%s", k ? ", " : "", plant_num(b, sizeof b, v[k]));
        }
        if (n > 1 && used + 1 < cap) {
            used += (size_t)snprintf(buf + used, cap - used, "]");
        }
        any = 1;
    }
    if (!any) {
        snprintf(buf, cap, "; no parameter overrides");
    }
}

static int plant_build(s6d_plant *p, s6d_error *err)
{
    const s6d_plant_params *q = &p->params;
    int i;
    p->hysteresis = q->hysteresis != 0;
    p->creep = q->creep != 0;
    p->amplifier = q->amplifier != 0;
    p->noise = q->noise != 0;
    p->quantisation = q->quantisation != 0;
    p->ns = PLANT_NQ + (p->creep ? PLANT_N * S6D_PLANT_CREEP_LAGS : 0);
    p->v_min = q->V_min, p->v_max = q->V_max, p->v_bias = q->V_bias;
    p->two_pi_fc = 2.0 * PLANT_PI * q->amp_cutoff_hz;
    for (i = 0; i < PLANT_N; i++) {
        p->slew[i] = i < 3 ? q->slew_rate_in : q->slew_rate_out;
    }
    plant_bw_setup(p);
    p->kappa = 1.0, p->h0 = 0.0;
    if (p->hysteresis) {
        plant_bw_gain(p);
    }
    plant_leg_matrix(q, p->T);
    if (plant_structure(p, err) != S6D_OK) {
        return S6D_ERROR;
    }
    if (p->creep) {
        plant_creep_block(p);
    }
    if (plant_check_matrix(p->A, p->ns, p->ns, p->ns, "continuous model A_c", err) != S6D_OK ||
        plant_check_matrix(p->B, p->ns, PLANT_N, PLANT_N, "continuous model B_c", err) != S6D_OK) {
        return S6D_ERROR;
    }
    if (plant_sensors(p, err) != S6D_OK) {
        return S6D_ERROR;
    }
    if (plant_make_plan(p, q->max_substep_s, &p->plans[0], err) != S6D_OK) {
        return S6D_ERROR;
    }
    p->next_plan = 1;
    return plant_check_stable(p, p->plans[0].dt, err);
}

S6D_API int s6d_plant_init(s6d_plant *p, const s6d_plant_params *params, uint64_t seed, s6d_error *err)
{
    s6d_error inner;
    char extra[320];
    if (s6d_plant_params_check(params, err) != S6D_OK) {
        return S6D_ERROR;
    }
    memset(p, 0, sizeof *p);
    p->params = *params;
    if (plant_build(p, &inner) != S6D_OK) {
        plant_overrides_text(params, extra, sizeof extra);
        plant_fail(err, "plant: %s%s", inner.msg, extra);
        memset(p->plans, 0, sizeof p->plans);
        return S6D_ERROR;
    }
    s6d_plant_reset(p, seed);
    return S6D_OK;
}

static void plant_quantise(const s6d_plant *p, double *y)
{
    int i;
    if (!p->quantisation) {
        return;
    }
    for (i = 0; i < PLANT_N; i++) {
        double c = rint(y[i]); /* half to even, as numpy.rint */
        if (c > p->code_max) {
            c = p->code_max;
        }
        if (c < p->code_min) {
            c = p->code_min;
        }
        y[i] = c * p->lsb[i];
    }
}

/* The next six normals of the seeded stream into n (StagePlant._next_noise): row
 * noise_index of a ring of NOISE_BLOCK rows, which is then refilled with the next six
 * draws, so every sample costs six draws (docs/worst-case.md §3) and the rows come out
 * in the stream's order. An empty ring (noise_index = NOISE_BLOCK: after a reset without
 * noise, never while stepping with noise on) is filled first. */
static void plant_next_noise(s6d_plant *p, double n[PLANT_N])
{
    double *row;
    if (p->noise_index >= S6D_PLANT_NOISE_BLOCK) {
        s6d_rng_fill_normal(&p->rng, p->noise_block, (size_t)S6D_PLANT_NOISE_BLOCK * PLANT_N);
        p->noise_index = 0;
    }
    row = p->noise_block + PLANT_N * p->noise_index;
    memcpy(n, row, PLANT_N * sizeof *row);
    s6d_rng_fill_normal(&p->rng, row, PLANT_N);
    p->noise_index = (p->noise_index + 1) % S6D_PLANT_NOISE_BLOCK;
}

/* outputs[6 … 17] = [q; T q] from the state. */
static void plant_pose_outputs(s6d_plant *p)
{
    memcpy(p->out + PLANT_N, p->x, PLANT_N * sizeof *p->x);
    s6d_linalg_matvec(PLANT_N, PLANT_N, p->T, p->x, p->out + 2 * PLANT_N);
}

S6D_API void s6d_plant_reset(s6d_plant *p, uint64_t seed)
{
    int i;
    p->seed = seed;
    s6d_rng_seed(&p->rng, seed);
    memset(p->noise_block, 0, sizeof p->noise_block);
    p->noise_index = S6D_PLANT_NOISE_BLOCK;
    memset(p->x, 0, sizeof p->x);
    for (i = 0; i < PLANT_N; i++) {
        p->lp[i] = p->v[i] = p->v_bias;
        p->h[i] = p->h0;
        p->u[i] = 0.0;
    }
    p->time = 0.0;
    for (i = 0; i < PLANT_N; i++) {
        p->out[i] = 0.0; /* (I + E) q at home */
    }
    if (p->noise) {
        double n[PLANT_N];
        plant_next_noise(p, n);
        for (i = 0; i < PLANT_N; i++) {
            p->out[i] = p->out[i] + p->sigma[i] * n[i];
        }
    }
    for (i = 0; i < PLANT_N; i++) {
        p->out[i] *= p->scale[i];
    }
    plant_quantise(p, p->out);
    plant_pose_outputs(p);
}

/* ------------------------------------------------------------------ step */

/* x ← [Ad | Bd] [x; drive]: the structure rows as a sum of columns (twelve sums held in
 * registers), the creep rows compressed. */
static void plant_product(s6d_plant *p, const s6d_plant_plan *pl, const double *drive)
{
    const int ns = p->ns, nz = ns + PLANT_N;
    double *z = p->z, *x = p->x;
    double y0 = 0.0, y1 = 0.0, y2 = 0.0, y3 = 0.0, y4 = 0.0, y5 = 0.0;
    double y6 = 0.0, y7 = 0.0, y8 = 0.0, y9 = 0.0, y10 = 0.0, y11 = 0.0;
    int r, j;
    memcpy(z, x, (size_t)ns * sizeof *z);
    memcpy(z + ns, drive, PLANT_N * sizeof *z);
    for (j = 0; j < nz; j++) {
        const double zj = z[j], *c = pl->dense + j * PLANT_NQ;
        y0 += c[0] * zj, y1 += c[1] * zj, y2 += c[2] * zj, y3 += c[3] * zj;
        y4 += c[4] * zj, y5 += c[5] * zj, y6 += c[6] * zj, y7 += c[7] * zj;
        y8 += c[8] * zj, y9 += c[9] * zj, y10 += c[10] * zj, y11 += c[11] * zj;
    }
    x[0] = y0, x[1] = y1, x[2] = y2, x[3] = y3, x[4] = y4, x[5] = y5;
    x[6] = y6, x[7] = y7, x[8] = y8, x[9] = y9, x[10] = y10, x[11] = y11;
    for (r = PLANT_NQ; r < ns; r++) {
        const int end = pl->row_start[r + 1];
        double s = 0.0;
        int k;
        for (k = pl->row_start[r]; k < end; k++) {
            s += pl->val[k] * z[pl->col[k]];
        }
        x[r] = s;
    }
}

static double plant_clip(const s6d_plant *p, double v)
{
    return v < p->v_min ? p->v_min : (v > p->v_max ? p->v_max : v);
}

/* u = κ [(V − V_b) − (h − h_0)] after moving leg i's PEA from v0 to v1 (docs/model.md §2 eq 11). */
static double plant_drive(s6d_plant *p, int i, double v0, double v1)
{
    if (p->hysteresis) {
        p->h[i] = plant_advance_h(p, p->h[i], v1 - v0);
        return p->kappa * ((v1 - p->v_bias) - (p->h[i] - p->h0));
    }
    return v1 - p->v_bias;
}

/* Amplifier off: the clipped command holds over the whole step (V and h jump at its start). */
static void plant_substeps_direct(s6d_plant *p, const s6d_plant_plan *pl, long n, const double *cmd)
{
    long k;
    int i;
    for (i = 0; i < PLANT_N; i++) {
        const double v1 = plant_clip(p, cmd[i]);
        p->u[i] = plant_drive(p, i, p->v[i], v1);
        p->v[i] = v1;
        p->lp[i] = v1;
    }
    for (k = 0; k < n; k++) {
        plant_product(p, pl, p->u);
    }
}

/* Amplifier on: per sub-step low-pass, slew limit, clip (docs/model.md §4), Bouc-Wen along the
 * monotone path, the drive held = the average of u at the sub-step's start and end. */
static void plant_substeps_amplifier(s6d_plant *p, const s6d_plant_plan *pl, long n, const double *cmd)
{
    double drive[PLANT_N];
    long k;
    int i;
    for (k = 0; k < n; k++) {
        for (i = 0; i < PLANT_N; i++) {
            const double c = plant_clip(p, cmd[i]);
            const double target = c + (p->lp[i] - c) * pl->a; /* low-pass, exact for the held command */
            const double v0 = p->v[i], d = pl->ds[i];
            double dv = target - v0, un;
            p->lp[i] = target;
            if (dv > d) { /* slew limit */
                dv = d;
            } else if (dv < -d) {
                dv = -d;
            }
            p->v[i] = plant_clip(p, v0 + dv);
            un = plant_drive(p, i, v0, p->v[i]);
            drive[i] = 0.5 * (p->u[i] + un);
            p->u[i] = un;
        }
        plant_product(p, pl, drive);
    }
}

/* The sensors' sample at the step's end: Q(scale ⊙ ((I + E) q + σ ⊙ n)). */
static void plant_measure(s6d_plant *p)
{
    double noise[PLANT_N];
    const double *n = NULL;
    int i, j;
    if (p->noise) {
        plant_next_noise(p, noise);
        n = noise;
    }
    for (i = 0; i < PLANT_N; i++) {
        double y = 0.0;
        for (j = 0; j < PLANT_N; j++) {
            y += p->mis[i * PLANT_N + j] * p->x[j];
        }
        p->out[i] = p->scale[i] * y + (n != NULL ? p->scaled_sigma[i] * n[i] : 0.0);
    }
    plant_quantise(p, p->out);
}

/* All n values finite? (x·0 is 0 for a finite x and NaN otherwise; two sums for speed.) */
static int plant_all_finite(const double *v, int n)
{
    double s0 = 0.0, s1 = 0.0;
    int i;
    for (i = 0; i + 1 < n; i += 2) {
        s0 += v[i] * 0.0;
        s1 += v[i + 1] * 0.0;
    }
    if (i < n) {
        s0 += v[i] * 0.0;
    }
    return s0 + s1 == 0.0;
}

/* Name the first non-finite state or output (nothing to name: S6D_OK). */
static int plant_check_finite(const s6d_plant *p, s6d_error *err)
{
    char b[32];
    int i;
    if (plant_all_finite(p->x, p->ns) && plant_all_finite(p->out, S6D_PLANT_OUTPUTS) &&
        plant_all_finite(p->h, PLANT_N) && plant_all_finite(p->u, PLANT_N)) {
        return S6D_OK;
    }
    for (i = 0; i < p->ns; i++) {
        if (!isfinite(p->x[i])) {
            if (i < PLANT_N) {
                plant_fail(err, "pose %s = %s", PLANT_AXIS[i], plant_num(b, sizeof b, p->x[i]));
            } else if (i < PLANT_NQ) {
                plant_fail(err, "velocity of %s = %s", PLANT_AXIS[i - PLANT_N], plant_num(b, sizeof b, p->x[i]));
            } else {
                plant_fail(err, "creep state of leg %d, lag %d = %s", (i - PLANT_NQ) / S6D_PLANT_CREEP_LAGS + 1,
                           (i - PLANT_NQ) % S6D_PLANT_CREEP_LAGS + 1, plant_num(b, sizeof b, p->x[i]));
            }
            return S6D_ERROR;
        }
    }
    for (i = 0; i < PLANT_N; i++) {
        if (!isfinite(p->out[i]) || !isfinite(p->out[2 * PLANT_N + i])) {
            if (!isfinite(p->out[i])) {
                plant_fail(err, "pose_meas %s = %s", PLANT_AXIS[i], plant_num(b, sizeof b, p->out[i]));
            } else {
                plant_fail(err, "delta_%d = %s", i + 1, plant_num(b, sizeof b, p->out[2 * PLANT_N + i]));
            }
            return S6D_ERROR;
        }
        if (!isfinite(p->h[i]) || !isfinite(p->u[i])) {
            plant_fail(err, "%s of leg %d = %s", isfinite(p->h[i]) ? "drive u" : "hysteresis h", i + 1,
                       plant_num(b, sizeof b, isfinite(p->h[i]) ? p->u[i] : p->h[i]));
            return S6D_ERROR;
        }
    }
    return S6D_OK;
}

static int plant_check_step(const double *volts, double h, s6d_error *err)
{
    char b[32];
    int i;
    for (i = 0; i < PLANT_N; i++) {
        if (!isfinite(volts[i])) {
            plant_fail(err, "leg %d voltage is not finite: %s", i + 1, plant_num(b, sizeof b, volts[i]));
            return S6D_ERROR;
        }
    }
    if (!(h > 0.0) || !isfinite(h)) {
        plant_fail(err, "step h = %s s must be finite and > 0", plant_num(b, sizeof b, h));
        return S6D_ERROR;
    }
    return S6D_OK;
}

S6D_API int s6d_plant_step(s6d_plant *p, const double volts[S6D_PLANT_AXES], double h, s6d_error *err)
{
    const s6d_plant_plan *pl;
    double cmd[PLANT_N];
    long n;
    if (plant_check_step(volts, h, err) != S6D_OK) {
        return S6D_ERROR;
    }
    memcpy(cmd, volts, sizeof cmd);
    pl = plant_plan(p, h, &n, err);
    if (pl == NULL) {
        return S6D_ERROR;
    }
    if (p->amplifier) {
        plant_substeps_amplifier(p, pl, n, cmd);
    } else {
        plant_substeps_direct(p, pl, n, cmd);
    }
    plant_measure(p);
    plant_pose_outputs(p);
    p->time += h;
    if (plant_check_finite(p, err) != S6D_OK) {
        /* name the overridden parameters too (what made the model blow up, docs/interfaces.md §1) */
        if (err != NULL) {
            char what[sizeof err->msg], extra[320];
            memcpy(what, err->msg, sizeof what);
            plant_overrides_text(&p->params, extra, sizeof extra);
            plant_fail(err, "%s%s", what, extra);
        }
        return S6D_ERROR;
    }
    return S6D_OK;
}

S6D_API const double *s6d_plant_outputs(const s6d_plant *p)
{
    return p->out;
}

/* ------------------------------------------------------------------ state fields */

/* One rule of fmus/adapters/state_records.py MODEL_RULES["StagePlant"]: the n values of
 * field `name` finite and inside lo … hi (NaN: no bound; RANGE_RTOL of the span allowed). */
static int plant_check_rule(const char *name, const double *v, size_t n, double lo, double hi, s6d_error *err)
{
    const double tol = 1e-9 * (isnan(lo) || isnan(hi) || fabs(hi - lo) < 1.0 ? 1.0 : fabs(hi - lo));
    char a[32], b[32], c[32];
    size_t i;
    for (i = 0; i < n; i++) {
        if (!isfinite(v[i])) {
            plant_fail(err, "StagePlant state: %s[%lu] = %s is not finite", name, (unsigned long)i,
                       plant_num(a, sizeof a, v[i]));
            return S6D_ERROR;
        }
        if ((!isnan(lo) && v[i] < lo - tol) || (!isnan(hi) && v[i] > hi + tol)) {
            plant_fail(err, "StagePlant state: %s[%lu] = %s lies outside %s \xe2\x80\xa6 %s", name, (unsigned long)i,
                       plant_num(a, sizeof a, v[i]), isnan(lo) ? "-inf" : plant_num(b, sizeof b, lo),
                       isnan(hi) ? "inf" : plant_num(c, sizeof c, hi));
            return S6D_ERROR;
        }
    }
    return S6D_OK;
}

/* A restored state the plant can continue from: the rules every kind shares (docs/limits.md §6). */
S6D_API int s6d_plant_check_state(const s6d_plant *p, s6d_error *err)
{
    const double none = NAN;
    if (p->noise_index < 0 || p->noise_index > S6D_PLANT_NOISE_BLOCK) {
        plant_fail(err, "plant state: noise_index must lie in 0 … %d, got %lld", S6D_PLANT_NOISE_BLOCK,
                   (long long)p->noise_index);
        return S6D_ERROR;
    }
    if (plant_check_rule("x", p->x, (size_t)p->ns, none, none, err) != S6D_OK ||
        plant_check_rule("lp", p->lp, PLANT_N, p->v_min, p->v_max, err) != S6D_OK ||
        plant_check_rule("v", p->v, PLANT_N, p->v_min, p->v_max, err) != S6D_OK ||
        plant_check_rule("h", p->h, PLANT_N, none, none, err) != S6D_OK ||
        plant_check_rule("u", p->u, PLANT_N, none, none, err) != S6D_OK ||
        plant_check_rule("time", &p->time, 1, 0.0, none, err) != S6D_OK ||
        plant_check_rule("outputs", p->out, S6D_PLANT_OUTPUTS, none, none, err) != S6D_OK ||
        plant_check_rule("noise_block", p->noise_block, (size_t)S6D_PLANT_NOISE_BLOCK * PLANT_N, none, none, err) !=
            S6D_OK) {
        return S6D_ERROR;
    }
    return S6D_OK;
}

static void plant_field(s6d_field *out, size_t cap, size_t *k, const char *name, s6d_type type, size_t count,
                        void *data)
{
    if (*k < cap) {
        out[*k].name = name;
        out[*k].type = type;
        out[*k].count = count;
        out[*k].data = data;
    }
    (*k)++;
}

S6D_API size_t s6d_plant_fields(s6d_plant *p, s6d_field *out, size_t cap)
{
    s6d_field rng[S6D_RNG_NFIELDS];
    size_t k = 0, i, nr;
    plant_field(out, cap, &k, "x", S6D_F64, (size_t)p->ns, p->x);
    plant_field(out, cap, &k, "lp", S6D_F64, PLANT_N, p->lp);
    plant_field(out, cap, &k, "v", S6D_F64, PLANT_N, p->v);
    plant_field(out, cap, &k, "h", S6D_F64, PLANT_N, p->h);
    plant_field(out, cap, &k, "u", S6D_F64, PLANT_N, p->u);
    plant_field(out, cap, &k, "time", S6D_F64, 1, &p->time);
    plant_field(out, cap, &k, "outputs", S6D_F64, S6D_PLANT_OUTPUTS, p->out);
    plant_field(out, cap, &k, "seed", S6D_U64, 1, &p->seed);
    nr = s6d_rng_fields(&p->rng, "rng", rng);
    for (i = 0; i < nr; i++) {
        plant_field(out, cap, &k, rng[i].name, rng[i].type, rng[i].count, rng[i].data);
    }
    plant_field(out, cap, &k, "noise_block", S6D_F64, (size_t)S6D_PLANT_NOISE_BLOCK * PLANT_N, p->noise_block);
    plant_field(out, cap, &k, "noise_index", S6D_I64, 1, &p->noise_index);
    return k;
}
