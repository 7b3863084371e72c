/* Small dense linear algebra for the plant (s6d_linalg.h; docs/model.md §2). */
#include "s6d_linalg.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

static void linalg_fail(s6d_error *err, const char *fmt, ...)
{
    va_list ap;
    if (err == NULL) {
        return;
    }
    va_start(ap, fmt);
    vsnprintf(err->msg, sizeof err->msg, fmt, ap);
    va_end(ap);
}

S6D_API void s6d_linalg_matmul(size_t m, size_t k, size_t n, const double *A, const double *B, double *C)
{
    size_t i, j, l;
    for (i = 0; i < m; i++) {
        double *c = C + i * n;
        for (j = 0; j < n; j++) {
            c[j] = 0.0;
        }
        for (l = 0; l < k; l++) {
            const double a = A[i * k + l];
            const double *b = B + l * n;
            for (j = 0; j < n; j++) {
                c[j] += a * b[j];
            }
        }
    }
}

S6D_API void s6d_linalg_matvec(size_t m, size_t n, const double *A, const double *x, double *y)
{
    size_t i, j;
    for (i = 0; i < m; i++) {
        double s = 0.0;
        for (j = 0; j < n; j++) {
            s += A[i * n + j] * x[j];
        }
        y[i] = s;
    }
}

S6D_API double s6d_linalg_dot(size_t n, const double *a, const double *b)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0, s;
    size_t j = 0;
    for (; j + 4 <= n; j += 4) {
        s0 += a[j] * b[j];
        s1 += a[j + 1] * b[j + 1];
        s2 += a[j + 2] * b[j + 2];
        s3 += a[j + 3] * b[j + 3];
    }
    s = (s0 + s1) + (s2 + s3);
    for (; j < n; j++) {
        s += a[j] * b[j];
    }
    return s;
}

/* Rows 0 … 3 of A = Atᵀ times x, in s6d_linalg_dot's order: y[0 … 3]. */
static void linalg_cols4(size_t n, const double *At, size_t ldt, const double *x, double *y)
{
    double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0, b0 = 0.0, b1 = 0.0, b2 = 0.0, b3 = 0.0;
    double c0 = 0.0, c1 = 0.0, c2 = 0.0, c3 = 0.0, d0 = 0.0, d1 = 0.0, d2 = 0.0, d3 = 0.0;
    double s[4];
    size_t j = 0, r;
    for (; j + 4 <= n; j += 4) {
        const double *p0 = At + j * ldt, *p1 = p0 + ldt, *p2 = p1 + ldt, *p3 = p2 + ldt;
        const double x0 = x[j], x1 = x[j + 1], x2 = x[j + 2], x3 = x[j + 3];
        a0 += p0[0] * x0, b0 += p0[1] * x0, c0 += p0[2] * x0, d0 += p0[3] * x0;
        a1 += p1[0] * x1, b1 += p1[1] * x1, c1 += p1[2] * x1, d1 += p1[3] * x1;
        a2 += p2[0] * x2, b2 += p2[1] * x2, c2 += p2[2] * x2, d2 += p2[3] * x2;
        a3 += p3[0] * x3, b3 += p3[1] * x3, c3 += p3[2] * x3, d3 += p3[3] * x3;
    }
    s[0] = (a0 + a1) + (a2 + a3);
    s[1] = (b0 + b1) + (b2 + b3);
    s[2] = (c0 + c1) + (c2 + c3);
    s[3] = (d0 + d1) + (d2 + d3);
    for (; j < n; j++) {
        for (r = 0; r < 4; r++) {
            s[r] += At[j * ldt + r] * x[j];
        }
    }
    y[0] = s[0], y[1] = s[1], y[2] = s[2], y[3] = s[3];
}

/* Row i of A = Atᵀ times x, in s6d_linalg_dot's order. */
static double linalg_col_dot(size_t n, const double *At, size_t ldt, const double *x)
{
    double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0, s;
    size_t j = 0;
    for (; j + 4 <= n; j += 4) {
        s0 += At[j * ldt] * x[j];
        s1 += At[(j + 1) * ldt] * x[j + 1];
        s2 += At[(j + 2) * ldt] * x[j + 2];
        s3 += At[(j + 3) * ldt] * x[j + 3];
    }
    s = (s0 + s1) + (s2 + s3);
    for (; j < n; j++) {
        s += At[j * ldt] * x[j];
    }
    return s;
}

S6D_API void s6d_linalg_dot_cols(size_t m, size_t n, const double *At, size_t ldt, const double *x, double *y)
{
    size_t i = 0;
    for (; i + 4 <= m; i += 4) {
        linalg_cols4(n, At + i, ldt, x, y + i);
    }
    for (; i < m; i++) {
        y[i] = linalg_col_dot(n, At + i, ldt, x);
    }
}

S6D_API void s6d_linalg_transpose(size_t m, size_t n, const double *A, double *B)
{
    size_t i, j;
    for (i = 0; i < m; i++) {
        for (j = 0; j < n; j++) {
            B[j * m + i] = A[i * n + j];
        }
    }
}

S6D_API double s6d_linalg_norm1(size_t m, size_t n, const double *A)
{
    double best = 0.0;
    size_t i, j;
    for (j = 0; j < n; j++) {
        double s = 0.0;
        for (i = 0; i < m; i++) {
            s += fabs(A[i * n + j]);
        }
        if (s > best) {
            best = s;
        }
    }
    return best;
}

/* ------------------------------------------------------------------ LU */

S6D_API int s6d_linalg_lu(size_t n, double *A, size_t *piv, s6d_error *err)
{
    size_t i, j, k;
    for (k = 0; k < n; k++) {
        size_t p = k;
        double big = fabs(A[k * n + k]);
        for (i = k + 1; i < n; i++) {
            if (fabs(A[i * n + k]) > big) {
                big = fabs(A[i * n + k]);
                p = i;
            }
        }
        piv[k] = p;
        if (!(big > 0.0) || !isfinite(big)) {
            linalg_fail(err, "LU: pivot %lu of an %lu x %lu matrix is %g", (unsigned long)k, (unsigned long)n,
                        (unsigned long)n, big);
            return S6D_ERROR;
        }
        if (p != k) {
            for (j = 0; j < n; j++) {
                double t = A[k * n + j];
                A[k * n + j] = A[p * n + j];
                A[p * n + j] = t;
            }
        }
        for (i = k + 1; i < n; i++) {
            const double l = A[i * n + k] / A[k * n + k];
            A[i * n + k] = l;
            if (l != 0.0) {
                for (j = k + 1; j < n; j++) {
                    A[i * n + j] -= l * A[k * n + j];
                }
            }
        }
    }
    return S6D_OK;
}

S6D_API void s6d_linalg_lu_solve(size_t n, const double *LU, const size_t *piv, size_t nrhs, double *B)
{
    size_t i, j, k;
    for (k = 0; k < n; k++) { /* apply P */
        if (piv[k] != k) {
            double *a = B + k * nrhs, *b = B + piv[k] * nrhs;
            for (j = 0; j < nrhs; j++) {
                double t = a[j];
                a[j] = b[j];
                b[j] = t;
            }
        }
    }
    for (i = 1; i < n; i++) { /* L y = P b (unit diagonal) */
        for (k = 0; k < i; k++) {
            const double l = LU[i * n + k];
            if (l != 0.0) {
                for (j = 0; j < nrhs; j++) {
                    B[i * nrhs + j] -= l * B[k * nrhs + j];
                }
            }
        }
    }
    for (i = n; i-- > 0;) { /* U x = y */
        for (k = i + 1; k < n; k++) {
            const double u = LU[i * n + k];
            if (u != 0.0) {
                for (j = 0; j < nrhs; j++) {
                    B[i * nrhs + j] -= u * B[k * nrhs + j];
                }
            }
        }
        for (j = 0; j < nrhs; j++) {
            B[i * nrhs + j] /= LU[i * n + i];
        }
    }
}

S6D_API int s6d_linalg_inverse(size_t n, const double *A, double *Ainv, double *work, size_t *piv, s6d_error *err)
{
    size_t i;
    memcpy(work, A, n * n * sizeof *work);
    if (s6d_linalg_lu(n, work, piv, err) != S6D_OK) {
        return S6D_ERROR;
    }
    memset(Ainv, 0, n * n * sizeof *Ainv);
    for (i = 0; i < n; i++) {
        Ainv[i * n + i] = 1.0;
    }
    s6d_linalg_lu_solve(n, work, piv, n, Ainv);
    return S6D_OK;
}

/* ------------------------------------------------------------------ symmetric eigen */

/* One Jacobi rotation annihilating a[p][q] (Golub & Van Loan, Matrix Computations,
 * Algorithm 8.5.1 sym.schur2), applied to a (both sides) and to the columns of V. */
static void linalg_jacobi_rotate(size_t n, double *a, double *V, size_t p, size_t q)
{
    const double apq = a[p * n + q];
    const double tau = (a[q * n + q] - a[p * n + p]) / (2.0 * apq);
    const double t = (tau >= 0.0 ? 1.0 : -1.0) / (fabs(tau) + sqrt(1.0 + tau * tau));
    const double c = 1.0 / sqrt(1.0 + t * t), s = t * c;
    size_t k;
    for (k = 0; k < n; k++) { /* columns p, q: a ← a J */
        const double akp = a[k * n + p], akq = a[k * n + q];
        a[k * n + p] = c * akp - s * akq;
        a[k * n + q] = s * akp + c * akq;
    }
    for (k = 0; k < n; k++) { /* rows p, q: a ← Jᵀ a */
        const double apk = a[p * n + k], aqk = a[q * n + k];
        a[p * n + k] = c * apk - s * aqk;
        a[q * n + k] = s * apk + c * aqk;
    }
    a[p * n + q] = a[q * n + p] = 0.0;
    for (k = 0; k < n; k++) {
        const double vkp = V[k * n + p], vkq = V[k * n + q];
        V[k * n + p] = c * vkp - s * vkq;
        V[k * n + q] = s * vkp + c * vkq;
    }
}

static double linalg_offdiag2(size_t n, const double *a)
{
    double s = 0.0;
    size_t i, j;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            if (i != j) {
                s += a[i * n + j] * a[i * n + j];
            }
        }
    }
    return s;
}

/* Sort eigenvalues ascending, permuting the columns of V alike (insertion sort). */
static void linalg_sort_eig(size_t n, double *w, double *V)
{
    size_t i, j, k;
    for (i = 1; i < n; i++) {
        for (j = i; j > 0 && w[j - 1] > w[j]; j--) {
            double t = w[j];
            w[j] = w[j - 1];
            w[j - 1] = t;
            for (k = 0; k < n; k++) {
                t = V[k * n + j];
                V[k * n + j] = V[k * n + j - 1];
                V[k * n + j - 1] = t;
            }
        }
    }
}

S6D_API int s6d_linalg_sym_eig(size_t n, const double *S, double *w, double *V, double *work, s6d_error *err)
{
    double *a = work;
    double norm2 = 0.0;
    size_t i, j, sweep;
    for (i = 0; i < n * n; i++) {
        if (!isfinite(S[i])) {
            linalg_fail(err, "symmetric eigen-solver: entry (%lu, %lu) = %g", (unsigned long)(i / n),
                        (unsigned long)(i % n), S[i]);
            return S6D_ERROR;
        }
        a[i] = S[i];
        norm2 += S[i] * S[i];
        V[i] = 0.0;
    }
    for (i = 0; i < n; i++) {
        V[i * n + i] = 1.0;
    }
    for (sweep = 0; sweep < 100; sweep++) {
        const double off = linalg_offdiag2(n, a);
        if (off == 0.0 || off <= 1e-36 * norm2) {
            break;
        }
        for (i = 0; i + 1 < n; i++) {
            for (j = i + 1; j < n; j++) {
                const double apq = a[i * n + j];
                /* skip entries negligible against both diagonal entries (they no longer matter) */
                if (apq != 0.0 && !(fabs(apq) <= 1e-300)) {
                    linalg_jacobi_rotate(n, a, V, i, j);
                }
            }
        }
    }
    if (sweep == 100) {
        linalg_fail(err, "symmetric eigen-solver: no convergence after 100 Jacobi sweeps (n = %lu)", (unsigned long)n);
        return S6D_ERROR;
    }
    for (i = 0; i < n; i++) {
        w[i] = a[i * n + i];
    }
    linalg_sort_eig(n, w, V);
    return S6D_OK;
}

/* ------------------------------------------------------------------ matrix exponential */

/* θ_m (largest scaled 1-norm bound for degree m) and the ℓ-bound coefficients
 * |c_{2m+1}| / (scaled constant) of Al-Mohy & Higham 2009, Table 3.1 and eq (4.2), in
 * double precision: the values scipy.linalg.expm uses. Algorithm constants, not model ones. */
static const double LINALG_THETA[5] = {1.495585217958292e-002, 2.539398330063230e-001, 9.504178996162932e-001,
                                       2.097847961257068e+000, 4.250000000000000e+000};
static const double LINALG_ELL[5] = {1.1191048088221578e-11, 1.1167770708198077e-06, 4.9826124310493469e-01,
                                     6.5662862500000000e+05, 1.2573361865339437e+19};
/* Padé numerator coefficients b_0 … b_{m-1} (b_m = 1) per degree. */
static const double LINALG_B3[3] = {120.0, 60.0, 12.0};
static const double LINALG_B5[5] = {30240.0, 15120.0, 3360.0, 420.0, 30.0};
static const double LINALG_B7[7] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0};
static const double LINALG_B9[9] = {17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0,
                                    2162160.0,     110880.0,     3960.0,       90.0};
static const double LINALG_B13[13] = {64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                                      1187353796428800.0,  129060195264000.0,   10559470521600.0,
                                      670442572800.0,      33522128640.0,       1323241920.0,
                                      40840800.0,          960960.0,            16380.0,
                                      182.0};

/* x ← |A|ᵀ x applied `times` times (x, y: n doubles, result in x): the power iterations
 * that give ‖ |A|^k ‖₁ = max (|A|ᵀ)^k 1. */
static void linalg_abs_spin(size_t n, const double *absA, double *x, double *y, int times)
{
    size_t i, j;
    int t;
    for (t = 0; t < times; t++) {
        for (j = 0; j < n; j++) {
            y[j] = 0.0;
        }
        for (i = 0; i < n; i++) {
            for (j = 0; j < n; j++) {
                y[j] += absA[i * n + j] * x[i];
            }
        }
        memcpy(x, y, n * sizeof *x);
    }
}

static double linalg_vmax(size_t n, const double *x)
{
    double m = 0.0;
    size_t i;
    for (i = 0; i < n; i++) {
        if (x[i] > m) {
            m = x[i];
        }
    }
    return m;
}

/* ℓ-bound of Al-Mohy & Higham 2009 eq (4.2): extra squarings for degree index k. */
static int linalg_ell(double spun, double normA, int k, int denom)
{
    const double r = ceil(log2(spun / normA / LINALG_ELL[k]) / denom);
    /* a nilpotent |A| gives log2(0) = −inf: no extra squaring (scipy's int cast gives the same) */
    return isfinite(r) && r > 0.0 ? (int)fmin(r, 1100.0) : 0;
}

/* Pick the Padé degree m and the scaling s (scipy's pick_pade_structure): Am holds
 * A, A², A⁴, A⁶, A⁸ (or A¹⁰·…) on return, scaled by 2^(-s·power) when s > 0. */
static void linalg_pick_pade(size_t n, double *Am, double *absA, double *x, double *y, int *m, int *s)
{
    const size_t n2 = n * n;
    double normA, d4, d6, d8, d10, eta0, eta2, eta4;
    size_t i;
    for (i = 0; i < n2; i++) {
        absA[i] = fabs(Am[i]);
    }
    for (i = 0; i < n; i++) {
        x[i] = 1.0;
    }
    linalg_abs_spin(n, absA, x, y, 1);
    normA = linalg_vmax(n, x);
    s6d_linalg_matmul(n, n, n, Am, Am, Am + n2);
    s6d_linalg_matmul(n, n, n, Am + n2, Am + n2, Am + 2 * n2);
    s6d_linalg_matmul(n, n, n, Am + 2 * n2, Am + n2, Am + 3 * n2);
    d4 = pow(s6d_linalg_norm1(n, n, Am + 2 * n2), 0.25);
    d6 = pow(s6d_linalg_norm1(n, n, Am + 3 * n2), 1.0 / 6.0);
    eta0 = fmax(d4, d6);
    *s = 0;
    linalg_abs_spin(n, absA, x, y, 6); /* |A|^7 */
    if (eta0 < LINALG_THETA[0] && linalg_ell(linalg_vmax(n, x), normA, 0, 6) == 0) {
        *m = 3;
        return;
    }
    linalg_abs_spin(n, absA, x, y, 4); /* |A|^11 */
    if (eta0 < LINALG_THETA[1] && linalg_ell(linalg_vmax(n, x), normA, 1, 10) == 0) {
        *m = 5;
        return;
    }
    s6d_linalg_matmul(n, n, n, Am + 2 * n2, Am + 2 * n2, Am + 4 * n2);
    d8 = pow(s6d_linalg_norm1(n, n, Am + 4 * n2), 0.125);
    eta2 = fmax(d6, d8);
    linalg_abs_spin(n, absA, x, y, 4); /* |A|^15 */
    if (eta2 < LINALG_THETA[2] && linalg_ell(linalg_vmax(n, x), normA, 2, 14) == 0) {
        *m = 7;
        return;
    }
    linalg_abs_spin(n, absA, x, y, 4); /* |A|^19 */
    if (eta2 < LINALG_THETA[3] && linalg_ell(linalg_vmax(n, x), normA, 3, 18) == 0) {
        *m = 9;
        return;
    }
    s6d_linalg_matmul(n, n, n, Am + 3 * n2, Am + 2 * n2, Am + 4 * n2);
    d10 = pow(s6d_linalg_norm1(n, n, Am + 4 * n2), 0.1);
    eta4 = fmin(eta2, fmax(d8, d10));
    {
        const double r = ceil(log2(eta4 / LINALG_THETA[4]));
        *s = isfinite(r) && r > 0.0 ? (int)fmin(r, 1100.0) : 0;
    }
    if (*s != 0) {
        const double two_s = pow(2.0, -(*s));
        const double two_19s = pow(2.0, -19.0 * (*s));
        for (i = 0; i < n2; i++) {
            absA[i] *= two_s;
        }
        for (i = 0; i < n; i++) {
            x[i] *= two_19s;
        }
        normA *= two_s;
    }
    linalg_abs_spin(n, absA, x, y, 8); /* |A/2^s|^27 */
    *s += linalg_ell(linalg_vmax(n, x), normA, 4, 26);
    *m = 13;
    if (*s != 0) {
        const double s0 = pow(2.0, -*s), s1 = pow(4.0, -*s), s2 = pow(16.0, -*s), s3 = pow(64.0, -*s);
        for (i = 0; i < n2; i++) {
            Am[i] *= s0;
            Am[n2 + i] *= s1;
            Am[2 * n2 + i] *= s2;
            Am[3 * n2 + i] *= s3;
        }
    }
}

/* Padé U (odd part) into U and V (even part) into V from the powers in Am
 * (A, A², A⁴, A⁶, A⁸), degree m < 13 (Higham 2005, eq (2.6)). */
static void linalg_pade_low(size_t n, const double *Am, int m, double *U, double *V, double *tmp)
{
    const size_t n2 = n * n;
    const double *b = m == 3 ? LINALG_B3 : m == 5 ? LINALG_B5 : m == 7 ? LINALG_B7 : LINALG_B9;
    const int npow = (m - 1) / 2; /* powers A², A⁴, …, A^(m−1) held in Am[1 … npow] */
    size_t i;
    int k;
    for (i = 0; i < n2; i++) {
        double u = 0.0, v = 0.0;
        for (k = npow; k >= 1; k--) {
            const double a = Am[(size_t)k * n2 + i];
            u += (k == npow ? 1.0 : b[2 * k + 1]) * a;
            v += b[2 * k] * a;
        }
        tmp[i] = u;
        V[i] = v;
    }
    for (i = 0; i < n; i++) {
        tmp[i * n + i] += b[1];
        V[i * n + i] += b[0];
    }
    s6d_linalg_matmul(n, n, n, Am, tmp, U);
}

/* Padé 13: U = A (A⁶ (b13 A⁶ + b11 A⁴ + b9 A²) + b7 A⁶ + b5 A⁴ + b3 A² + b1 I),
 * V = A⁶ (b12 A⁶ + b10 A⁴ + b8 A²) + b6 A⁶ + b4 A⁴ + b2 A² + b0 I (Higham 2005, eq (2.6)). */
static void linalg_pade13(size_t n, const double *Am, double *U, double *V, double *t1, double *t2)
{
    const size_t n2 = n * n;
    const double *A2 = Am + n2, *A4 = Am + 2 * n2, *A6 = Am + 3 * n2;
    const double *b = LINALG_B13;
    size_t i;
    for (i = 0; i < n2; i++) {
        t1[i] = A6[i] + b[11] * A4[i] + b[9] * A2[i];        /* M */
        t2[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i]; /* Q */
    }
    s6d_linalg_matmul(n, n, n, A6, t1, U); /* A6 M */
    s6d_linalg_matmul(n, n, n, A6, t2, V); /* A6 Q */
    for (i = 0; i < n2; i++) {
        U[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i];
        V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i];
    }
    for (i = 0; i < n; i++) {
        U[i * n + i] += b[1];
        V[i * n + i] += b[0];
    }
    memcpy(t1, U, n2 * sizeof *t1);
    s6d_linalg_matmul(n, n, n, Am, t1, U);
}

/* Bandwidth test as scipy.linalg.bandwidth: *lower, *upper set when entries exist below / above. */
static void linalg_bandwidth(size_t n, const double *A, int *lower, int *upper)
{
    size_t i, j;
    *lower = *upper = 0;
    for (i = 0; i < n; i++) {
        for (j = 0; j < n; j++) {
            if (A[i * n + j] != 0.0) {
                if (j < i) {
                    *lower = 1;
                } else if (j > i) {
                    *upper = 1;
                }
            }
        }
    }
}

/* Squaring of a triangular exponential with the diagonal and the first off-diagonal
 * recomputed exactly each time (Al-Mohy & Higham 2009, Code Fragment 2.1, as scipy). */
static void linalg_square_triangular(size_t n, const double *A, int upper, int s, double *E, double *tmp)
{
    int i;
    size_t k;
    for (k = 0; k < n; k++) {
        E[k * n + k] = exp(A[k * n + k] * pow(2.0, -s));
    }
    for (i = s - 1; i >= 0; i--) {
        const double sc = pow(2.0, -i);
        memcpy(tmp, E, n * n * sizeof *tmp);
        s6d_linalg_matmul(n, n, n, tmp, tmp, E);
        for (k = 0; k < n; k++) {
            E[k * n + k] = exp(A[k * n + k] * sc);
        }
        for (k = 0; k + 1 < n; k++) { /* Higham (10.42): exp_sinch of neighbouring diagonal entries */
            const double x0 = A[k * n + k] * sc, x1 = A[(k + 1) * n + k + 1] * sc;
            const double sd = (upper ? A[k * n + k + 1] : A[(k + 1) * n + k]) * sc;
            const double d = x1 - x0;
            const double es = d == 0.0 ? exp(x0) : (exp(x1) - exp(x0)) / d;
            if (upper) {
                E[k * n + k + 1] = es * sd;
            } else {
                E[(k + 1) * n + k] = es * sd;
            }
        }
    }
}

static int linalg_check_finite(size_t n, const double *A, s6d_error *err)
{
    size_t i;
    for (i = 0; i < n * n; i++) {
        if (!isfinite(A[i])) {
            linalg_fail(err, "expm: entry (%lu, %lu) = %g", (unsigned long)(i / n), (unsigned long)(i % n), A[i]);
            return S6D_ERROR;
        }
    }
    return S6D_OK;
}

S6D_API int s6d_linalg_expm_degree(size_t n, const double *A, int *m, int *s, double *work, s6d_error *err)
{
    const size_t n2 = n * n;
    int lower, upper;
    if (linalg_check_finite(n, A, err) != S6D_OK) {
        return S6D_ERROR;
    }
    linalg_bandwidth(n, A, &lower, &upper);
    *m = *s = 0;
    if (lower || upper) {
        memcpy(work, A, n2 * sizeof *work);
        linalg_pick_pade(n, work, work + 5 * n2, work + 7 * n2, work + 7 * n2 + n, m, s);
    }
    return S6D_OK;
}

S6D_API int s6d_linalg_expm(size_t n, const double *A, double *E, double *work, size_t *piv, s6d_error *err)
{
    const size_t n2 = n * n;
    double *Am = work, *U = work + 5 * n2, *tmp = work + 6 * n2, *x = work + 7 * n2, *y = x + n;
    double *V = Am + n2; /* A² is free once U, V are formed */
    int lower, upper, m, s, k;
    size_t i, j;
    if (linalg_check_finite(n, A, err) != S6D_OK) {
        return S6D_ERROR;
    }
    linalg_bandwidth(n, A, &lower, &upper);
    if (!lower && !upper) {
        memset(E, 0, n2 * sizeof *E);
        for (i = 0; i < n; i++) {
            E[i * n + i] = exp(A[i * n + i]);
        }
        return S6D_OK;
    }
    memcpy(Am, A, n2 * sizeof *Am);
    linalg_pick_pade(n, Am, U, x, y, &m, &s); /* U: |A| scratch here */
    for (i = 0; i < (size_t)(m == 7 || m == 9 ? 5 : 4) * n2; i++) { /* the powers the Padé form uses */
        if (!isfinite(Am[i])) {
            linalg_fail(err, "expm: the powers of the matrix overflow (its 1-norm is %g)", s6d_linalg_norm1(n, n, A));
            return S6D_ERROR;
        }
    }
    if (m == 13) {
        linalg_pade13(n, Am, U, tmp, E, Am + 4 * n2);
        memcpy(V, tmp, n2 * sizeof *V);
    } else {
        linalg_pade_low(n, Am, m, U, tmp, E);
        memcpy(V, tmp, n2 * sizeof *V);
    }
    /* exp ≈ (V − U)⁻¹ (V + U) = I + 2 (V − U)⁻¹ U */
    for (i = 0; i < n2; i++) {
        V[i] -= U[i];
    }
    if (s6d_linalg_lu(n, V, piv, err) != S6D_OK) {
        return S6D_ERROR;
    }
    s6d_linalg_lu_solve(n, V, piv, n, U);
    for (i = 0; i < n2; i++) {
        E[i] = 2.0 * U[i];
    }
    for (i = 0; i < n; i++) {
        E[i * n + i] += 1.0;
    }
    if (s != 0) {
        if (!lower || !upper) {
            linalg_square_triangular(n, A, !lower, s, E, tmp);
        } else {
            for (k = 0; k < s; k++) {
                memcpy(tmp, E, n2 * sizeof *tmp);
                s6d_linalg_matmul(n, n, n, tmp, tmp, E);
            }
        }
    }
    if (!lower || !upper) { /* zero the other triangle exactly */
        for (i = 0; i < n; i++) {
            for (j = 0; j < n; j++) {
                if ((!lower && j < i) || (!upper && j > i)) {
                    E[i * n + j] = 0.0;
                }
            }
        }
    }
    return S6D_OK;
}
