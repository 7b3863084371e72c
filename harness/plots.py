"""Plots of one run (µm/µrad at this presentation edge only, spec §0).

reference vs response per moving axis, error over time, the XY/XZ/YZ path, E1's step
responses with the settling band (±2 %, :class:`harness.policy.HarnessPolicy`), E3's staircase.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..controller.references import Reference
from ..plant_model.conventions import POSE_AXES
from .policy import HarnessPolicy, shipped_policy
from .scoring import pose_columns

__all__ = ["run_plots", "comparison_plot", "AXIS_SCALE", "AXIS_UNIT"]

AXIS_SCALE = {"x": 1e6, "y": 1e6, "z": 1e6, "alpha": 1e6, "theta_x": 1e6, "theta_y": 1e6}
AXIS_UNIT = {"x": "µm", "y": "µm", "z": "µm", "alpha": "µrad", "theta_x": "µrad", "theta_y": "µrad"}
MAX_POINTS = 20_000
ENVELOPE_S = 0.005  # comparison plots: the largest |error| per 5 ms


def _load(out: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every n-th row of timeseries.csv (at most ~MAX_POINTS), read line by line: flat memory."""
    path = out / "timeseries.csv"
    with path.open(encoding="utf-8") as f:
        cols = f.readline().strip().split(",")
        n_rows = sum(1 for _ in f)
    stride = max(1, n_rows // MAX_POINTS)
    with path.open(encoding="utf-8") as f:
        f.readline()
        kept = [line for i, line in enumerate(f) if i % stride == 0]
    rows = np.loadtxt(kept, delimiter=",", ndmin=2).reshape(-1, len(cols))
    meas, true = pose_columns(cols)
    return rows[:, 0], rows[:, meas], rows[:, true]


def _save(fig: plt.Figure, path: Path, files: list[Path]) -> None:
    fig.tight_layout()
    files.append(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _response(t: np.ndarray, r: np.ndarray, ym: np.ndarray, yt: np.ndarray, axes: list[int], title: str) -> plt.Figure:
    """Reference, measured and true pose (left) and their errors (right), per axis."""
    fig, ax = plt.subplots(len(axes), 2, figsize=(11, 2.4 * len(axes)), squeeze=False)
    for row, j in enumerate(axes):
        a, s = POSE_AXES[j], AXIS_SCALE[POSE_AXES[j]]
        ax[row, 0].plot(t, r[:, j] * s, "k--", lw=1, label="reference")
        ax[row, 0].plot(t, ym[:, j] * s, lw=0.8, label="measured")
        ax[row, 0].plot(t, yt[:, j] * s, lw=0.8, label="true")
        ax[row, 0].set_ylabel(f"{a} [{AXIS_UNIT[a]}]")
        ax[row, 1].plot(t, (r[:, j] - ym[:, j]) * s, lw=0.6, label="error (measured)")
        ax[row, 1].plot(t, (r[:, j] - yt[:, j]) * s, lw=0.6, label="error (true)")
        ax[row, 1].set_ylabel(f"e_{a} [{AXIS_UNIT[a]}]")
    ax[0, 0].legend(fontsize=7)
    ax[0, 1].legend(fontsize=7)
    ax[-1, 0].set_xlabel("t [s]")
    ax[-1, 1].set_xlabel("t [s]")
    fig.suptitle(title)
    return fig


def _path(r: np.ndarray, ym: np.ndarray, i: int, j: int, title: str) -> plt.Figure:
    """The path in the plane of the first two moving axes."""
    fig, ax = plt.subplots(figsize=(5, 5))
    si, sj = AXIS_SCALE[POSE_AXES[i]], AXIS_SCALE[POSE_AXES[j]]
    ax.plot(r[:, i] * si, r[:, j] * sj, "k--", lw=1, label="reference")
    ax.plot(ym[:, i] * si, ym[:, j] * sj, lw=0.7, label="measured")
    ax.set_xlabel(f"{POSE_AXES[i]} [{AXIS_UNIT[POSE_AXES[i]]}]")
    ax.set_ylabel(f"{POSE_AXES[j]} [{AXIS_UNIT[POSE_AXES[j]]}]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    return fig


def _steps(
    t: np.ndarray, r: np.ndarray, yt: np.ndarray, reference: Reference, band_frac: float, title: str
) -> plt.Figure:
    """E1: each step response (true pose) with the settling band about the new level."""
    fig, ax = plt.subplots(1, len(reference.steps), figsize=(4 * len(reference.steps), 3), squeeze=False)
    for n, st in enumerate(reference.steps):
        a, s = POSE_AXES[st.axis], AXIS_SCALE[POSE_AXES[st.axis]]
        sel = (t >= st.time_s - 0.005) & (t < st.end_s)
        level = st.size
        band = band_frac * abs(st.size)
        ax[0, n].plot((t[sel] - st.time_s) * 1e3, yt[sel, st.axis] * s, lw=0.9, label="true")
        ax[0, n].plot((t[sel] - st.time_s) * 1e3, r[sel, st.axis] * s, "k--", lw=0.8, label="reference")
        label = f"±{100 * band_frac:g} % band"
        ax[0, n].axhspan((level - band) * s, (level + band) * s, color="g", alpha=0.2, label=label)
        ax[0, n].set_xlabel("t − t_step [ms]")
        ax[0, n].set_ylabel(f"{a} [{AXIS_UNIT[a]}]")
    ax[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    return fig


def _staircase(t: np.ndarray, r: np.ndarray, ym: np.ndarray, reference: Reference, title: str) -> plt.Figure:
    """E3: the measured staircase per axis (nm, nrad)."""
    axes_st = sorted({s.axis for s in reference.staircase})
    fig, ax = plt.subplots(len(axes_st), 1, figsize=(8, 2 * len(axes_st)), squeeze=False)
    for n, j in enumerate(axes_st):
        a, s = POSE_AXES[j], 1e9  # nm or nrad
        steps = [st for st in reference.staircase if st.axis == j]
        sel = (t >= min(st.t_start for st in steps)) & (t < max(st.t_end for st in steps))
        ax[n, 0].plot(t[sel], ym[sel, j] * s, lw=0.6, label="measured")
        ax[n, 0].plot(t[sel], r[sel, j] * s, "k--", lw=0.8, label="reference")
        ax[n, 0].set_ylabel(f"{a} [n{AXIS_UNIT[a][1:]}]")
    ax[0, 0].legend(fontsize=7)
    ax[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title)
    return fig


def run_plots(
    out: Path,
    reference: Reference,
    spec: object,
    data: tuple[np.ndarray, ...] | None = None,
    policy: HarnessPolicy | None = None,
) -> list[Path]:
    """Write the run's plots into ``out``; returns their paths.

    ``data`` = (t, measured pose, true pose), e.g. the recorder's thinned copy; without
    it they are read from ``out/timeseries.csv``. E1's band is ``policy``'s (None: the
    shipped file's).
    """
    t, ym, yt = data if data is not None else _load(out)
    r = reference.sample(t)
    axes = list(reference.moving_axes) or [0, 1, 5]
    files: list[Path] = []
    title = f"{reference.name} — {getattr(spec, 'name', '')}"
    _save(_response(t, r, ym, yt, axes, title), out / "response.png", files)
    if len(axes) >= 2 and reference.kind == "tracking":
        _save(_path(r, ym, axes[0], axes[1], title), out / "path.png", files)
    if reference.kind == "steps" and reference.steps:
        band = (policy if policy is not None else shipped_policy()).e1_settle_band
        _save(_steps(t, r, yt, reference, band, title), out / "steps.png", files)
    if reference.kind == "staircase":
        _save(_staircase(t, r, ym, reference, title), out / "staircase.png", files)
    return files


def comparison_plot(path: Path, reference: Reference, runs: dict[str, Path]) -> Path | None:
    """|r − y| over time (measured pose) of several controllers, one panel per moving axis.

    Each curve is the largest |error| over consecutive blocks of ``ENVELOPE_S`` (the
    noise would hide the curves otherwise).
    """
    axes = list(reference.moving_axes)
    loaded = {label: _load(d) for label, d in runs.items() if (d / "timeseries.csv").exists()}
    if not axes or not loaded:
        return None
    fig, ax = plt.subplots(len(axes), 1, figsize=(9, 2.2 * len(axes)), squeeze=False, sharex=True)
    for label, (t, ym, _yt) in loaded.items():
        r = reference.sample(t)
        n = max(1, int(round(ENVELOPE_S / max(float(np.median(np.diff(t))), 1e-12)))) if t.size > 1 else 1
        m = (t.size // n) * n
        for row, j in enumerate(axes):
            a = POSE_AXES[j]
            e = np.abs(r[:m, j] - ym[:m, j]).reshape(-1, n).max(axis=1) * AXIS_SCALE[a]
            ax[row, 0].semilogy(t[:m:n], e, lw=0.9, label=label)
            ax[row, 0].set_ylabel(f"max |e_{a}| [{AXIS_UNIT[a]}]")
    ax[0, 0].legend(fontsize=7, ncol=len(loaded))
    ax[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"{reference.name}: tracking error (measured pose, largest per {ENVELOPE_S * 1e3:g} ms)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
