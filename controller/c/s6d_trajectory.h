/* Reference source in C99: the twin of controller/catalogue.py and references.py as the Trajectory FMU
 * uses it (fmus/adapters/trajectory.py; docs/model.md §0, §6; docs/interfaces.md §2, §3).
 *
 * r(t) = centre + amplitude_scale · base(frequency_scale · t), base = experiment Ek of
 * docs/model.md §6 (scenario k = 1 … 10, every constant from the generated
 * s6d_trajectory_config.h) or a CSV file (scenario 0). With lead L the output at step k is
 * r(t_0 + (k + L)·h) (docs/interfaces.md §2).
 *
 * The CSV file is read and checked by s6d_trajectory_init only, never in a step
 * (s6d_csvref.h: checks, limits, interpolation, the memory it takes).
 */
#ifndef S6D_TRAJECTORY_H
#define S6D_TRAJECTORY_H

#include "s6d_common.h"
#include "s6d_csvref.h"

#define S6D_TRAJ_GRID_TOLERANCE 1e-6    /* of a step: on the grid t_0 + k·h (fmus/adapters/trajectory.py) */
#define S6D_TRAJ_STEP_TOLERANCE 1e-9    /* |h − Ts| / Ts allowed with lead > 0 (docs/interfaces.md §1) */
#define S6D_TRAJ_MAX_SCENARIO 10

enum { S6D_TRAJ_NFIELDS = 4 }; /* most fields of s6d_trajectory_fields (2 without a CSV table) */

/* What the Trajectory FMU's parameters set. */
typedef struct {
    int scenario;              /* 0 = CSV reference_csv, k = experiment Ek (1 … 10) */
    const char *reference_csv; /* path of the CSV file (scenario 0) */
    double amplitude_scale;    /* finite: scales the reference about its centre */
    double frequency_scale;    /* finite, > 0: speeds the reference up */
    double centre[6];          /* finite, SI: added to the reference */
    long lead_samples;         /* L >= 0 */
    double sample_time;        /* s, > 0: the sample the lead counts in */
    double ramp_in_s;          /* s, >= 0: blend in from home over this time (0: off) */
} s6d_trajectory_params;

typedef struct {
    /* configuration, rebuilt from the parameters at s6d_trajectory_init */
    int scenario;
    int identity;              /* amplitude 1, frequency 1, centre 0: base itself */
    double amplitude_scale, frequency_scale, centre[6];
    long lead_samples;
    double sample_time;
    double ramp_in_s;
    s6d_csvref csv;            /* scenario 0: the samples (allocated at init) */
    /* state (s6d_trajectory_fields) */
    double t0;                 /* start time (fmi2SetupExperiment) */
    double h;                  /* communication step seen at the first step; 0 before it */
} s6d_trajectory;

/* The FMU's defaults: scenario 5 (E5 XY circle), no scaling, no offset, no lead, the
 * file's sample time, no CSV. */
S6D_API void s6d_trajectory_default_params(s6d_trajectory_params *p);

/* Checks the parameters and, for scenario 0, reads and checks the CSV file; t0 = 0, h
 * unknown. On S6D_ERROR `err` says why (for a CSV: file, data row, column) and nothing is
 * left allocated. */
S6D_API int s6d_trajectory_init(s6d_trajectory *tr, const s6d_trajectory_params *p, s6d_error *err);

/* s6d_trajectory_init with scenario 0's samples taken from `table` (owned from here on, a
 * restored state's: s6d_csvref_adopt checked them) instead of reading reference_csv. */
S6D_API int s6d_trajectory_init_table(s6d_trajectory *tr, const s6d_trajectory_params *p, s6d_csvref *table,
                                      s6d_error *err);

/* Releases the CSV samples (safe on a failed or freed trajectory). */
S6D_API void s6d_trajectory_free(s6d_trajectory *tr);

/* fmi2SetupExperiment / fmi2Reset: start time t0, step unknown again. */
S6D_API void s6d_trajectory_start(s6d_trajectory *tr, double t0);

/* The first doStep's step h: refused when the lead is > 0 and h differs from sample_time
 * by more than S6D_TRAJ_STEP_TOLERANCE (relative); kept for the grid of the outputs. */
S6D_API int s6d_trajectory_first_step(s6d_trajectory *tr, double h, s6d_error *err);

/* r(t) without lead: centre + amplitude_scale · base(frequency_scale · t). The one place
 * the reference is evaluated (a ramp-in from the initial pose would be applied here). */
S6D_API void s6d_trajectory_reference(const s6d_trajectory *tr, double t, double r[6]);

/* The output at step k: r(t0 + (k + L)·h), h the first step's (sample_time before it). */
S6D_API void s6d_trajectory_at_step(const s6d_trajectory *tr, long long k, double r[6]);

/* The output at communication point t (the FMU's rule): on the grid t0 + k·h (within
 * S6D_TRAJ_GRID_TOLERANCE·h) the step-k output, off it r(t + L·h). */
S6D_API void s6d_trajectory_output(const s6d_trajectory *tr, double t, double r[6]);

/* The state as fields into out (returns their number): "t0" (1 F64), "h" (1 F64), and for
 * scenario 0 the CSV table, "table_times" (n F64) and "table_poses" (6 n F64): a restored
 * state carries its table (the file may have changed or gone since). */
S6D_API size_t s6d_trajectory_fields(s6d_trajectory *tr, s6d_field *out);

#endif /* S6D_TRAJECTORY_H */
