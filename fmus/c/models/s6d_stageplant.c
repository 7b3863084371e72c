/* The StagePlant FMU's native model: the C plant (plant_model/c/s6d_plant.h) behind the
 * native hooks (s6d_native.h), with the Python adapter's variables (StagePlant_vars.h).
 *
 * Parameters as fmus/adapters/stage_plant.py takes them: the parameter file's values,
 * then `parameter_overrides` (numeric `name = value` / `name = [values]` lines), then the
 * six realism switches; `seed` seeds the sensor noise (docs/interfaces.md §4). Any positive
 * step (docs/interfaces.md §1); the outputs are checked finite after every step.
 */
#include <string.h>

#include "StagePlant_vars.h"
#include "s6d_native.h"
#include "s6d_plant.h"

static size_t stageplant_size(void)
{
    return sizeof(s6d_plant);
}

static int stageplant_build(void *alg, const s6d_table *t, double start_time, s6d_error *err)
{
    (void)start_time;
    s6d_plant_params params;
    s6d_plant_params_default(&params);
    if (s6d_plant_apply_overrides(&params, t->str[S6D_VR_parameter_overrides], err) != S6D_OK) {
        return S6D_ERROR;
    }
    params.hysteresis = t->num[S6D_VR_hysteresis] != 0;
    params.creep = t->num[S6D_VR_creep] != 0;
    params.amplifier = t->num[S6D_VR_amplifier] != 0;
    params.noise = t->num[S6D_VR_noise] != 0;
    params.quantisation = t->num[S6D_VR_quantisation] != 0;
    params.misalignment = t->num[S6D_VR_misalignment] != 0;
    if (s6d_plant_init(alg, &params, (uint64_t)t->num[S6D_VR_seed], err) != S6D_OK) {
        s6d_error_prefix(err, "StagePlant: ");
        return S6D_ERROR;
    }
    return S6D_OK;
}

static void stageplant_publish(void *alg, s6d_table *t, long long steps)
{
    (void)steps;
    memcpy(&t->num[S6D_VR_x_meas], s6d_plant_outputs(alg), S6D_PLANT_OUTPUTS * sizeof(double));
}

static int stageplant_step(void *alg, s6d_table *t, double time, double h, long long steps, s6d_error *err)
{
    (void)time, (void)steps;
    if (s6d_plant_step(alg, &t->num[S6D_VR_V_1], h, err) != S6D_OK) {
        s6d_error_prefix(err, "StagePlant: ");
        return S6D_ERROR;
    }
    return S6D_OK;
}

static size_t stageplant_fields(void *alg, s6d_field *out, size_t cap)
{
    return s6d_plant_fields(alg, out, cap);
}

static int stageplant_check_state(void *alg, s6d_error *err)
{
    return s6d_plant_check_state(alg, err);
}

S6D_MODEL_CLASS s6d_native_class S6D_NATIVE_MODEL = {
    S6D_VARS, S6D_NVARS, stageplant_size, stageplant_build, NULL, stageplant_publish, stageplant_step, stageplant_fields,
    stageplant_check_state, NULL,
};

/* The outputs are one contiguous block in the plant's order (measured, true, legs). */
typedef char s6d_outputs_are_contiguous[(S6D_VR_delta_6 - S6D_VR_x_meas + 1 == S6D_PLANT_OUTPUTS) ? 1 : -1];
typedef char s6d_volts_are_contiguous[(S6D_VR_V_6 - S6D_VR_V_1 + 1 == 6) ? 1 : -1];
