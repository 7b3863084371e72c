/* The Trajectory FMU's native model: the C reference source (controller/c/s6d_trajectory.h)
 * behind the native hooks (s6d_native.h), with the Python adapter's variables
 * (Trajectory_vars.h; fmus/adapters/trajectory.py).
 *
 * Spec docs/model.md §6; docs/interfaces.md §1, §2. The reference starts at fmi2SetupExperiment's
 * start time t0; the output after the step to t is r(t + L·h) on the grid of the first
 * step h (s6d_trajectory_output, the adapter's rule). With lead_samples > 0 every step
 * must equal sample_time. reference_csv is read once, at initialisation, from the path as
 * given (a relative path from the process's working directory, as the Python adapter
 * opens it). The state records are the adapter's: start_s, step_s; with scenario 0 also
 * the table (table_times, table_poses), from which a restored state's reference is built
 * (the file is not read again: docs/limits.md §6).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "Trajectory_vars.h"
#include "s6d_native.h"
#include "s6d_trajectory.h"

typedef struct {
    s6d_trajectory tr;
    double r[6]; /* the outputs of the last build or step, for publish */
} trajfmu_model;

static size_t trajfmu_size(void)
{
    return sizeof(trajfmu_model);
}

static void trajfmu_params(const s6d_table *t, s6d_trajectory_params *p)
{
    const double *v = t->num;
    s6d_trajectory_default_params(p);
    p->scenario = (int)v[S6D_VR_scenario];
    p->reference_csv = t->str[S6D_VR_reference_csv];
    p->amplitude_scale = v[S6D_VR_amplitude_scale];
    p->frequency_scale = v[S6D_VR_frequency_scale];
    memcpy(p->centre, &v[S6D_VR_x_centre], sizeof p->centre);
    p->lead_samples = (long)v[S6D_VR_lead_samples];
    p->sample_time = v[S6D_VR_sample_time];
    p->ramp_in_s = v[S6D_VR_ramp_in_s];
}

/* A record's f64 items into a new array (NULL: missing, not rank-1 f64 of `count`, or no memory). */
static double *trajfmu_array(const s6d_state_records *r, const char *name, size_t count, s6d_error *err)
{
    const s6d_record *rec = s6d_state_find(r, name);
    uint64_t dims[1] = {count};
    double *out;
    if (rec == NULL) {
        snprintf(err->msg, sizeof err->msg, "state record %s is missing", name);
        return NULL;
    }
    if (!s6d_record_is(rec, S6D_REC_F64, 1, dims, err->msg, sizeof err->msg)) {
        return NULL;
    }
    out = malloc((count ? count : 1) * sizeof *out);
    if (out == NULL) {
        snprintf(err->msg, sizeof err->msg, "out of memory for state record %s", name);
        return NULL;
    }
    for (size_t k = 0; k < count; ++k) {
        out[k] = s6d_record_f64(rec, k);
    }
    return out;
}

/* A restored state's model: scenario 0's table from its records table_times / table_poses,
 * checked as a file's rows are (s6d_csvref_adopt), never from the file, which may have
 * changed or gone since the state was taken. */
static int trajfmu_build_state(void *alg, const s6d_table *t, double start_time, const s6d_state_records *r,
                               s6d_error *err)
{
    trajfmu_model *m = alg;
    s6d_trajectory_params p;
    s6d_csvref table = {0, NULL, NULL};
    const s6d_record *times = s6d_state_find(r, "model.table_times");
    trajfmu_params(t, &p);
    if (p.scenario == 0) {
        size_t n = times != NULL && times->ndim == 1 && times->dims[0] <= (uint64_t)S6D_CSVREF_MAX_ROWS
                       ? (size_t)times->dims[0] : 0;
        double *tv = trajfmu_array(r, "model.table_times", n, err), *pv = NULL;
        if (tv == NULL || (pv = trajfmu_array(r, "model.table_poses", 6 * n, err)) == NULL) {
            free(tv);
            return S6D_ERROR;
        }
        if (s6d_csvref_adopt(&table, tv, pv, n, "Trajectory state: model.table", err) != S6D_OK) {
            return S6D_ERROR;
        }
    }
    if (s6d_trajectory_init_table(&m->tr, &p, &table, err) != S6D_OK) {
        s6d_error_prefix(err, "Trajectory: ");
        return S6D_ERROR;
    }
    s6d_trajectory_start(&m->tr, start_time);
    s6d_trajectory_output(&m->tr, start_time, m->r);
    return S6D_OK;
}

static int trajfmu_build(void *alg, const s6d_table *t, double start_time, s6d_error *err)
{
    trajfmu_model *m = alg;
    s6d_trajectory_params p;
    trajfmu_params(t, &p);
    if (s6d_trajectory_init(&m->tr, &p, err) != S6D_OK) {
        s6d_error_prefix(err, "Trajectory: ");
        return S6D_ERROR;
    }
    s6d_trajectory_start(&m->tr, start_time);
    s6d_trajectory_output(&m->tr, start_time, m->r);
    return S6D_OK;
}

static void trajfmu_release(void *alg)
{
    s6d_trajectory_free(&((trajfmu_model *)alg)->tr);
}

static void trajfmu_publish(void *alg, s6d_table *t, long long steps)
{
    (void)steps;
    memcpy(&t->num[S6D_VR_x_ref], ((const trajfmu_model *)alg)->r, 6 * sizeof(double));
}

/* The first step's rule at every step (docs/interfaces.md §1); the grid keeps the first h. */
static int trajfmu_step(void *alg, s6d_table *t, double time, double h, long long steps, s6d_error *err)
{
    trajfmu_model *m = alg;
    const double grid_h = m->tr.h;
    (void)t;
    if (s6d_trajectory_first_step(&m->tr, h, err) != S6D_OK) {
        s6d_error_prefix(err, "Trajectory: ");
        return S6D_ERROR;
    }
    if (steps > 0) {
        m->tr.h = grid_h;
    }
    s6d_trajectory_output(&m->tr, time + h, m->r);
    return S6D_OK;
}

/* The Python adapter's snapshot names: start_s (t0), step_s (the first step; 0 before it). */
static size_t trajfmu_fields(void *alg, s6d_field *out, size_t cap)
{
    s6d_field f[S6D_TRAJ_NFIELDS];
    size_t n = s6d_trajectory_fields(&((trajfmu_model *)alg)->tr, f);
    f[0].name = "start_s";
    f[1].name = "step_s";
    for (size_t i = 0; i < n && i < cap; ++i) {
        out[i] = f[i];
    }
    return n;
}

static int trajfmu_check_state(void *alg, s6d_error *err)
{
    const s6d_trajectory *tr = &((const trajfmu_model *)alg)->tr;
    if (!isfinite(tr->t0) || !isfinite(tr->h) || tr->h < 0.0) {
        snprintf(err->msg, sizeof err->msg, "Trajectory state: start_s must be finite and step_s finite and >= 0");
        return S6D_ERROR;
    }
    return S6D_OK;
}

S6D_MODEL_CLASS s6d_native_class S6D_NATIVE_MODEL = {
    S6D_VARS, S6D_NVARS, trajfmu_size, trajfmu_build, trajfmu_release, trajfmu_publish, trajfmu_step, trajfmu_fields,
    trajfmu_check_state, trajfmu_build_state,
};

typedef char trajfmu_refs_are_contiguous[(S6D_VR_z_ref - S6D_VR_x_ref + 1 == 6) ? 1 : -1];
typedef char trajfmu_centre_is_contiguous[(S6D_VR_z_centre - S6D_VR_x_centre + 1 == 6) ? 1 : -1];
