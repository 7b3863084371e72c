/* s6d_cosim: the master's stepping loop in C, call for call the Python loop of
 * harness/stepping.py (docs/interfaces.md §1), on the FMI 2.0 or FMI 3.0 function
 * pointers the master took from each instance's binary (harness/cosim_c.py builds the
 * plan from the instances' own description of their calls: one system may mix both).
 *
 * Step k (t = t0 + k h, computed as the Python loop computes it):
 *   Gauss-Seidel: for each component in the system's order: its inputs copied from the
 *     sources' output buffers, one set of its Real inputs (if it has any), one doStep(t, h),
 *     one get of its Real outputs (if it has any);
 *   Jacobi: every copy + set, then every doStep, then every get.
 * After step k, when (k + 1) % every == 0 and rows are recorded: one get per recorded
 * discrete group (Integer / Boolean), then a row: time t0 + (k + 1) h and a copy of
 * every source buffer into its block (row-major, `stride` bytes a row).
 * Each component's `time` follows the instance's: t before its step, t + h after.
 *
 * A value vector (s6d_cosim_vec) is what one FMI call reads or writes: FMI 2.0 calls
 * take the caller's buffer itself; an FMI 3.0 call takes whole array variables, so
 * where the wired scalars are not those arrays' elements in order (`pos` not NULL) the
 * elements are gathered into the full buffer before a set and scattered after a get.
 *
 * s6d_cosim_run steps k_begin ... k_end - 1 and returns early when `row_cap` rows are
 * written (the recorder's block is full) or at the first status above Warning (Warning
 * goes on, as in Python), or an FMI 3.0 doStep asking to terminate (S6D_TERMINATE): the
 * result names the step, the component, the call and the status. A plan the Python side
 * cannot have built (every < 1, k outside 0 ... 2^53, a step that does not advance
 * time) is refused with S6D_BAD_PLAN before any call. Compiled with -std=c99
 * -ffp-contract=off: no fused multiply-add, so every time is the double Python computes.
 */
#include <stdbool.h>
#include <stddef.h>
#include <string.h>

#define S6D_API __attribute__((visibility("default")))

/* The FMI types (fmi2TypesPlatform.h, fmi3PlatformTypes.h): instance void *, value
 * reference unsigned int (fmi3ValueReference uint32_t), Real/Float64 double, fmi2Integer,
 * fmi2Boolean and fmi3Int32 int, fmi3Boolean bool, the status an enum returned as int. */
typedef int (*s6d_fmi2_vec_fn)(void *, const unsigned int *, size_t, void *);
typedef int (*s6d_fmi3_vec_fn)(void *, const unsigned int *, size_t, void *, size_t);
typedef int (*s6d_fmi2_step_fn)(void *, double, double, int);
typedef int (*s6d_fmi3_step_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);

enum { S6D_SET_REAL = 0, S6D_DO_STEP = 1, S6D_GET_REAL = 2, S6D_GET_DISCRETE = 3 };
enum { S6D_TERMINATE = 100, S6D_BAD_PLAN = 101 };
enum { S6D_DOUBLE = 0, S6D_INT = 1, S6D_BOOL = 2 };
#define S6D_MAX_K 9007199254740992LL /* 2^53: every k and k + 1 a double exactly */

typedef struct {
    void *call;                       /* fmi2SetReal/GetReal/GetInteger/GetBoolean, fmi3Set/GetFloat64 ... */
    const unsigned int *vr;
    size_t n_vr;
    void *full;                       /* what the call reads or writes */
    size_t n_values;
    void *buf;                        /* the caller's n values (== full when pos is NULL) */
    const size_t *pos;                /* element of full of each caller's value, or NULL */
    size_t n;
    int elem;                         /* S6D_DOUBLE, S6D_INT, S6D_BOOL: the type of full */
} s6d_cosim_vec;

typedef struct {
    int fmi;                          /* 2 or 3 */
    void *component;
    void *do_step;
    s6d_cosim_vec in, out;
    const size_t *copy_to;            /* input slot of each copy */
    const double *const *copy_from;   /* the source output it copies */
    size_t n_copies;
    double time;                      /* in and out: the instance's time */
} s6d_cosim_comp;

typedef struct {
    size_t comp;                      /* index of the component in the plan's order */
    s6d_cosim_vec vec;                /* into int buffers of the row */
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

/* One FMI call on the vector's full buffer, FMI 2.0 or 3.0 form. */
static int vec_call(int fmi, void *component, const s6d_cosim_vec *v)
{
    if (fmi == 3) {
        return ((s6d_fmi3_vec_fn)v->call)(component, v->vr, v->n_vr, v->full, v->n_values);
    }
    return ((s6d_fmi2_vec_fn)v->call)(component, v->vr, v->n_vr, v->full);
}

static void vec_gather(const s6d_cosim_vec *v)
{
    double *full = v->full;
    const double *buf = v->buf;
    for (size_t i = 0; i < v->n; i++) {
        full[v->pos[i]] = buf[i];
    }
}

static void vec_scatter(const s6d_cosim_vec *v)
{
    for (size_t i = 0; i < v->n; i++) {
        const size_t p = v->pos[i];
        switch (v->elem) {
        case S6D_DOUBLE: ((double *)v->buf)[i] = ((const double *)v->full)[p]; break;
        case S6D_INT: ((int *)v->buf)[i] = ((const int *)v->full)[p]; break;
        default: ((int *)v->buf)[i] = ((const bool *)v->full)[p]; break;
        }
    }
}

static int vec_set(int fmi, void *component, const s6d_cosim_vec *v)
{
    if (v->n == 0) return 0;
    if (v->pos) vec_gather(v);
    return vec_call(fmi, component, v);
}

static int vec_get(int fmi, void *component, const s6d_cosim_vec *v)
{
    if (v->n == 0) return 0;
    const int st = vec_call(fmi, component, v);
    if (st <= 1 && v->pos) vec_scatter(v);
    return st;
}

static int cosim_pull(s6d_cosim_comp *c)
{
    double *in = c->in.buf;
    for (size_t i = 0; i < c->n_copies; i++) {
        in[c->copy_to[i]] = *c->copy_from[i];
    }
    return vec_set(c->fmi, c->component, &c->in);
}

static int cosim_step(s6d_cosim_comp *c, double t, double h)
{
    c->time = t;
    int st;
    if (c->fmi == 3) {
        bool event = false, terminate = false, early = false;
        double last = t;
        st = ((s6d_fmi3_step_fn)c->do_step)(c->component, t, h, true, &event, &terminate, &early, &last);
        if (st <= 1 && terminate) st = S6D_TERMINATE;
    } else {
        st = ((s6d_fmi2_step_fn)c->do_step)(c->component, t, h, 1);
    }
    if (st <= 1) {
        c->time = t + h;
    }
    return st;
}

static int cosim_fetch(s6d_cosim_comp *c)
{
    return vec_get(c->fmi, c->component, &c->out);
}

/* One step of every component; a status above Warning stops it (named in r). */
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
        const s6d_cosim_comp *c = &p->comps[f->comp];
        const int st = vec_get(c->fmi, c->component, &f->vec);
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

/* The plan's own bounds (harness/plan.py checks them first, with the user's words). */
static int cosim_plan_ok(const s6d_cosim_plan *p, long long k_begin, long long k_end, long long row0,
                         long long row_cap)
{
    if (p->every < 1 || k_begin < 0 || k_end < k_begin || k_end > S6D_MAX_K) return 0;
    if (p->record && (row0 < 0 || row_cap < 1)) return 0;
    if (k_end > k_begin && !(p->t0 + p->h > p->t0)) return 0;
    for (size_t i = 0; i < p->n_comps; i++) {
        if (p->comps[i].fmi != 2 && p->comps[i].fmi != 3) return 0;
    }
    return 1;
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
    if (!cosim_plan_ok(p, k_begin, k_end, row0, row_cap)) {
        r->status = S6D_BAD_PLAN;
        return S6D_BAD_PLAN;
    }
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
    case 5: return sizeof(s6d_cosim_vec);
    default: return 0;
    }
}
