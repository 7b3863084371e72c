/* The FMI 3.0 variables of a native FMU over its FMI 2.0 value table (docs/interfaces.md §5).
 *
 * An FMI 3.0 array variable (V, pose, pose_meas, pose_ref, delta: dimension 6, in the axis
 * order of docs/interfaces.md §5) stands for the six FMI 2.0 scalars of the same axes (V[i] is
 * V_{i+1}, pose_meas[0] is x_meas, …); a scalar keeps its FMI 2.0 name behind an FMI 3.0
 * value reference of its own; value reference S6D_FMI3_TIME_VR is the independent variable
 * `time`, which the glue holds. The build writes, per FMU, <Model>_fmi3_map.h
 * (S6D_FMI3_NVARS, S6D_FMI3_VARS, S6D_FMI3_FMI2_VRS) from the model description it writes,
 * so the model hooks (s6d_model.h) stay scalar and unchanged.
 */
#ifndef S6D_FMI3_MAP_H
#define S6D_FMI3_MAP_H

/* The FMI 3.0 types of our variables (the same codes as s6d_vartable.h's FMI 2.0 types). */
typedef enum { S6D_FMI3_FLOAT64 = 1, S6D_FMI3_INT32 = 2, S6D_FMI3_BOOLEAN = 3, S6D_FMI3_STRING = 4 } s6d_fmi3_type;

typedef struct {
    const char *name;
    s6d_fmi3_type type;
    unsigned size;  /* its number of values: 6 for an array, 1 for a scalar */
    unsigned first; /* its FMI 2.0 value references: S6D_FMI3_FMI2_VRS[first … first + size) */
} s6d_fmi3_var;

/* `time` (causality independent): no FMI 2.0 variable behind it. */
#define S6D_FMI3_TIME_VR 0u

#endif /* S6D_FMI3_MAP_H */
