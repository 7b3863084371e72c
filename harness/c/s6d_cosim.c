/* s6d_cosim: the master's stepping loop in C, call for call the Python loop of
 * harness/stepping.py (INTERFACES.md §1), on FMI 2.0 function pointers the master took
 * from each instance's binary (harness/cosim_c.py builds the plan).
 *
 * Step k (t = t0 + k h, computed as the Python loop computes it):
 *   Gauss-Seidel: for each component in the system's order: its inputs copied from the
 *     sources' output buffers, one fmi2SetReal (if it has inputs), fmi2DoStep(t, h, 1),
 *     one fmi2GetReal of its output buffer (if it has outputs);
 *   Jacobi: every copy + fmi2SetReal, then every fmi2DoStep, then every fmi2GetReal.
 * After step k, when (k + 1) % every == 0 and rows are recorded: one fmi2GetInteger /
 * fmi2GetBoolean per recorded discrete group, then a row: time t0 + (k + 1) h and a
 * copy of every source buffer into its block (row-major, `stride` bytes a row).
 * Each component's `time` follows FmuInstance.time: t before its step, t + h after.
 *
 * s6d_cosim_run steps k_begin ... k_end - 1 and returns early when `row_cap` rows are
 * written (the recorder's block is full) or at the first status above fmi2Warning
 * (fmi2Warning goes on, as in Python): the result names the step, the component, the
 * call and the status. Compiled with -std=c99 -ffp-contract=off: no fused multiply-add,
 * so every time is the double Python computes.
 */
#include <stddef.h>
#include <string.h>

#define S6D_API __attribute__((visibility("default")))

/* FMI 2.0's types (fmi2TypesPlatform.h): component void *, value reference unsigned int,
 * fmi2Real double, fmi2Integer and fmi2Boolean int, fmi2Status an enum returned as int. */
typedef int (*s6d_set_real_fn)(void *, const unsigned int *, size_t, const double *);
typedef int (*s6d_get_real_fn)(void *, const unsigned int *, size_t, double *);
typedef int (*s6d_get_int_fn)(void *, const unsigned int *, size_t, int *);
typedef int (*s6d_do_step_fn)(void *, double, double, int);

enum { S6D_SET_REAL = 0, S6D_DO_STEP = 1, S6D_GET_REAL = 2, S6D_GET_DISCRETE = 3 };

typedef struct {
    void *component;
    s6d_set_real_fn set_real;
    s6d_get_real_fn get_real;
    s6d_do_step_fn do_step;
    const unsigned int *in_vr;
    double *in_buf;
    size_t n_in;
    const unsigned int *out_vr;
    double *out_buf;
    size_t n_out;
    const size_t *copy_to;            /* input slot of each copy */
    const double *const *copy_from;   /* the source output it copies */
    size_t n_copies;
    double time;                      /* in and out: FmuInstance.time */
} s6d_cosim_comp;

typedef struct {
    size_t comp;                      /* index of the component in the plan's order */
    s6d_get_int_fn get;               /* fmi2GetInteger or fmi2GetBoolean */
    const unsigned int *vr;
    int *buf;
    size_t n;
} s6d_cosim_fetch;

typedef struct {
    const void *from;                 /* a source buffer of the recorder */
    size_t bytes;
    char *block;                      /* its block, row 0 */
    size_t stride;                    /* bytes per row */
} s6d_cosim_copy;

typedef struct {
    s6d_cosim_comp *comps;
    size_t n_comps;
    int jacobi;
    int record;                       /* 0: the recorder takes no rows (no fetch, no copy) */
    double t0, h;
    long long every;
    const s6d_cosim_fetch *fetches;
    size_t n_fetches;
    const s6d_cosim_copy *copies;
    size_t n_row_copies;
    double *times;                    /* the recorder's time column */
} s6d_cosim_plan;

typedef struct {
    long long steps_done;             /* steps completed; on a failure the failing step's k */
    long long rows;                   /* rows written from row0 on */
    int status;                       /* the failing call's status (0: none failed) */
    int call;                         /* S6D_SET_REAL ... */
    long long comp;                   /* the failing component (fetch: its component) */
    long long fetch;                  /* S6D_GET_DISCRETE: which fetch */
} s6d_cosim_result;

static int cosim_fail(s6d_cosim_result *r, int st, int call, size_t comp, long long k)
{
    r->status = st;
    r->call = call;
    r->comp = (long long)comp;
    r->steps_done = k;
    return st;
}

static int cosim_pull(s6d_cosim_comp *c)
{
    for (size_t i = 0; i < c->n_copies; i++) {
        c->in_buf[c->copy_to[i]] = *c->copy_from[i];
    }
    return c->n_in ? c->set_real(c->component, c->in_vr, c->n_in, c->in_buf) : 0;
}

static int cosim_step(s6d_cosim_comp *c, double t, double h)
{
    c->time = t;
    const int st = c->do_step(c->component, t, h, 1);
    if (st <= 1) {
        c->time = t + h;
    }
    return st;
}

static int cosim_fetch(s6d_cosim_comp *c)
{
    return c->n_out ? c->get_real(c->component, c->out_vr, c->n_out, c->out_buf) : 0;
}

/* One step of every component; a status above fmi2Warning stops it (named in r). */
static int cosim_advance(const s6d_cosim_plan *p, long long k, double t, s6d_cosim_result *r)
{
    const double h = p->h;
    int st;
    if (p->jacobi) {
        for (size_t i = 0; i < p->n_comps; i++) {
            if ((st = cosim_pull(&p->comps[i])) > 1) return cosim_fail(r, st, S6D_SET_REAL, i, k);
        }
        for (size_t i = 0; i < p->n_comps; i++) {
            if ((st = cosim_step(&p->comps[i], t, h)) > 1) return cosim_fail(r, st, S6D_DO_STEP, i, k);
        }
        for (size_t i = 0; i < p->n_comps; i++) {
            if ((st = cosim_fetch(&p->comps[i])) > 1) return cosim_fail(r, st, S6D_GET_REAL, i, k);
        }
        return 0;
    }
    for (size_t i = 0; i < p->n_comps; i++) {
        s6d_cosim_comp *c = &p->comps[i];
        if ((st = cosim_pull(c)) > 1) return cosim_fail(r, st, S6D_SET_REAL, i, k);
        if ((st = cosim_step(c, t, h)) > 1) return cosim_fail(r, st, S6D_DO_STEP, i, k);
        if ((st = cosim_fetch(c)) > 1) return cosim_fail(r, st, S6D_GET_REAL, i, k);
    }
    return 0;
}

/* The row after step k into row `row` of the blocks. */
static int cosim_row(const s6d_cosim_plan *p, long long k, long long row, s6d_cosim_result *r)
{
    for (size_t i = 0; i < p->n_fetches; i++) {
        const s6d_cosim_fetch *f = &p->fetches[i];
        const int st = f->get(p->comps[f->comp].component, f->vr, f->n, f->buf);
        if (st > 1) {
            r->fetch = (long long)i;
            return cosim_fail(r, st, S6D_GET_DISCRETE, f->comp, k);
        }
    }
    p->times[row] = p->t0 + (double)(k + 1) * p->h;
    for (size_t i = 0; i < p->n_row_copies; i++) {
        const s6d_cosim_copy *c = &p->copies[i];
        memcpy(c->block + (size_t)row * c->stride, c->from, c->bytes);
    }
    return 0;
}

S6D_API int s6d_cosim_run(const s6d_cosim_plan *p, long long k_begin, long long k_end, long long row0,
                          long long row_cap, s6d_cosim_result *r)
{
    long long row = row0;
    r->status = 0;
    r->call = -1;
    r->comp = -1;
    r->fetch = -1;
    r->rows = 0;
    r->steps_done = k_begin;
    for (long long k = k_begin; k < k_end; k++) {
        const double t = p->t0 + (double)k * p->h;
        int st = cosim_advance(p, k, t, r);
        if (st == 0 && p->record && (k + 1) % p->every == 0) {
            st = cosim_row(p, k, row, r);
            row += st == 0;
        }
        r->rows = row - row0;
        if (st != 0) {
            return st;
        }
        r->steps_done = k + 1;
        if (p->record && row - row0 >= row_cap) {
            break;
        }
    }
    return 0;
}

/* The sizes of the structs above, for the Python side's check of its ctypes layout. */
S6D_API size_t s6d_cosim_layout(int which)
{
    switch (which) {
    case 0: return sizeof(s6d_cosim_comp);
    case 1: return sizeof(s6d_cosim_fetch);
    case 2: return sizeof(s6d_cosim_copy);
    case 3: return sizeof(s6d_cosim_plan);
    case 4: return sizeof(s6d_cosim_result);
    default: return 0;
    }
}
