"""Native dense linear algebra (plant_model/c/s6d_linalg.c) against numpy and scipy.

The matrix exponential is the one the plant's exact ZOH uses (docs/model.md §2): the same
Padé degree and scaling as ``scipy.linalg.expm`` (Al-Mohy & Higham 2009), checked on the
plant's own block matrices and on random ones; symmetric matrices also against their
exact exponential ``Q exp(D) Qᵀ``.
"""

from __future__ import annotations

import ctypes

import numpy as np
import pytest
import scipy.linalg
from scipy.linalg._matfuncs_expm import pick_pade_structure

from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant
from tests.cbuild import ROOT, compile_shared

C_DIR = ROOT / "plant_model" / "c"
_D = ctypes.POINTER(ctypes.c_double)


class _Err(ctypes.Structure):
    _fields_ = [("msg", ctypes.c_char * 512)]


class Linalg:
    """ctypes calls into s6d_linalg with numpy arrays (row-major, float64)."""

    def __init__(self, path) -> None:
        self.lib = lib = ctypes.CDLL(str(path))
        sz = ctypes.c_size_t
        lib.s6d_linalg_expm.argtypes = [sz, _D, _D, _D, ctypes.POINTER(sz), ctypes.POINTER(_Err)]
        ip = ctypes.POINTER(ctypes.c_int)
        lib.s6d_linalg_expm_degree.argtypes = [sz, _D, ip, ip, _D, ctypes.POINTER(_Err)]
        lib.s6d_linalg_sym_eig.argtypes = [sz, _D, _D, _D, _D, ctypes.POINTER(_Err)]
        lib.s6d_linalg_inverse.argtypes = [sz, _D, _D, _D, ctypes.POINTER(sz), ctypes.POINTER(_Err)]
        lib.s6d_linalg_matmul.argtypes = [sz, sz, sz, _D, _D, _D]
        lib.s6d_linalg_matmul.restype = None
        lib.s6d_linalg_dot.argtypes = [sz, _D, _D]
        lib.s6d_linalg_dot.restype = ctypes.c_double
        lib.s6d_linalg_dot_cols.argtypes = [sz, sz, _D, sz, _D, _D]
        lib.s6d_linalg_dot_cols.restype = None
        self.err = _Err()

    @staticmethod
    def _p(a: np.ndarray):
        return a.ctypes.data_as(_D)

    def _fail(self, rc: int) -> None:
        if rc != 0:
            raise ValueError(self.err.msg.decode())

    def expm(self, A: np.ndarray) -> np.ndarray:
        A = np.ascontiguousarray(A, dtype=float)
        n = A.shape[0]
        E, work, piv = np.empty_like(A), np.empty(7 * n * n + 2 * n), (ctypes.c_size_t * n)()
        self._fail(self.lib.s6d_linalg_expm(n, self._p(A), self._p(E), self._p(work), piv, ctypes.byref(self.err)))
        return E

    def degree(self, A: np.ndarray) -> tuple[int, int]:
        A = np.ascontiguousarray(A, dtype=float)
        n = A.shape[0]
        m, s, work = ctypes.c_int(), ctypes.c_int(), np.empty(7 * n * n + 2 * n)
        rc = self.lib.s6d_linalg_expm_degree(n, self._p(A), ctypes.byref(m), ctypes.byref(s), self._p(work), None)
        self._fail(rc)
        return m.value, s.value

    def sym_eig(self, S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        S = np.ascontiguousarray(S, dtype=float)
        n = S.shape[0]
        w, V, work = np.empty(n), np.empty((n, n)), np.empty(n * n)
        self._fail(self.lib.s6d_linalg_sym_eig(n, self._p(S), self._p(w), self._p(V), self._p(work), self.err))
        return w, V

    def inverse(self, A: np.ndarray) -> np.ndarray:
        A = np.ascontiguousarray(A, dtype=float)
        n = A.shape[0]
        out, work, piv = np.empty_like(A), np.empty(n * n), (ctypes.c_size_t * n)()
        self._fail(self.lib.s6d_linalg_inverse(n, self._p(A), self._p(out), self._p(work), piv, self.err))
        return out

    def matmul(self, A: np.ndarray, B: np.ndarray) -> np.ndarray:
        A, B = np.ascontiguousarray(A, dtype=float), np.ascontiguousarray(B, dtype=float)
        C = np.empty((A.shape[0], B.shape[1]))
        self.lib.s6d_linalg_matmul(A.shape[0], A.shape[1], B.shape[1], self._p(A), self._p(B), self._p(C))
        return C

    def dot(self, a: np.ndarray, b: np.ndarray) -> float:
        a, b = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)
        return self.lib.s6d_linalg_dot(a.size, self._p(a), self._p(b))

    def dot_cols(self, A: np.ndarray, x: np.ndarray, ldt: int) -> np.ndarray:
        """A x through s6d_linalg_dot_cols, A handed over as its transpose in an n × ldt array."""
        m, n = A.shape
        At = np.full((n, ldt), np.nan)  # the padding columns must not be read
        At[:, :m] = A.T
        x, y = np.ascontiguousarray(x, dtype=float), np.empty(m)
        self.lib.s6d_linalg_dot_cols(m, n, self._p(At), ldt, self._p(x), self._p(y))
        return y


@pytest.fixture(scope="module")
def la(tmp_path_factory) -> Linalg:
    out = tmp_path_factory.mktemp("linalg")
    return Linalg(compile_shared([C_DIR / "s6d_linalg.c"], out, include=[C_DIR], flags=["-pedantic"]))


def _rel1(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b, 1) / np.linalg.norm(b, 1))


def _scipy_degree(A: np.ndarray) -> tuple[int, int]:
    Am = np.empty((5, *A.shape))
    Am[0] = A
    return tuple(int(v) for v in pick_pade_structure(Am))


def _plant_blocks() -> list[tuple[str, np.ndarray, float]]:
    """[[A, B], [0, 0]]·dt of the plant (creep on and off) for the sub-steps the tests use."""
    out = []
    for creep in (True, False):
        plant = StagePlant(load_parameters().with_values(creep=creep))
        A, B = plant._A, plant._B
        n, m = B.shape
        for dt in (1e-4, 3.3e-4 / 4, 2.5e-5, 1e-6, 1e-7, 1e-3):
            blk = np.zeros((n + m, n + m))
            blk[:n, :n] = A * dt
            blk[:n, n:] = B * dt
            out.append((f"creep={creep} dt={dt:g}", blk, dt))
    return out


def test_expm_on_the_plant_blocks_equals_scipy(la):
    """Sub-steps up to the default max_substep_s (1e-4 s): 1e-14; a 1e-3 s sub-step: 5e-14."""
    worst = 0.0
    for label, blk, dt in _plant_blocks():
        assert la.degree(blk) == _scipy_degree(blk), label
        err = _rel1(la.expm(blk), scipy.linalg.expm(blk))
        worst = max(worst, err)
        assert err <= (1e-14 if dt <= 1e-4 else 5e-14), label
    print(f"expm, plant blocks: max 1-norm relative difference to scipy {worst:.2e}")


def test_expm_degree_and_scaling_are_scipys(la):
    rng = np.random.default_rng(2)
    for _ in range(2000):
        n = int(rng.integers(2, 25))
        A = rng.standard_normal((n, n)) * 10 ** rng.uniform(-4, 4)
        if rng.random() < 0.2:
            A = np.triu(A) if rng.random() < 0.5 else np.tril(A)
        assert la.degree(A) == _scipy_degree(A)


@pytest.mark.parametrize("norm", [1e-3, 1e-2, 0.1, 0.5, 1.0, 2.0, 5.0, 10.0])
def test_expm_random_matrices_equal_scipy(la, norm):
    """Relative 1-norm difference ≤ 5e-15·max(1, ‖A‖₁) (the exponential's conditioning grows with ‖A‖)."""
    rng = np.random.default_rng(int(norm * 1000))
    worst = 0.0
    for _ in range(30):
        n = int(rng.integers(2, 40))
        A = rng.standard_normal((n, n))
        A *= norm / np.linalg.norm(A, 1)
        worst = max(worst, _rel1(la.expm(A), scipy.linalg.expm(A)))
    print(f"expm, random n ≤ 40, ‖A‖₁ = {norm:g}: max relative difference to scipy {worst:.2e}")
    assert worst <= 5e-15 * max(1.0, norm)


def _expm_extended(A: np.ndarray) -> np.ndarray:
    """Reference exp(A) in extended precision (np.longdouble): Taylor to 40 terms of A/2^s, ‖A/2^s‖₁ ≤ 1/16."""
    X = np.asarray(A, dtype=np.longdouble)
    s = max(0, int(np.ceil(np.log2(max(float(np.abs(X).sum(axis=0).max()), 1e-300)))) + 4)
    X = X / np.longdouble(2) ** s
    E = np.eye(X.shape[0], dtype=np.longdouble)
    T = E.copy()
    for k in range(1, 40):
        T = T @ X / k
        E = E + T
    for _ in range(s):
        E = E @ E
    return E


def _rel1_ext(E: np.ndarray, ref: np.ndarray) -> float:
    d = np.asarray(E, dtype=np.longdouble) - ref
    return float(np.abs(d).sum(axis=0).max() / np.abs(ref).sum(axis=0).max())


@pytest.mark.parametrize("kind", ["symmetric", "upper", "lower", "general"])
def test_expm_against_extended_precision(la, kind):
    """Error to an extended-precision reference: ≤ 2e-15·max(1, ‖A‖₁), the worst no more than twice scipy's.

    (For triangular matrices both use the exact diagonal and first off-diagonal while squaring,
    Al-Mohy & Higham 2009 Code Fragment 2.1; here scipy's error is the larger, up to ~3e-13.)
    """
    rng = np.random.default_rng({"symmetric": 6, "upper": 7, "lower": 8, "general": 9}[kind])
    worst = worst_scipy = 0.0
    for norm in (0.1, 1.0, 3.0, 10.0, 50.0, 300.0):
        for _ in range(6):
            n = int(rng.integers(2, 12))
            A = rng.standard_normal((n, n))
            if kind == "symmetric":
                A = A + A.T
            elif kind == "upper":
                A = np.triu(A)
            elif kind == "lower":
                A = np.tril(A)
            else:
                A = A - (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n)  # stable: exp(A) not huge
            A *= norm / np.linalg.norm(A, 1)
            ref = _expm_extended(A)
            mine, theirs = _rel1_ext(la.expm(A), ref), _rel1_ext(scipy.linalg.expm(A), ref)
            worst, worst_scipy = max(worst, mine), max(worst_scipy, theirs)
            assert mine <= 2e-15 * max(1.0, norm), (norm, n)
    print(f"expm, {kind}: max error to extended precision {worst:.2e} (scipy {worst_scipy:.2e})")
    assert worst <= 2.0 * worst_scipy


def test_expm_diagonal_and_nilpotent(la):
    rng = np.random.default_rng(3)
    D = np.diag(rng.standard_normal(5) * 4)
    assert np.array_equal(la.expm(D), np.diag(np.exp(np.diag(D))))
    N = np.triu(rng.standard_normal((6, 6)), 1)  # nilpotent: |A|^k = 0 (the ℓ-bound's log2(0))
    assert la.degree(N) == _scipy_degree(N)
    assert _rel1(la.expm(N), scipy.linalg.expm(N)) <= 1e-15
    assert np.all(la.expm(N)[np.tril_indices(6, -1)] == 0.0)


def test_expm_refuses_non_finite(la):
    A = np.eye(3)
    A[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"expm: entry \(1, 2\) = nan"):
        la.expm(A)


def test_sym_eig_equals_numpy(la):
    rng = np.random.default_rng(4)
    for n in (1, 2, 6, 12, 20):
        X = rng.standard_normal((n, n)) * 10 ** rng.uniform(-3, 9)
        S = X + X.T
        w, V = la.sym_eig(S)
        w_ref = np.linalg.eigvalsh(S)
        scale = np.abs(w_ref).max()
        assert np.all(np.diff(w) >= 0)
        assert np.abs(w - w_ref).max() <= 1e-14 * n * scale
        assert np.abs(V.T @ V - np.eye(n)).max() <= 1e-14 * n
        assert np.abs(S @ V - V * w).max() <= 1e-14 * n * scale


def test_inverse_and_matmul_equal_numpy(la):
    rng = np.random.default_rng(5)
    for n in (1, 3, 7, 16):
        A = rng.standard_normal((n, n)) + n * np.eye(n)
        assert np.abs(la.inverse(A) - np.linalg.inv(A)).max() <= 1e-14 * np.abs(np.linalg.inv(A)).max() * n
        B = rng.standard_normal((n, 4))
        assert np.abs(la.matmul(A, B) - A @ B).max() <= 1e-15 * n * np.abs(A).max() * np.abs(B).max()
    with pytest.raises(ValueError, match=r"LU: pivot 1 of an 2 x 2 matrix is 0"):
        la.inverse(np.array([[1.0, 2.0], [2.0, 4.0]]))


def _dot_in_order(a: np.ndarray, b: np.ndarray) -> float:
    """s6d_linalg_dot's documented order in Python floats: four partial sums, then the tail."""
    s = [0.0, 0.0, 0.0, 0.0]
    n4 = a.size - a.size % 4
    for j in range(0, n4, 4):
        for k in range(4):
            s[k] += float(a[j + k]) * float(b[j + k])
    total = (s[0] + s[1]) + (s[2] + s[3])
    for j in range(n4, a.size):
        total += float(a[j]) * float(b[j])
    return total


def test_dot_cols_is_the_dot_of_each_row_bit_for_bit(la):
    rng = np.random.default_rng(9)
    for m in (1, 3, 4, 5, 8, 11, 24):
        for n in (0, 1, 3, 4, 6, 7, 18, 24, 66):
            A, x = rng.standard_normal((m, n)) * 10.0 ** rng.integers(-6, 6, (m, n)), rng.standard_normal(n)
            for ldt in (m, m + 3):
                y = la.dot_cols(A, x, ldt)
                assert [float(v) for v in y] == [_dot_in_order(A[i], x) for i in range(m)], (m, n, ldt)
                assert [float(v) for v in y] == [la.dot(A[i], x) for i in range(m)], (m, n, ldt)
                bound = 2 * max(n, 1) * np.finfo(float).eps * (np.abs(A) @ np.abs(x))  # a dot product's error bound
                assert np.all(np.abs(y - A @ x) <= bound)
