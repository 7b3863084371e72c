/* One native FMI 2.0 or 3.0 co-simulation FMU, loaded with dlopen, behind a few calls (the runner's
 * view of an FMU: Float64 values by value reference, parameters from text, doStep, state). */
#ifndef S6D_FMU_H
#define S6D_FMU_H

#include <stddef.h>

#define S6D_LOG_LINES 20
#define S6D_LOG_LEN 240

typedef struct s6d_fmu s6d_fmu;

typedef struct {
    int (*set_real)(s6d_fmu *f, const unsigned *vr, size_t nvr, const double *v, size_t nv);
    int (*get_real)(s6d_fmu *f, const unsigned *vr, size_t nvr, double *v, size_t nv);
    /* type: 'r' Real/Float64, 'i' Integer/Int32, 'b' Boolean, 's' String */
    int (*set_param)(s6d_fmu *f, char type, unsigned vr, const char *text);
    int (*init)(s6d_fmu *f, int stop_defined, double stop_s);
    int (*do_step)(s6d_fmu *f, double t_s, double h_s);
    int (*save)(s6d_fmu *f);    /* get the FMU state into f->state */
    int (*restore)(s6d_fmu *f); /* set it back and free it */
    void (*terminate)(s6d_fmu *f);
    void (*release)(s6d_fmu *f);
} s6d_fmu_ops;

struct s6d_fmu {
    const s6d_fmu_ops *ops;
    void *lib;
    void *inst;
    void *state;
    void *fn[16];
    char err[512];
    char log[S6D_LOG_LINES][S6D_LOG_LEN];
    int log_n; /* lines logged in all (the ring keeps the last S6D_LOG_LINES) */
};

/* version 2 or 3; binary: the shared library; token: GUID / instantiationToken; resources: the
 * resource location (FMI 2.0: a file URI; FMI 3.0: a path ending in '/'). 0, or -1 with f->err. */
int s6d_fmu_load(s6d_fmu *f, int version, const char *binary, const char *model_identifier, const char *token,
                 const char *resources);
int s6d_fmu2_open(s6d_fmu *f, const char *model_identifier, const char *token, const char *resources);
int s6d_fmu3_open(s6d_fmu *f, const char *model_identifier, const char *token, const char *resources);
void *s6d_fmu_sym(s6d_fmu *f, const char *name);
void s6d_fmu_log(s6d_fmu *f, const char *category, const char *message);

#endif
