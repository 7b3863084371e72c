/* Small dense linear algebra for the plant (docs/model.md §2): products, LU, a symmetric
 * eigen-solver and the matrix exponential.
 *
 * Matrices are row-major arrays of double with explicit dimensions; element (i, j) of an
 * m × n matrix A is A[i*n + j]. Every scratch array is the caller's (sizes below); no
 * function allocates. Outputs must not alias inputs unless a function says so.
 */
#ifndef S6D_LINALG_H
#define S6D_LINALG_H

#include <stddef.h>

#include "s6d_common.h"

/* Scratch sizes (doubles) for an n × n problem. */
#define S6D_LINALG_EXPM_WORK(n) (7 * (n) * (n) + 2 * (n))
#define S6D_LINALG_INV_WORK(n) ((n) * (n))

/* C (m × n) = A (m × k) · B (k × n). */
S6D_API void s6d_linalg_matmul(size_t m, size_t k, size_t n, const double *A, const double *B, double *C);

/* y (m) = A (m × n) · x (n). */
S6D_API void s6d_linalg_matvec(size_t m, size_t n, const double *A, const double *x, double *y);

/* Σ a_j b_j (n ≥ 0) in four interleaved partial sums, added as (s0 + s1) + (s2 + s3), then
 * the remaining n mod 4 terms: a fixed order (the same result with every compiler under
 * -ffp-contract=off), four independent chains instead of one dependent chain of n adds. */
S6D_API double s6d_linalg_dot(size_t n, const double *a, const double *b);

/* y = A x for A (m × n) given by its transpose At (n × m, leading dimension ldt ≥ m):
 * y[i] = s6d_linalg_dot(n, row i of A, x) bit for bit — the same four partial sums per
 * row — computed four rows at a time from At's contiguous columns, so that the sixteen
 * sums are independent chains and each load fetches two rows' entries. y must not alias
 * At or x. */
S6D_API void s6d_linalg_dot_cols(size_t m, size_t n, const double *At, size_t ldt, const double *x, double *y);

/* B (n × m) = Aᵀ for A (m × n). */
S6D_API void s6d_linalg_transpose(size_t m, size_t n, const double *A, double *B);

/* Largest column sum of |A| (the 1-norm) of an m × n matrix. */
S6D_API double s6d_linalg_norm1(size_t m, size_t n, const double *A);

/* LU factorisation with partial (row) pivoting, in place: P A = L U with unit L below the
 * diagonal of A and U on and above it; piv[i] is the row swapped with row i at step i.
 * Returns S6D_ERROR (naming the step) when a pivot is exactly zero or not finite. */
S6D_API int s6d_linalg_lu(size_t n, double *A, size_t *piv, s6d_error *err);

/* Solve A X = B for X (n × nrhs, overwriting B) with the factors of s6d_linalg_lu. */
S6D_API void s6d_linalg_lu_solve(size_t n, const double *LU, const size_t *piv, size_t nrhs, double *B);

/* Ainv = A⁻¹ (n × n); work: S6D_LINALG_INV_WORK(n) doubles, piv: n. */
S6D_API int s6d_linalg_inverse(size_t n, const double *A, double *Ainv, double *work, size_t *piv, s6d_error *err);

/* Eigen-decomposition of a symmetric n × n matrix S (cyclic Jacobi): S = V diag(w) Vᵀ,
 * w ascending, V orthogonal (column j the eigenvector of w[j]). work: n × n doubles
 * (S is read only). Returns S6D_ERROR when S is not finite or does not converge. */
S6D_API int s6d_linalg_sym_eig(size_t n, const double *S, double *w, double *V, double *work, s6d_error *err);

/* E = exp(A) for an n × n matrix: scaling and squaring with Padé approximants of degree
 * 3, 5, 7, 9 or 13 chosen as scipy.linalg.expm chooses them (Al-Mohy & Higham 2009,
 * SIAM J. Matrix Anal. Appl. 31(3), the θ thresholds and ℓ-bounds of Higham 2005 /
 * Al-Mohy & Higham 2009; exact 1-norms of the powers, n < 400), with scipy's diagonal and
 * triangular special cases. work: S6D_LINALG_EXPM_WORK(n) doubles, piv: n.
 * Returns S6D_ERROR when A is not finite or the Padé denominator is singular. */
S6D_API int s6d_linalg_expm(size_t n, const double *A, double *E, double *work, size_t *piv, s6d_error *err);

/* The Padé degree *m and the number of squarings *s that s6d_linalg_expm uses for A
 * (0, 0 for a diagonal A); work and piv as for s6d_linalg_expm. */
S6D_API int s6d_linalg_expm_degree(size_t n, const double *A, int *m, int *s, double *work, s6d_error *err);

#endif /* S6D_LINALG_H */
