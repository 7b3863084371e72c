/* The DMPC of the 6-DOF stage in C: the twin of controller.dmpc.DMPC (docs/model.md §5,
 * paper eqs 13-20 corrected; docs/interfaces.md §2 preview, §3 scaling, §5 outputs and state).
 *
 * The design (observer, prediction matrices, leg transform) comes from a header the
 * Python library generates at build time (controller.codegen): s6d_dmpc_config.h fixes
 * Np, Nc, loop_delay_samples and the largest preview S6D_DMPC_L_MAX. At initialisation
 * the instance takes r_w, the voltage and move bounds and the preview L <= L_max,
 * computes its gains for that r_w, and deep-copies OSQP's generated solver into its own
 * memory (s6d_dmpc_osqp.c), so instances share nothing mutable.
 *
 * The tracking extensions (docs/tracking.md): the reference feedforward and the learning
 * across periods are run-time settings, the tracking weights are generated into the
 * weighted tables (s6d_dmpc_QPhi, s6d_dmpc_PhiTQPhi).
 *
 * One step (s6d_dmpc_step) at sample k takes the led reference r(t_k + L Ts) and the
 * measured pose q_meas(t_k) (task space, SI) and returns the six voltages for
 * [t_k, t_k+1): u(k) = u(k-1) + Δu(k) (receding horizon, eq 20). No allocation, no
 * global state; the instance is caller-owned (s6d_dmpc_size() bytes: 68.8 kB with the
 * parameter file's design and L_max = 10, 43 kB of it OSQP's copy).
 *
 * The instance holds pointers into itself (the OSQP copy): never copy it byte-wise;
 * save and restore its state through s6d_dmpc_fields().
 */
#ifndef S6D_DMPC_H
#define S6D_DMPC_H

#include <stdint.h>

#include "s6d_common.h"
#include "s6d_dmpc_config.h"

/* solver_status codes (docs/interfaces.md §5) */
enum {
    S6D_DMPC_FAST = 0,       /* unconstrained optimum feasible over the horizon: used as is */
    S6D_DMPC_SOLVED = 1,     /* OSQP solved */
    S6D_DMPC_INACCURATE = 2, /* the budget cfg.max_iter ran out: the last iterate's first move, clipped */
    S6D_DMPC_FAILED = 3      /* OSQP failed: u(k-1) held */
};

#define S6D_DMPC_WINDOW_MAX (6 * (S6D_DMPC_L_MAX + 1))
#define S6D_DMPC_OSQP_ARENA_DOUBLES ((S6D_DMPC_OSQP_ARENA_BYTES + 7) / 8)
#define S6D_DMPC_N_FIELDS 14
#define S6D_DMPC_LEARN_MAX (6 * S6D_DMPC_LEARN_N_MAX)

/* Runtime settings (the FMU's parameters). s6d_dmpc_default_config() gives the
 * generation-time values. */
typedef struct {
    double r_w;           /* move weight of J (µm/V scaling), > 0 */
    double u_min[6];      /* absolute voltage bounds, V: u_min < u_max, */
    double u_max[6];      /* with V_bias inside (the home command) */
    double du_max[6];     /* |Δu| bound per sample, V, > 0 */
    int preview_samples;  /* L, 0 <= L <= S6D_DMPC_L_MAX (docs/interfaces.md §2) */
    int force_qp;         /* 1: solve the QP at every step (benchmarks, cross-checks) */
    int max_iter;         /* OSQP iteration budget per step, >= 1 (docs/worst-case.md §2) */
    int reference_feedforward; /* 1: the reference's moves over the preview feed forward (docs/tracking.md §1) */
    int learning_period;  /* learning across periods: period in samples, 0 = off; else
                             L + m < N <= S6D_DMPC_LEARN_N_MAX (docs/tracking.md §3) */
    double learning_gain; /* γ, 0 < γ < 2 */
    int learning_q_halfwidth; /* m: the Q filter's half-width, 0 … S6D_DMPC_LEARN_M_MAX */
} s6d_dmpc_config;

typedef struct {
    /* ---- set at s6d_dmpc_init, constant afterwards ---- */
    s6d_dmpc_config cfg;
    int L;                                         /* cfg.preview_samples */
    double K_x[S6D_DMPC_NDU][S6D_DMPC_NX];         /* (ΦᵀΦ + r_w I)⁻¹ Φᵀ F */
    double K_w[S6D_DMPC_NDU][S6D_DMPC_WINDOW_MAX]; /* (ΦᵀΦ + r_w I)⁻¹ Φᵀ Π (I ⊗ sT) */
    double neg_P[S6D_DMPC_NDU][S6D_DMPC_NDU];      /* −2 (ΦᵀΦ + r_w I): q = −P ΔU_unc */
    double mid[6], half[6];                        /* (u_max ± u_min) / 2 */
    /* the step's matrices transposed, for s6d_linalg_dot_cols: M_ξ, M_u, L_q, C_m, K_x, K_w */
    double M_xi_t[S6D_DMPC_NXI][S6D_DMPC_NXI], M_u_t[6][S6D_DMPC_NXI], L_q_t[6][S6D_DMPC_NXI];
    double C_m_t[S6D_DMPC_NM][6], K_x_t[S6D_DMPC_NX][S6D_DMPC_NDU];
    double K_w_t[S6D_DMPC_WINDOW_MAX][S6D_DMPC_NDU];
    double taps[2 * S6D_DMPC_LEARN_M_MAX + 1];     /* the learning's Q filter */

    /* ---- state: what s6d_dmpc_fields lists (the Python DMPC's snapshot keys) ---- */
    double xi[S6D_DMPC_NXI];           /* ξ̂(k|k) = [x̂_m; d̂] */
    double u_prev[6];                  /* u(k), V */
    int64_t preview_count;             /* references held, 0 … L+1 */
    double preview[S6D_DMPC_WINDOW_MAX]; /* r(t_k) … r(t_k+L), oldest first, SI */
    double du[S6D_DMPC_NDU];           /* last ΔU (the OSQP warm start, shifted) */
    double y[2 * S6D_DMPC_NDU];        /* last OSQP dual (0 after a fast step) */
    int64_t status[3];                 /* solver_status, qp_iterations, bound_active */
    double rho;                        /* the rho the next OSQP solve starts from */
    int64_t learn_phase;               /* k mod N */
    int64_t learn_seen;                /* samples seen, saturating at N (the first period is not learned) */
    double learn_c[S6D_DMPC_LEARN_MAX]; /* correction c(n), N × 6, SI */
    double learn_v[S6D_DMPC_LEARN_MAX]; /* c(n) + γ e of the latest sample at phase n */

    /* ---- scratch of one step ---- */
    double xi_new[S6D_DMPC_NXI], x[S6D_DMPC_NX], du_new[S6D_DMPC_NDU];
    double q[S6D_DMPC_NDU], l[2 * S6D_DMPC_NDU], u[2 * S6D_DMPC_NDU], x0[S6D_DMPC_NDU];
    double qp_x[S6D_DMPC_NDU], qp_y[2 * S6D_DMPC_NDU];
    double dropped[6];
    int64_t undo_count;

    /* ---- this instance's copy of OSQP's generated solver (s6d_dmpc_osqp.c) ---- */
    void *osqp;        /* its OSQPSolver, inside osqp_arena */
    size_t osqp_used;  /* bytes of osqp_arena in use */
    double osqp_arena[S6D_DMPC_OSQP_ARENA_DOUBLES];
} s6d_dmpc;

/* sizeof(s6d_dmpc), for callers that allocate it elsewhere (ctypes, FMI glue). */
S6D_API size_t s6d_dmpc_size(void);

/* The generation-time defaults of every runtime setting. */
S6D_API void s6d_dmpc_default_config(s6d_dmpc_config *cfg);

/* Validate cfg, copy OSQP's template, compute the gains for cfg->r_w (Cholesky of
 * ΦᵀΦ + r_w I), update OSQP's P for that r_w (refactorisation) and reset. */
S6D_API int s6d_dmpc_init(s6d_dmpc *d, const s6d_dmpc_config *cfg, s6d_error *err);

/* Back to home: ξ̂ = 0, u(k−1) = V_bias, empty preview, no warm start, nominal rho. */
S6D_API void s6d_dmpc_reset(s6d_dmpc *d);

/* The command before the first step (every leg at V_bias). */
S6D_API void s6d_dmpc_initial_output(double V[6]);

/* One sample: reference_pose r(t_k + L Ts), measured_pose q_meas(t_k) (SI) -> V (6).
 * S6D_ERROR (state untouched) when an input is not finite or the prediction overflows. */
S6D_API int s6d_dmpc_step(s6d_dmpc *d, const double reference_pose[6], const double measured_pose[6],
                          double V[6], s6d_error *err);

/* The last step's solver_status (0…3), qp_iterations and bound_active (0/1). */
S6D_API void s6d_dmpc_status(const s6d_dmpc *d, int *solver_status, int *qp_iterations, int *bound_active);

/* The mutable state, in a fixed order: xi, u_prev, preview_count, preview (6(L+1)), du,
 * y, status, rho, learning_phase, learning_seen, learning_c, learning_v (6 max(N, 1)
 * each). Writes min(cap, S6D_DMPC_N_FIELDS) entries; returns S6D_DMPC_N_FIELDS.
 * Restoring every field's bytes makes the following steps bit-identical. */
S6D_API size_t s6d_dmpc_fields(s6d_dmpc *d, s6d_field *out, size_t cap);

/* Check a state written through the fields (count in 0…L+1, finite values, rho > 0). */
S6D_API int s6d_dmpc_check_state(const s6d_dmpc *d, s6d_error *err);

#endif /* S6D_DMPC_H */
