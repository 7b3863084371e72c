/* The simulated stage in C: amplifiers → Bouc-Wen PEAs → creep → linear dynamics → sensors,
 * the twin of plant_model.plant.StagePlant (docs/model.md §1, §2, §4; docs/interfaces.md §1, §4, §5).
 *
 * Per leg the structure is driven by u_i = κ [(V_i − V_b) − (h_i − h_0)] (hysteresis on;
 * V_i − V_b off) through the creep operator 1 + Σ w_j/(τ_j s + 1) (creep on). A step of
 * length h holds the commanded voltages over [t, t + h), cut into n = ceil(h/max_substep_s)
 * equal sub-steps; per sub-step: amplifier (low-pass, slew limit, clip), Bouc-Wen exact
 * along the monotone voltage path, the drive held over the sub-step = the average of u at
 * its start and end (amplifier on; off: the held command's u), and the exact ZOH of the
 * structure + creep block. At the step's end the sensors sample the pose (misalignment,
 * noise of σ per output sample, quantiser about home).
 *
 * Memory: s6d_plant is the caller's (≈ 230 kB, no allocation anywhere). The plan of the
 * sub-step max_substep_s is made at initialisation and kept; a step whose sub-step length
 * h / ceil(h / max_substep_s) is another computes its plan (one matrix exponential of a
 * fixed-size matrix: bounded cost, docs/worst-case.md §3) inside the step into one of
 * the other S6D_PLANT_PLANS − 1 cached slots. Constants of the parameter file come from the generated header
 * s6d_plant_config.h (plant_model.codegen.write_plant_header).
 */
#ifndef S6D_PLANT_H
#define S6D_PLANT_H

#include <stddef.h>
#include <stdint.h>

#include "s6d_common.h"
#include "s6d_linalg.h"
#include "s6d_plant_config.h"
#include "s6d_rng.h"

/* 6 pose coordinates (x, y, α, θx, θy, z) and 6 legs (docs/model.md §0). */
#define S6D_PLANT_AXES 6
/* Linear states: [q; q'] (12) and the creep lags, leg-major (creep_state_space). */
#define S6D_PLANT_NS_MAX (2 * S6D_PLANT_AXES + S6D_PLANT_AXES * S6D_PLANT_CREEP_LAGS)
#define S6D_PLANT_NZ_MAX (S6D_PLANT_NS_MAX + S6D_PLANT_AXES)
/* Outputs: measured pose, true pose, leg elongations (the FMU's order). */
#define S6D_PLANT_OUTPUTS (3 * S6D_PLANT_AXES)
/* Cached step plans (one per step length in use). */
#define S6D_PLANT_PLANS 4
/* Documented limits (docs/interfaces.md §1): sub-steps per step, and max_substep_s's minimum. */
#define S6D_PLANT_MAX_SUBSTEPS 1000000
#define S6D_PLANT_MIN_SUBSTEP_S 1e-7

/* ------------------------------------------------------------------ parameters */

typedef enum { S6D_PK_FLOAT = 1, S6D_PK_FLOATS = 2, S6D_PK_INT = 3, S6D_PK_BOOL = 4 } s6d_param_kind;
typedef enum { S6D_PR_ANY = 0, S6D_PR_POSITIVE = 1, S6D_PR_NONNEG = 2, S6D_PR_OPEN_UNIT = 3 } s6d_param_rule;

/* One entry of the parameter file (generated name table): offset into s6d_plant_params,
 * or −1 for an entry the plant does not use (validated, then ignored). */
typedef struct {
    const char *name;
    int kind;      /* s6d_param_kind */
    int rule;      /* s6d_param_rule, per element */
    size_t length; /* 1, or the vector's length */
    long offset;
} s6d_param_entry;

/* The parameter file's values (generated initialiser). */
S6D_API void s6d_plant_params_default(s6d_plant_params *params);

/* Validate like plant_model.parameters: each entry's rule (finite; > 0, >= 0 or in (0, 1);
 * integers, booleans), V_min < V_max, V_min <= V_bias <= V_max, quant_bits <= 52, and
 * max_substep_s >= S6D_PLANT_MIN_SUBSTEP_S. */
S6D_API int s6d_plant_params_check(const s6d_plant_params *params, s6d_error *err);

/* Apply the FMU's parameter_overrides text (docs/interfaces.md §5): one `name = value` per
 * line, value a number, a list `[n1, n2, …]` or true/false; `#` comments and blank lines.
 * Names are the parameter file's (any entry; the plant ignores the others). On any error
 * (line and text named) params is left unchanged. NULL or "" is no override. */
S6D_API int s6d_plant_apply_overrides(s6d_plant_params *params, const char *text, s6d_error *err);

/* Copy entry `name`'s value(s) as doubles into out (cap elements); returns the entry's
 * length, or 0 for an unknown or non-plant name. */
S6D_API size_t s6d_plant_param_get(const s6d_plant_params *params, const char *name, double *out, size_t cap);

/* The name table (S6D_PLANT_PARAM_COUNT entries). */
S6D_API const s6d_param_entry *s6d_plant_param_table(void);

/* ------------------------------------------------------------------ model */

/* Everything a sub-step of one length dt needs: low-pass factor, slew per sub-step and the
 * fused ZOH [Ad | Bd] (ns × (ns + 6)): its structure rows ([q; q'], 12) dense by columns,
 * its creep rows in compressed rows (exact zeros skipped: two entries each). */
typedef struct {
    double dt; /* the sub-step length this plan is for; 0: empty slot */
    double a, ds[S6D_PLANT_AXES];
    double dense[S6D_PLANT_NZ_MAX * 2 * S6D_PLANT_AXES]; /* column j: dense[j·12 … j·12 + 11] */
    int row_start[S6D_PLANT_NS_MAX + 1];
    uint16_t col[S6D_PLANT_NS_MAX * S6D_PLANT_NZ_MAX];
    double val[S6D_PLANT_NS_MAX * S6D_PLANT_NZ_MAX];
} s6d_plant_plan;

typedef struct {
    s6d_plant_params params;
    /* constants derived at initialisation (not state) */
    int ns; /* linear states: 12, or 12 + 6·lags with creep */
    int hysteresis, creep, amplifier, noise, quantisation;
    double v_min, v_max, v_bias, kappa, h0, two_pi_fc, slew[S6D_PLANT_AXES];
    double bw_alpha, bw_lam[4], bw_al[4]; /* λ and α/λ for (sgn dV, sgn h) = ++, +−, −+, −− */
    double T[S6D_PLANT_AXES * S6D_PLANT_AXES];
    double A[S6D_PLANT_NS_MAX * S6D_PLANT_NS_MAX], B[S6D_PLANT_NS_MAX * S6D_PLANT_AXES];
    double mis[S6D_PLANT_AXES * S6D_PLANT_AXES], sigma[S6D_PLANT_AXES];
    double scale[S6D_PLANT_AXES], scaled_sigma[S6D_PLANT_AXES], lsb[S6D_PLANT_AXES];
    double code_min, code_max;
    s6d_plant_plan plans[S6D_PLANT_PLANS];
    int next_plan;
    /* scratch of the plan computation and of the products */
    double blk[S6D_PLANT_NZ_MAX * S6D_PLANT_NZ_MAX], E[S6D_PLANT_NZ_MAX * S6D_PLANT_NZ_MAX];
    double work[S6D_LINALG_EXPM_WORK(S6D_PLANT_NZ_MAX)];
    size_t piv[S6D_PLANT_NZ_MAX];
    double z[S6D_PLANT_NZ_MAX], xn[S6D_PLANT_NS_MAX];
    /* state (s6d_plant_fields) */
    double x[S6D_PLANT_NS_MAX];
    double lp[S6D_PLANT_AXES], v[S6D_PLANT_AXES], h[S6D_PLANT_AXES], u[S6D_PLANT_AXES];
    double time;
    double out[S6D_PLANT_OUTPUTS];
    uint64_t seed;
    s6d_pcg64 rng;
    double noise_block[S6D_PLANT_NOISE_BLOCK * S6D_PLANT_AXES];
    int64_t noise_index;
} s6d_plant;

/* sizeof(s6d_plant) and sizeof(s6d_plant_params), for hosts that allocate blindly. */
S6D_API size_t s6d_plant_size(void);
S6D_API size_t s6d_plant_params_size(void);

/* Build the plant from params (checked; the parameters it copies) and reset it with
 * `seed`. Refuses parameters whose discrete model at max_substep_s is not finite or whose
 * structure matrix has spectral radius >= 1, naming the overridden parameters. */
S6D_API int s6d_plant_init(s6d_plant *p, const s6d_plant_params *params, uint64_t seed, s6d_error *err);

/* Back to home at t = 0 (PEAs at V_b, h = h_0, creep settled), noise stream from `seed`;
 * draws the measurement at t0. */
S6D_API void s6d_plant_reset(s6d_plant *p, uint64_t seed);

/* Apply volts (held) over [t, t + h): StagePlant.step. Refuses a non-finite voltage, a
 * non-finite or non-positive h and a step of more than S6D_PLANT_MAX_SUBSTEPS sub-steps
 * (the plant unchanged); after the step, a non-finite state or output is an error naming
 * the first such quantity. */
S6D_API int s6d_plant_step(s6d_plant *p, const double volts[S6D_PLANT_AXES], double h, s6d_error *err);

/* Current outputs: measured pose (6), true pose (6), leg elongations (6). */
S6D_API const double *s6d_plant_outputs(const s6d_plant *p);

/* The mutable state, in a fixed order, as fields (s6d_common.h): "x" (ns), "lp", "v",
 * "h", "u" (6 each), "time", "outputs" (18), "seed", "rng" (4 words), "noise_block"
 * (NOISE_BLOCK·6), "noise_index". Returns the number of fields (written up to cap). */
S6D_API size_t s6d_plant_fields(s6d_plant *p, s6d_field *out, size_t cap);

/* A state loaded through the fields that the plant cannot continue from (noise_index
 * outside 0 … NOISE_BLOCK) is refused with a message (docs/interfaces.md §5). */
S6D_API int s6d_plant_check_state(const s6d_plant *p, s6d_error *err);

#endif /* S6D_PLANT_H */
