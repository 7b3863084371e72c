"""Scores of one run (pure numpy): docs/model.md §6, docs/interfaces.md §6.

Input is plain arrays — ``t`` (N,), ``reference`` r(t_k) (N, 6), ``pose_measured`` and
``pose_true`` (N, 6) — from the direct loop or the FMU harness alike, plus the scenario's
:class:`controller.references.Reference` (which says how to score it) and the
:class:`harness.policy.HarnessPolicy` (the scoring constants of the parameter file).

Per axis (x, y, alpha, theta_x, theta_y, z): max and RMS of |r − y| over the window
t ≥ window_start, for the measured and the true pose; ``range`` is the reference's
peak-to-peak over the whole recorded run on that axis and ``max_error_pct`` is
100 · max_error / range. Defaults and choices:

- window_start defaults to the reference's first period (``period_s``), or 0 when it
  has none (E1, E2, E3, CSV references).
- E6 (``kind == "segments"``): each axis is scored inside its own segment only, from
  segment start + window_start to the segment's end; its range is its own sine's.
- ``None``, never NaN, where there is nothing to score: no sample in the window
  (``reason`` says why), or ``max_error_pct`` on an axis whose reference does not move.
- E1: ``settling_time_s`` per stepped axis — true pose, last exit from the band
  ±``e1_settle_band``·|step| about the new level, linearly interpolated between the two
  samples around it, measured from the step instant, up to ``e1_settle_guard_s`` before
  the reference moves again (a previewing controller starts that move early); None
  (with a reason) when the run ends outside the band or has no sample after the step.
- E3: ``steps_distinguishable`` per axis — step j counts when the mean of the measured
  pose over the last ``e3_window_s`` of its hold differs from step j−1's by more than
  ``e3_sigma_factor`` standard deviations of the measured pose in that window of step j.
- E2: ``strokes`` per axis — the pose at the end of the + hold minus that at the end of
  the − hold (true and measured), against §3's stroke.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..controller.references import Reference
from ..plant_model.conventions import POSE_AXES
from .policy import HarnessPolicy, shipped_policy

__all__ = ["score", "axis_errors", "settling_time", "staircase_steps", "strokes_reached"]

_EMPTY_AXIS = dict.fromkeys(
    ("max_error", "rms_error", "range", "max_error_pct", "max_error_true", "max_error_true_pct", "rms_error_true")
)


def _get(result: Any, name: str) -> np.ndarray:
    value = result[name] if isinstance(result, Mapping) else getattr(result, name)
    return np.asarray(value, dtype=float)


def _f(x: float) -> float:
    return float(x)


def axis_errors(
    t: np.ndarray, r: np.ndarray, y_meas: np.ndarray, y_true: np.ndarray, mask: np.ndarray, moving: bool, ptp: float
) -> dict[str, float | None]:
    """The seven error entries of one axis over the samples in ``mask`` (1-D arrays)."""
    out: dict[str, float | None] = dict(_EMPTY_AXIS)
    out["range"] = _f(ptp)
    if not mask.any():
        return out
    e_m = np.abs(r[mask] - y_meas[mask])
    e_t = np.abs(r[mask] - y_true[mask])
    out["max_error"], out["rms_error"] = _f(e_m.max()), _f(np.sqrt(np.mean(e_m**2)))
    out["max_error_true"], out["rms_error_true"] = _f(e_t.max()), _f(np.sqrt(np.mean(e_t**2)))
    if moving and ptp > 0:
        out["max_error_pct"] = 100.0 * out["max_error"] / ptp
        out["max_error_true_pct"] = 100.0 * out["max_error_true"] / ptp
    return out


def settling_time(
    t: np.ndarray, y: np.ndarray, t_step: float, t_end: float, level: float, step: float, band: float
) -> tuple[float | None, str | None]:
    """Last exit of ``y`` from level ± band·|step| within [t_step, t_end), from t_step."""
    sel = (t >= t_step) & (t < t_end)
    ts, e = t[sel], np.abs(y[sel] - level)
    if ts.size == 0:
        return None, "no sample after the step"
    tol = band * abs(step)
    out = np.nonzero(e > tol)[0]
    if out.size == 0:
        return 0.0, None
    j = int(out[-1])
    if j == ts.size - 1:
        return None, f"not settled: outside the ±{100 * band:g} % band at the segment's last sample"
    crossing = ts[j] + (e[j] - tol) / (e[j] - e[j + 1]) * (ts[j + 1] - ts[j])
    return _f(crossing - t_step), None


def staircase_steps(
    t: np.ndarray, y_meas: np.ndarray, stairs: list, window_s: float, sigma_factor: float
) -> dict[str, Any]:
    """E3 detection on one axis; ``stairs`` its StairSteps ordered by index (0 = base)."""
    means, stds, ok = [], [], []
    for s in stairs:
        sel = (t >= s.t_end - window_s) & (t < s.t_end)
        v = y_meas[sel]
        means.append(_f(v.mean()) if v.size else None)
        stds.append(_f(v.std()) if v.size >= 2 else None)
    for j in range(1, len(stairs)):
        if means[j] is None or means[j - 1] is None or stds[j] is None:
            ok.append(None)
        else:
            ok.append(bool(abs(means[j] - means[j - 1]) > sigma_factor * stds[j]))
    return {
        "distinguishable": sum(1 for x in ok if x),
        "total": len(stairs) - 1,
        "steps": ok,
        "means": means,
        "stds": stds,
    }


def strokes_reached(t: np.ndarray, y_meas: np.ndarray, y_true: np.ndarray, ref: Reference) -> dict[str, Any]:
    """E2: pose at the end of the + hold minus at the end of the − hold, per DOF."""
    out: dict[str, Any] = {}
    for seg in ref.segments:
        mid = 0.5 * (seg.t_start + seg.t_end)
        i_plus = np.nonzero((t >= seg.t_start) & (t < mid))[0]
        i_minus = np.nonzero((t >= mid) & (t < seg.t_end))[0]
        expected = ref.strokes[seg.axis] if ref.strokes is not None else None
        entry: dict[str, float | None] = dict.fromkeys(("reached", "reached_measured", "ratio"))
        entry["expected"] = expected
        if i_plus.size and i_minus.size:
            a, b = i_plus[-1], i_minus[-1]
            entry["reached"] = _f(y_true[a, seg.axis] - y_true[b, seg.axis])
            entry["reached_measured"] = _f(y_meas[a, seg.axis] - y_meas[b, seg.axis])
            if expected:
                entry["ratio"] = entry["reached"] / expected
        out[POSE_AXES[seg.axis]] = entry
    return out


def _axes_scores(
    t: np.ndarray, r: np.ndarray, ym: np.ndarray, yt: np.ndarray, ref: Reference, w: float
) -> tuple[dict[str, dict[str, float | None]], list[str]]:
    """The seven entries of every axis over its error window, and why an axis has none."""
    axes: dict[str, dict[str, float | None]] = {}
    reasons: list[str] = []
    segments = {s.axis: s for s in ref.segments} if ref.kind == "segments" else {}
    for j, name in enumerate(POSE_AXES):
        if j in segments:
            seg = segments[j]
            in_seg = (t >= seg.t_start) & (t < seg.t_end)
            mask = in_seg & (t >= seg.t_start + w)
            where = f"{seg.t_start + w:g} s … {seg.t_end:g} s"
        else:
            in_seg = np.ones(t.size, dtype=bool)
            mask = t >= w
            where = f"t ≥ {w:g} s"
        ptp = _f(np.ptp(r[in_seg, j])) if in_seg.any() else 0.0
        axes[name] = axis_errors(t, r[:, j], ym[:, j], yt[:, j], mask, j in ref.moving_axes, ptp)
        if not mask.any():
            end = f"{t[-1]:g} s" if t.size else "no samples"
            reasons.append(f"{name}: no sample in the error window {where} (run ends at {end})")
    return axes, reasons


def _settling_times(
    t: np.ndarray, r: np.ndarray, yt: np.ndarray, ref: Reference, pol: HarnessPolicy
) -> tuple[dict[str, float | None], dict[str, str]]:
    """E1: the settling time of every step (true pose), and why one has none."""
    settle: dict[str, float | None] = {}
    why: dict[str, str] = {}
    for s in ref.steps:
        before = r[t < s.time_s, s.axis]
        level = (before[-1] if before.size else 0.0) + s.size
        end = s.end_s - pol.e1_settle_guard_s  # not the anticipation of the next move (preview)
        value, reason = settling_time(t, yt[:, s.axis], s.time_s, end, level, s.size, pol.e1_settle_band)
        settle[POSE_AXES[s.axis]] = value
        if reason:
            why[POSE_AXES[s.axis]] = reason
    return settle, why


def score(
    scenario_reference: Reference,
    result_arrays: Any,
    window_start: float | None = None,
    policy: HarnessPolicy | None = None,
) -> dict[str, Any]:
    """All scores of one run (docs/interfaces.md §6). ``result_arrays``: mapping or object with
    ``t``, ``reference``, ``pose_measured``, ``pose_true``.

    Returns ``{"scenario", "window_start_s", "axes": {AXIS: {...7 entries}}, "reason"}``
    plus ``settling_time_s`` (E1), ``steps_distinguishable`` (E3) or ``strokes`` (E2).
    The band, guard, window and σ factor are ``policy``'s (None: the shipped file's).
    """
    ref = scenario_reference
    pol = policy if policy is not None else shipped_policy()
    t = _get(result_arrays, "t").reshape(-1)
    r = _get(result_arrays, "reference").reshape(t.size, 6)
    ym = _get(result_arrays, "pose_measured").reshape(t.size, 6)
    yt = _get(result_arrays, "pose_true").reshape(t.size, 6)
    w = window_start if window_start is not None else (ref.period_s if ref.period_s is not None else 0.0)
    w = float(w)
    axes, reasons = _axes_scores(t, r, ym, yt, ref, w)
    out: dict[str, Any] = {
        "scenario": ref.name,
        "window_start_s": w,
        "axes": axes,
        "reason": "; ".join(reasons) if reasons else None,
    }
    if ref.kind == "steps":
        settle, why = _settling_times(t, r, yt, ref, pol)
        out["settling_time_s"] = settle
        out["settling_reason"] = why or None
    elif ref.kind == "staircase":
        out["steps_distinguishable"] = {
            POSE_AXES[a]: staircase_steps(
                t,
                ym[:, a],
                sorted((s for s in ref.staircase if s.axis == a), key=lambda s: s.index),
                pol.e3_window_s,
                pol.e3_sigma_factor,
            )
            for a in sorted({s.axis for s in ref.staircase})
        }
    elif ref.kind == "strokes":
        out["strokes"] = strokes_reached(t, ym, yt, ref)
    return out
