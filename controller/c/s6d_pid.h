/* Leg-space PI(D) baseline in C99: the twin of controller/pid.py (docs/model.md §5,
 * "PID baseline"), configured like the PID FMU (fmus/adapters/controllers.py).
 *
 * Six loops on the leg error e(k) = T (r(k) − q_meas(k)) (m), velocity form
 *     u(k) = clip(u(k−1) + k_i Ts e(k) + k_p (e(k) − e(k−1)), u_min, u_max)
 * (clipping u is its own anti-windup); u(−1) = V_bias, e(−1) = 0. The loop delay changes
 * only the tuning (the margins are kept for the loop with that many extra samples).
 *
 * Gains, chosen at s6d_pid_init as the Python adapter chooses them:
 * - k_i given (params.k_i differs from the defaults of s6d_pid_default_params, which are
 *   the margins-rule gains of the nominal loop): those gains, whatever the tuning;
 * - tuning S6D_PID_TUNING_PAPER: 2π·paper_hz / g_ii (any sample time and delay);
 * - tuning S6D_PID_TUNING_MARGINS: the gains the build computed for this design, sample time and
 *   loop delay (controller.margins.margins_tuning: python-control's FRD margins, not
 *   computable in C) — generated into s6d_pid_config.h by
 *   controller/codegen_pid_trajectory.py; a combination the build did not compute is
 *   refused with a message naming the command that generates it.
 */
#ifndef S6D_PID_H
#define S6D_PID_H

#include "s6d_common.h"

/* The FMU's `tuning` items (docs/interfaces.md §5). */
enum { S6D_PID_TUNING_MARGINS = 1, S6D_PID_TUNING_PAPER = 2 };
enum { S6D_PID_NFIELDS = 2 };       /* fields of s6d_pid_fields */
#define S6D_PID_STEP_TOLERANCE 1e-9 /* |h − Ts| / Ts a step may differ by (docs/interfaces.md §1) */

/* One design model: the parameter file ("" overrides) or it with a parameter_overrides text. */
typedef struct {
    const char *parameter_overrides; /* inline TOML it was generated for; "" = the file itself */
    double T[36];                    /* leg matrix, row-major: legs (m) per pose (m, rad), eq (7) */
    double V_bias;                   /* V: u(−1) */
    double u_min[6], u_max[6];       /* V: output clip */
    double k_i_paper[6];             /* V/(m s): the paper tuning */
} s6d_pid_design;

/* Margins-rule gains of one design at one sample time and loop delay. */
typedef struct {
    size_t design;             /* index into the generated S6D_PID_DESIGNS */
    double sample_time;        /* s */
    long loop_delay_samples;   /* extra samples of delay the margins were kept for */
    double k_i[6];             /* V/(m s) */
} s6d_pid_margins_gains;

/* What the PID FMU's parameters set (fmus/adapters/controllers.py::PID). */
typedef struct {
    double sample_time;               /* s, > 0: Ts of k_i Ts and the only step accepted */
    int tuning;                       /* S6D_PID_TUNING_MARGINS or S6D_PID_TUNING_PAPER */
    long loop_delay_samples;          /* >= 0 */
    double k_i[6];                    /* V/(m s), >= 0: k_i_1 … k_i_6 (defaults: use the tuning) */
    double k_p[6];                    /* V/m, >= 0 (default 0: integral-only; no FMU parameter) */
    const char *parameter_overrides;  /* NULL or "": the parameter file; else a generated text */
} s6d_pid_params;

typedef struct {
    /* configuration, rebuilt from the parameters at s6d_pid_init */
    double T[36];
    double k_i[6], k_p[6], kiTs[6]; /* kiTs = k_i · Ts, as the Python precomputes it */
    double u_min[6], u_max[6];
    double V_bias, sample_time;
    int use_p;                      /* any k_p != 0 */
    /* state (s6d_pid_fields) */
    double u[6];                    /* u(k−1), V: also the output between steps */
    double e_prev[6];               /* e(k−1), m */
} s6d_pid;

/* The FMU's defaults: the file's sample time, margins tuning, no delay, k_i = the margins
 * gains of the nominal loop, k_p = 0, no overrides. */
S6D_API void s6d_pid_default_params(s6d_pid_params *p);

/* Checks the parameters, picks the gains (see above), then s6d_pid_reset. On S6D_ERROR
 * `err` names the parameter and its value and *pid is unusable. */
S6D_API int s6d_pid_init(s6d_pid *pid, const s6d_pid_params *p, s6d_error *err);

/* Home: u = V_bias on every leg, no previous error. */
S6D_API void s6d_pid_reset(s6d_pid *pid);

/* S6D_OK when the communication step h equals the sample time to S6D_PID_STEP_TOLERANCE. */
S6D_API int s6d_pid_check_step(const s6d_pid *pid, double h, s6d_error *err);

/* r(t_k), q_meas(t_k) (task space, SI, pose order) → the six volts u for [t_k, t_k+1),
 * also kept in pid->u. A non-finite input is refused (S6D_ERROR, state untouched). */
S6D_API int s6d_pid_step(s6d_pid *pid, const double r[6], const double q[6], double u[6], s6d_error *err);

/* The state as S6D_PID_NFIELDS fields into out: "u" (6 F64), "e_prev" (6 F64). */
S6D_API size_t s6d_pid_fields(s6d_pid *pid, s6d_field *out);

#endif /* S6D_PID_H */
