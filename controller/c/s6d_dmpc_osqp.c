/* The DMPC's move QP on OSQP 1.1.3's generated C (embedded mode 2), one deep copy of the
 * generated solver per DMPC instance (docs/model.md §5 eq 18; docs/toolchain.md "OSQP's
 * generated C, several instances in one process").
 *
 * Why a copy: <prefix>workspace.c defines the solver as ~100 mutable globals, and a solve
 * mutates the structs themselves (osqp_solve swaps the x/x_prev and z/z_prev pointers,
 * osqp_update_data_vec swaps the l/u buffers), so two instances can share nothing of it.
 * The template is only ever read.
 *
 * How the copy is made (s6d_dmpc_osqp_clone): one walk over the solver's type tree,
 * written against the member names of OSQP's own headers (types.h, algebra_impl.h,
 * qdldl_interface.h, osqp_api_types.h), so the compiler supplies the layout. Every
 * pointer member is visited with the byte size of what it points to (struct sizes from
 * sizeof, array lengths from the structs' own n, m, length, nzmax fields and QDLDL's
 * allocation rules). The walk runs twice:
 *   1. NOTE, on the template (read only): record every (address, bytes) block; sort and
 *      merge overlapping blocks (xtilde_view and ztilde_view point into xz_tilde), then
 *      copy each merged block into the instance's arena (16-byte aligned);
 *   2. RELOC, on the copy: rewrite every pointer member to the copy of the block that
 *      holds the address it had (offset kept, so views stay views).
 * Function pointers (QDLDL's solve, …) point to code and are kept. A member this file
 * does not know would keep pointing into the template: s6d_dmpc_osqp_check scans every
 * word of the copy for template addresses, and the tests compare the NOTE walk with the
 * globals the compiled workspace defines (nm), so such a change cannot pass silently.
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "s6d_dmpc_osqp.h"

#include "osqp.h"
#include "types.h"
#include "algebra_impl.h"
#include "qdldl_interface.h"
#include S6D_DMPC_OSQP_WORKSPACE_HEADER

#if !defined(OSQP_EMBEDDED_MODE) || OSQP_EMBEDDED_MODE != 2
#error "s6d_dmpc_osqp.c walks OSQP's embedded mode 2 workspace (codegen parameters='matrices')"
#endif
#if !defined(OSQP_ALGEBRA_BUILTIN) || defined(OSQP_USE_FLOAT) || defined(OSQP_ENABLE_PROFILING) || \
    defined(OSQP_ENABLE_DERIVATIVES)
#error "s6d_dmpc_osqp.c expects OSQP's builtin algebra in double, without profiling or derivatives"
#endif

/* The arena bound of controller.codegen assumes these sizes (compile-time checks). */
#define S6D_OSQP_FITS(T) typedef char s6d_dmpc_osqp_fits_##T[(sizeof(T) <= S6D_DMPC_OSQP_SIZEOF_##T) ? 1 : -1]
S6D_OSQP_FITS(OSQPSolver);
S6D_OSQP_FITS(OSQPSettings);
S6D_OSQP_FITS(OSQPSolution);
S6D_OSQP_FITS(OSQPInfo);
S6D_OSQP_FITS(OSQPData);
S6D_OSQP_FITS(OSQPMatrix);
S6D_OSQP_FITS(OSQPCscMatrix);
S6D_OSQP_FITS(OSQPVectorf);
S6D_OSQP_FITS(OSQPVectori);
S6D_OSQP_FITS(qdldl_solver);
S6D_OSQP_FITS(OSQPScaling);
S6D_OSQP_FITS(OSQPWorkspace);

enum { OW_NOTE = 0, OW_RELOC = 1, OW_CHECK = 2, OW_MAX_BLOCKS = 256 };

/* The template, only ever read; the FMU's copy of the workspace defines it const
 * (fmus/native_osqp.py), the walk takes it through OSQP's non-const types. */
#define OW_TEMPLATE ((OSQPSolver *)&S6D_DMPC_OSQP_TEMPLATE)

typedef struct {
    uintptr_t src;      /* template address */
    size_t bytes;
    unsigned char *dst; /* its copy (merged blocks only) */
} ow_block;

typedef struct {
    int pass;
    int bad;                    /* 1: a block list overflow or a pointer with no block */
    size_t n;                   /* blocks noted / merged */
    ow_block b[OW_MAX_BLOCKS];
    uintptr_t lo, hi;           /* CHECK: the arena in use */
} ow_walk;

static int ow_fail(s6d_error *err, const char *fmt, ...) {
    if (err) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return S6D_ERROR;
}

static size_t ow_count(OSQPInt n) { return n > 0 ? (size_t)n : 0; }

/* Visit one pointer member holding p (the block of `bytes` it points to). */
static void *ow_ref(ow_walk *w, void *p, size_t bytes) {
    uintptr_t a = (uintptr_t)p;
    size_t k;
    if (p == NULL) return NULL;
    if (w->pass == OW_NOTE) {
        if (bytes == 0) return p;
        if (w->n == OW_MAX_BLOCKS) {
            w->bad = 1;
            return p;
        }
        w->b[w->n].src = a;
        w->b[w->n].bytes = bytes;
        w->b[w->n].dst = NULL;
        w->n++;
        return p;
    }
    if (w->pass == OW_CHECK) {
        if (a < w->lo || a > w->hi || bytes > w->hi - a) w->bad = 1;
        return p;
    }
    for (k = 0; k < w->n; k++) { /* RELOC: the merged block holding [a, a + bytes) */
        const ow_block *blk = &w->b[k];
        if (a >= blk->src && a - blk->src < blk->bytes + (bytes == 0) && bytes <= blk->bytes - (a - blk->src))
            return blk->dst + (a - blk->src);
    }
    if (a >= w->lo && a < w->hi) return p; /* already re-pointed (a block reached twice) */
    w->bad = 1;
    return p;
}

/* Visit lvalue `lv`; only the RELOC pass writes (the template is never written). */
#define OW_REF(w, lv, bytes) \
    ((w)->pass == OW_RELOC ? (void *)((lv) = ow_ref((w), (lv), (bytes))) : ow_ref((w), (lv), (bytes)))

static void ow_vecf(ow_walk *w, OSQPVectorf **pv) {
    OSQPVectorf *v = OW_REF(w, *pv, sizeof(OSQPVectorf));
    if (v) OW_REF(w, v->values, ow_count(v->length) * sizeof(OSQPFloat));
}

static void ow_veci(ow_walk *w, OSQPVectori **pv) {
    OSQPVectori *v = OW_REF(w, *pv, sizeof(OSQPVectori));
    if (v) OW_REF(w, v->values, ow_count(v->length) * sizeof(OSQPInt));
}

static void ow_csc(ow_walk *w, OSQPCscMatrix **pm) {
    OSQPCscMatrix *c = OW_REF(w, *pm, sizeof(OSQPCscMatrix));
    size_t np;
    if (!c) return;
    np = c->nz < 0 ? ow_count(c->n) + 1 : ow_count(c->nzmax); /* CSC: n+1 column pointers */
    OW_REF(w, c->p, np * sizeof(OSQPInt));
    OW_REF(w, c->i, ow_count(c->nzmax) * sizeof(OSQPInt));
    OW_REF(w, c->x, ow_count(c->nzmax) * sizeof(OSQPFloat));
}

static void ow_mat(ow_walk *w, OSQPMatrix **pm) {
    OSQPMatrix *m = OW_REF(w, *pm, sizeof(OSQPMatrix));
    if (m) ow_csc(w, &m->csc);
}

static size_t ow_nnz(const OSQPMatrix *m) {
    return (m && m->csc && m->csc->p && m->csc->n >= 0) ? ow_count(m->csc->p[m->csc->n]) : 0;
}

/* QDLDL's arrays, sized as init_linsys_solver_qdldl allocates them (qdldl_interface.c). */
static void ow_qdldl(ow_walk *w, qdldl_solver *s, size_t nnz_p, size_t nnz_a) {
    size_t nm = ow_count(s->n) + ow_count(s->m), m = ow_count(s->m);
    ow_csc(w, &s->L);
    OW_REF(w, s->Dinv, nm * sizeof(OSQPFloat));
    OW_REF(w, s->P, nm * sizeof(OSQPInt));
    OW_REF(w, s->bp, nm * sizeof(OSQPFloat));
    OW_REF(w, s->sol, nm * sizeof(OSQPFloat));
    OW_REF(w, s->rho_inv_vec, m * sizeof(OSQPFloat));
    ow_csc(w, &s->KKT);
    OW_REF(w, s->PtoKKT, nnz_p * sizeof(OSQPInt));
    OW_REF(w, s->AtoKKT, nnz_a * sizeof(OSQPInt));
    OW_REF(w, s->rhotoKKT, m * sizeof(OSQPInt));
    OW_REF(w, s->D, nm * sizeof(QDLDL_float));
    OW_REF(w, s->etree, nm * sizeof(QDLDL_int));
    OW_REF(w, s->Lnz, nm * sizeof(QDLDL_int));
    OW_REF(w, s->iwork, 3 * nm * sizeof(QDLDL_int));
    OW_REF(w, s->bwork, nm * sizeof(QDLDL_bool));
    OW_REF(w, s->fwork, nm * sizeof(QDLDL_float));
    ow_csc(w, &s->adj);
}

static void ow_scaling(ow_walk *w, OSQPScaling **ps) {
    OSQPScaling *sc = OW_REF(w, *ps, sizeof(OSQPScaling));
    if (!sc) return;
    ow_vecf(w, &sc->D);
    ow_vecf(w, &sc->E);
    ow_vecf(w, &sc->Dinv);
    ow_vecf(w, &sc->Einv);
}

/* The iterates and scratch vectors of OSQPWorkspace (types.h), in declaration order. */
static void ow_work_vectors(ow_walk *w, OSQPWorkspace *wk) {
    ow_vecf(w, &wk->rho_vec);
    ow_vecf(w, &wk->rho_inv_vec);
    ow_veci(w, &wk->constr_type);
    ow_vecf(w, &wk->x);
    ow_vecf(w, &wk->y);
    ow_vecf(w, &wk->z);
    ow_vecf(w, &wk->xz_tilde);
    ow_vecf(w, &wk->xtilde_view);
    ow_vecf(w, &wk->ztilde_view);
    ow_vecf(w, &wk->x_prev);
    ow_vecf(w, &wk->z_prev);
    ow_vecf(w, &wk->Ax);
    ow_vecf(w, &wk->Px);
    ow_vecf(w, &wk->Aty);
    ow_vecf(w, &wk->delta_y);
    ow_vecf(w, &wk->Atdelta_y);
    ow_vecf(w, &wk->delta_x);
    ow_vecf(w, &wk->Pdelta_x);
    ow_vecf(w, &wk->Adelta_x);
    ow_vecf(w, &wk->D_temp);
    ow_vecf(w, &wk->D_temp_A);
    ow_vecf(w, &wk->E_temp);
}

static void ow_work(ow_walk *w, OSQPWorkspace **pwk) {
    OSQPWorkspace *wk = OW_REF(w, *pwk, sizeof(OSQPWorkspace));
    OSQPData *data;
    qdldl_solver *ls;
    if (!wk) return;
    data = OW_REF(w, wk->data, sizeof(OSQPData));
    if (data) {
        ow_mat(w, &data->P);
        ow_mat(w, &data->A);
        ow_vecf(w, &data->q);
        ow_vecf(w, &data->l);
        ow_vecf(w, &data->u);
    }
    ls = OW_REF(w, wk->linsys_solver, sizeof(qdldl_solver));
    if (ls) {
        if (ls->type != OSQP_DIRECT_SOLVER) w->bad = 1; /* only QDLDL is generated */
        else ow_qdldl(w, ls, data ? ow_nnz(data->P) : 0, data ? ow_nnz(data->A) : 0);
    }
    ow_work_vectors(w, wk);
    ow_scaling(w, &wk->scaling);
}

static void ow_solver(ow_walk *w, OSQPSolver *s) {
    OSQPSolution *sol;
    size_t n = 0, m = 0;
    OW_REF(w, s->settings, sizeof(OSQPSettings));
    OW_REF(w, s->info, sizeof(OSQPInfo));
    ow_work(w, &s->work);
    if (s->work && s->work->data) {
        n = ow_count(s->work->data->n);
        m = ow_count(s->work->data->m);
    }
    sol = OW_REF(w, s->solution, sizeof(OSQPSolution));
    if (!sol) return;
    OW_REF(w, sol->x, n * sizeof(OSQPFloat));
    OW_REF(w, sol->y, m * sizeof(OSQPFloat));
    OW_REF(w, sol->prim_inf_cert, m * sizeof(OSQPFloat));
    OW_REF(w, sol->dual_inf_cert, n * sizeof(OSQPFloat));
}

/* NOTE pass over the template, the root block first. */
static void ow_note_template(ow_walk *w) {
    w->pass = OW_NOTE;
    w->bad = 0;
    w->n = 0;
    w->lo = w->hi = 0;
    ow_ref(w, OW_TEMPLATE, sizeof(OSQPSolver));
    ow_solver(w, OW_TEMPLATE);
}

/* Sort the noted blocks by address and merge the overlapping ones (views). */
static void ow_merge(ow_walk *w) {
    size_t i, j, k = 0;
    for (i = 1; i < w->n; i++) {
        ow_block t = w->b[i];
        for (j = i; j > 0 && w->b[j - 1].src > t.src; j--) w->b[j] = w->b[j - 1];
        w->b[j] = t;
    }
    for (i = 0; i < w->n; i++) {
        if (k > 0 && w->b[i].src < w->b[k - 1].src + w->b[k - 1].bytes) {
            uintptr_t end = w->b[i].src + w->b[i].bytes, cur = w->b[k - 1].src + w->b[k - 1].bytes;
            if (end > cur) w->b[k - 1].bytes += end - cur;
        } else {
            w->b[k++] = w->b[i];
        }
    }
    w->n = k;
}

int s6d_dmpc_osqp_clone(s6d_dmpc *d, s6d_error *err) {
    ow_walk w;
    size_t k, off = 0, cap = sizeof d->osqp_arena;
    unsigned char *base = (unsigned char *)d->osqp_arena;
    ow_note_template(&w);
    if (w.bad) return ow_fail(err, "s6d_dmpc_init: OSQP template walk failed (%zu blocks)", w.n);
    ow_merge(&w);
    for (k = 0; k < w.n; k++) {
        off = (off + S6D_DMPC_OSQP_ALIGN - 1) / S6D_DMPC_OSQP_ALIGN * S6D_DMPC_OSQP_ALIGN;
        if (w.b[k].bytes > cap - off || off > cap)
            return ow_fail(err, "s6d_dmpc_init: the OSQP copy needs more than its %zu-byte arena", cap);
        w.b[k].dst = base + off;
        memcpy(w.b[k].dst, (const void *)w.b[k].src, w.b[k].bytes);
        off += w.b[k].bytes;
    }
    w.pass = OW_RELOC;
    w.lo = (uintptr_t)base;
    w.hi = (uintptr_t)(base + off);
    d->osqp = ow_ref(&w, OW_TEMPLATE, sizeof(OSQPSolver));
    ow_solver(&w, d->osqp);
    d->osqp_used = off;
    if (w.bad) return ow_fail(err, "s6d_dmpc_init: a pointer of the OSQP template lies outside its blocks");
    return S6D_OK;
}

int s6d_dmpc_osqp_set_cost(s6d_dmpc *d, const double *A_x, size_t nnz_a, s6d_error *err) {
    OSQPSolver *s = d->osqp;
    const OSQPCscMatrix *P = s->work->data->P->csc;
    OSQPFloat px[S6D_DMPC_OSQP_P_NNZ_MAX];
    size_t nnz_p = ow_nnz(s->work->data->P);
    OSQPInt j, k, rc;
    if (P->n != S6D_DMPC_NDU || nnz_p > S6D_DMPC_OSQP_P_NNZ_MAX || ow_nnz(s->work->data->A) != nnz_a)
        return ow_fail(err, "s6d_dmpc_init: OSQP template P (n %d, nnz %zu) or A (nnz %zu) does not match the design",
                       (int)P->n, nnz_p, ow_nnz(s->work->data->A));
    for (j = 0; j < P->n; j++)
        for (k = P->p[j]; k < P->p[j + 1]; k++) px[k] = -d->neg_P[P->i[k]][j]; /* P's pattern: triu */
    rc = osqp_update_data_mat(s, px, OSQP_NULL, (OSQPInt)nnz_p, A_x, OSQP_NULL, (OSQPInt)nnz_a);
    if (rc != 0) return ow_fail(err, "s6d_dmpc_init: OSQP refused P for r_w = %.17g (code %d)", d->cfg.r_w, (int)rc);
    return S6D_OK;
}

static int ow_finite_norm(const OSQPFloat *v, size_t n) {
    double s = 0.0;
    size_t i;
    for (i = 0; i < n; i++) s += v[i] * v[i];
    return isfinite(s);
}

int s6d_dmpc_osqp_solve(s6d_dmpc *d, int64_t *iterations) {
    OSQPSolver *s = d->osqp;
    OSQPInt status, rc;
    *iterations = 0;
    s->settings->max_iter = d->cfg.max_iter; /* the step's budget (docs/worst-case.md §2) */
    if (osqp_update_data_vec(s, d->q, d->l, d->u) != 0) return S6D_DMPC_FAILED;
    if (s->settings->rho != d->rho && osqp_update_rho(s, d->rho) != 0) return S6D_DMPC_FAILED;
    osqp_warm_start(s, d->x0, d->y);
    rc = osqp_solve(s);
    *iterations = s->info->iter;
    d->rho = s->settings->rho;
    status = s->info->status_val;
    if (rc != 0) return S6D_DMPC_FAILED;
    if (status != OSQP_SOLVED && status != OSQP_SOLVED_INACCURATE && status != OSQP_MAX_ITER_REACHED)
        return S6D_DMPC_FAILED;
    if (!ow_finite_norm(s->solution->x, S6D_DMPC_NDU) || !ow_finite_norm(s->solution->y, 2 * S6D_DMPC_NDU))
        return S6D_DMPC_FAILED;
    memcpy(d->qp_x, s->solution->x, sizeof d->qp_x);
    memcpy(d->qp_y, s->solution->y, sizeof d->qp_y);
    return status == OSQP_SOLVED ? S6D_DMPC_SOLVED : S6D_DMPC_INACCURATE;
}

size_t s6d_dmpc_osqp_template_ranges(const void **src, size_t *bytes, size_t cap) {
    ow_walk w;
    size_t k;
    ow_note_template(&w);
    if (w.bad) return 0;
    for (k = 0; k < w.n && k < cap; k++) {
        src[k] = (const void *)w.b[k].src;
        bytes[k] = w.b[k].bytes;
    }
    return w.n;
}

/* 1 if address a lies in one of the (sorted, merged) template blocks. */
static int ow_in_template(const ow_walk *t, uintptr_t a) {
    size_t lo = 0, hi = t->n;
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        if (a < t->b[mid].src) hi = mid;
        else if (a - t->b[mid].src >= t->b[mid].bytes) lo = mid + 1;
        else return 1;
    }
    return 0;
}

int s6d_dmpc_osqp_check(const s6d_dmpc *d, s6d_error *err) {
    static const size_t word = sizeof(uintptr_t);
    ow_walk w, t;
    const unsigned char *base = (const unsigned char *)d->osqp_arena;
    size_t k;
    w.pass = OW_CHECK;
    w.bad = 0;
    w.n = 0;
    w.lo = (uintptr_t)base;
    w.hi = (uintptr_t)(base + d->osqp_used);
    ow_ref(&w, d->osqp, sizeof(OSQPSolver));
    ow_solver(&w, d->osqp);
    if (w.bad) return ow_fail(err, "s6d_dmpc_osqp_check: a pointer of the copy leaves its arena");
    ow_note_template(&t);
    if (t.bad) return ow_fail(err, "s6d_dmpc_osqp_check: the template walk failed");
    ow_merge(&t);
    for (k = 0; k + word <= d->osqp_used; k += word) {
        uintptr_t v;
        memcpy(&v, base + k, word);
        if (ow_in_template(&t, v))
            return ow_fail(err, "s6d_dmpc_osqp_check: arena byte %zu holds a template address", k);
    }
    return S6D_OK;
}
