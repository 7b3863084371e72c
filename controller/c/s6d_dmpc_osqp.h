/* The DMPC's move QP on OSQP's generated C, one private copy per instance
 * (docs/model.md §5 eq 18; docs/toolchain.md §10).
 *
 * Used by s6d_dmpc.c; the diagnostics at the end are for tests.
 */
#ifndef S6D_DMPC_OSQP_H
#define S6D_DMPC_OSQP_H

#include "s6d_dmpc.h"

/* Deep-copy the generated solver (the template in <prefix>workspace.c) into
 * d->osqp_arena: every struct and array it reaches, pointers re-pointed into the copy. */
S6D_API int s6d_dmpc_osqp_clone(s6d_dmpc *d, s6d_error *err);

/* Give the copy P = −d->neg_P (this instance's r_w) and A's values A_x (the template's
 * CSC order, unscaled): osqp_update_data_mat, which rescales and refactors. */
S6D_API int s6d_dmpc_osqp_set_cost(s6d_dmpc *d, const double *A_x, size_t nnz_a, s6d_error *err);

/* One solve on d->q, d->l, d->u, warm-started from d->x0 and d->y, starting from rho
 * d->rho (applied through osqp_update_rho when the copy's differs), at most
 * d->cfg.max_iter iterations. Writes d->qp_x, d->qp_y, d->rho (the rho the solver ended
 * with) and *iterations; returns S6D_DMPC_SOLVED, S6D_DMPC_INACCURATE (the budget ran
 * out: OSQP reports "inaccurate" or "max iterations" only then; d->qp_x is the last
 * iterate, docs/worst-case.md §2) or S6D_DMPC_FAILED (controller.qp.MoveQP.solve). */
S6D_API int s6d_dmpc_osqp_solve(s6d_dmpc *d, int64_t *iterations);

/* Diagnostics: the (address, bytes) of every struct and array the walk of the template
 * reaches, in walk order (before overlapping views are merged); returns their number
 * (0 if the walk failed) and writes at most cap of them. */
S6D_API size_t s6d_dmpc_osqp_template_ranges(const void **src, size_t *bytes, size_t cap);

/* Diagnostics: the copy of d is self-contained: every pointer the walk reaches lies in
 * d->osqp_arena, and no 8-byte word of the used arena holds an address of the template. */
S6D_API int s6d_dmpc_osqp_check(const s6d_dmpc *d, s6d_error *err);

#endif /* S6D_DMPC_OSQP_H */
