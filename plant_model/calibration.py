"""Calibration: derive the fitted parameter rows from the paper's targets (docs/model.md §3).

- exactly, from the hinge-only modes (k_s = 0, Table I) and the paper's numbers:
  k_jz (FEA load stiffness 19.42 N/µm ÷ 3), m_z (z mode), k_ja (α mode), I_x = I_y and k_t
  (the coupled tilt / translation pair), k_c,out (13.2 µm Z stroke);
- by least squares (``scipy.optimize.least_squares``) on the log ratios of the X, Y, θz,
  θx, θy strokes to the paper's: r, Tz and k_amp (leg 1, legs 2-3), the exact rows refitted
  at every evaluation (modes held). Spec: about r = 0.0375, Tz = 0.0897,
  k_amp = 0.770 / 0.570, ±4.6 % residuals.

The shipped file keeps the spec's compromise r, Tz, k_amp (every stroke within 10 %);
:func:`fit_exact_rows` on it reproduces its fitted rows. Command line:
``python -m stage6dof.plant_model.calibration --out FILE [--params BASE] [--overrides TOML]
[--keep-geometry]``.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType

import numpy as np
import scipy.linalg
import scipy.optimize

from .dynamics import StageDynamics
from .parameters import StageParameters, load_parameters, write_parameter_file

__all__ = ["TARGETS", "fit_exact_rows", "calibrate", "residuals", "write_calibrated", "main"]

#: The paper's reported numbers the calibration aims at (docs/model.md §3, paper Table I and
#: §5). Targets, not model constants: the model's values are fitted to them.
TARGETS: Mapping[str, object] = MappingProxyType(
    {
        # Table I, hinge-only FEA modes, Hz: θx/θy 323.31/323.33, x/y 1120.1/1120.3 (pair means used)
        "mode_tilt_hz": (323.31 + 323.33) / 2,
        "mode_alpha_hz": 526.4,
        "mode_z_hz": 677.75,
        "mode_xy_hz": (1120.1 + 1120.3) / 2,
        # FEA load stiffness of the out-of-plane stage, N/m (three legs in parallel)
        "z_load_stiffness": 19.42e6,
        # strokes, pose order x, y, α, θx, θy, z (m, rad): paper §5 / experiment E2
        "strokes": (8.2e-6, 10.5e-6, 225e-6, 107e-6, 100e-6, 13.2e-6),
    }
)

_X, _Y, _ALPHA, _TX, _TY, _Z = range(6)


def _hinge_block_modes(p: StageParameters) -> tuple[float, float]:
    """Hinge-only (k_s = 0) frequencies of the coupled x-θy pair (Hz, ascending)."""
    dyn = StageDynamics(p, with_peas=False)
    K = dyn.stiffness(False)
    idx = [_X, _TY]
    w2 = scipy.linalg.eigh(K[np.ix_(idx, idx)], np.diag([p.inertia.m_p, p.inertia.I_y]), eigvals_only=True)
    f = np.sqrt(np.maximum(w2, 0.0)) / (2 * math.pi)
    return float(f[0]), float(f[1])


def fit_exact_rows(p: StageParameters, targets: Mapping[str, object] = TARGETS) -> StageParameters:
    """k_jz, m_z, k_ja, I_x = I_y, k_t, k_c,out fitted exactly for the geometry and k_amp of ``p``."""
    k_jz = float(targets["z_load_stiffness"]) / 3.0
    # z is decoupled (T's z column is (0,0,0,1,1,1), T_t has none): K_zz = 3 k_jz
    m_z = 3.0 * k_jz / (2 * math.pi * float(targets["mode_z_hz"])) ** 2
    # α is decoupled (T's α column r(1,1,1,0,0,0) is orthogonal to the others): K_αα = 3 r² k_ja
    k_ja = (2 * math.pi * float(targets["mode_alpha_hz"])) ** 2 * p.inertia.I_zp / (3.0 * p.geometry.r**2)
    p = p.with_values(k_jz=k_jz, m_z=m_z, k_ja=k_ja)
    # the coupled x-θy (and by symmetry y-θx) pair: solve (I_y, k_t) for the two Table I modes
    f_lo, f_hi = float(targets["mode_tilt_hz"]), float(targets["mode_xy_hz"])

    def res(v: np.ndarray) -> np.ndarray:
        q = p.with_values(I_x=math.exp(v[0]), I_y=math.exp(v[0]), k_t=math.exp(v[1]))
        a, b = _hinge_block_modes(q)
        return np.array([math.log(a / f_lo), math.log(b / f_hi)])

    sol = scipy.optimize.least_squares(
        res, np.log([p.inertia.I_y, max(p.stiffness.k_t, 1.0)]), xtol=1e-15, ftol=1e-15, gtol=1e-15, method="lm"
    )
    I_xy, k_t = math.exp(sol.x[0]), math.exp(sol.x[1])
    p = p.with_values(I_x=I_xy, I_y=I_xy, k_t=k_t)
    # k_c,out from the Z stroke (legs 4-6 together, k_s,out in series with the contact)
    z_target = float(targets["strokes"][_Z])

    def z_err(log_kc: float) -> float:
        return math.log(StageDynamics(p.with_values(k_c_out=math.exp(log_kc))).strokes()[_Z] / z_target)

    k_pzt_out = p.stiffness.k_pzt_out
    lo, hi = math.log(k_pzt_out * 1e-4), math.log(k_pzt_out * 1e4)
    if z_err(lo) * z_err(hi) > 0:
        raise ValueError(f"Z stroke target {z_target!r} m is out of reach with k_pzt_out = {k_pzt_out!r}")
    log_kc = scipy.optimize.brentq(z_err, lo, hi, xtol=1e-14, rtol=1e-15)
    return p.with_values(k_c_out=math.exp(log_kc))


def residuals(p: StageParameters, targets: Mapping[str, object] = TARGETS) -> np.ndarray:
    """log(model stroke / paper stroke) for the six DOFs (linear static plant, docs/model.md §3)."""
    return np.log(StageDynamics(p).strokes() / np.asarray(targets["strokes"], dtype=float))


def calibrate(
    base: StageParameters | None = None, targets: Mapping[str, object] = TARGETS, fit_geometry: bool = True
) -> StageParameters:
    """The fitted parameter set: exact rows, plus r, Tz, k_amp by least squares (``fit_geometry``).

    Least squares over (ln r, ln Tz, ln k_amp,1, ln k_amp,2-3) on the X, Y, θz, θx, θy log
    stroke ratios, the exact rows refitted at each evaluation (modes held); k_amp,4-6 stays.
    """
    p = load_parameters() if base is None else base
    if not fit_geometry:
        return fit_exact_rows(p, targets)

    def candidate(v: np.ndarray) -> StageParameters:
        r, Tz, a1, a23 = np.exp(v)
        k_amp = (float(a1), float(a23), float(a23)) + tuple(p.actuator.k_amp[3:])
        return fit_exact_rows(p.with_values(r=float(r), Tz=float(Tz), k_amp=k_amp), targets)

    def res(v: np.ndarray) -> np.ndarray:
        return residuals(candidate(v), targets)[:_Z]

    x0 = np.log([p.geometry.r, p.geometry.Tz, p.actuator.k_amp[0], p.actuator.k_amp[1]])
    sol = scipy.optimize.least_squares(res, x0, xtol=1e-12, ftol=1e-12, gtol=1e-12, diff_step=1e-7)
    note = "least squares on the X, Y, θz, θx, θy stroke log ratios (plant_model.calibration)"
    return candidate(sol.x).with_metadata(("r", "Tz", "k_amp"), source="fitted", note=note)


def write_calibrated(path: str | Path, base: StageParameters | None = None, fit_geometry: bool = True) -> Path:
    """Calibrate and write the result as a parameter file."""
    return write_parameter_file(calibrate(base, fit_geometry=fit_geometry), path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m stage6dof.plant_model.calibration", description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, help="parameter file to write")
    ap.add_argument("--params", default=None, help="base parameter file (default: the shipped one)")
    ap.add_argument("--overrides", default=None, help="inline TOML overrides of the base (e.g. 'k_c_in = 5e7')")
    ap.add_argument("--keep-geometry", action="store_true", help="refit the exact rows only (keep r, Tz, k_amp)")
    args = ap.parse_args(argv)
    base = load_parameters(args.params, overrides=args.overrides)
    p = calibrate(base, fit_geometry=not args.keep_geometry)
    write_parameter_file(p, args.out)
    s = StageDynamics(p).strokes()
    res = residuals(p)
    g, i, k = p.geometry, p.inertia, p.stiffness
    print(f"r = {g.r:.6g} m, Tz = {g.Tz:.6g} m, k_amp = {', '.join(f'{a:.4g}' for a in p.actuator.k_amp)}")
    print(f"m_z = {i.m_z:.6g} kg, I_x = I_y = {i.I_x:.6g} kg m2, k_ja = {k.k_ja:.6g} N/m, k_t = {k.k_t:.6g} N/m")
    print(f"k_jz = {k.k_jz:.6g} N/m, k_c_out = {k.k_c_out:.6g} N/m")
    labels = ("X µm", "Y µm", "θz µrad", "θx µrad", "θy µrad", "Z µm")
    print(
        "strokes: "
        + ", ".join(
            f"{lab} {v * 1e6:.2f} ({100 * math.expm1(e):+.1f} %)" for lab, v, e in zip(labels, s, res, strict=True)
        )
    )
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
