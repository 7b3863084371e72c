"""Plots of one run (µm/µrad at this presentation edge only, docs/model.md §0).

reference vs response per moving axis, error over time, the XY/XZ/YZ path, E1's step
responses with the settling band (±2 %, :class:`harness.policy.HarnessPolicy`), E3's staircase.
Every time series is drawn from its min and max per pixel column of its panel
(:func:`harness.decimate.minmax`, docs/running.md §3): peaks survive, and a plot costs the
same whatever the run's length. Figures are made without pyplot (no GUI backend, no
global figure registry).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..controller.references import Reference
from ..plant_model.conventions import POSE_AXES
from .decimate import minmax
from .policy import HarnessPolicy, shipped_policy
from .scoring import pose_columns

__all__ = ["run_plots", "comparison_plot", "AXIS_SCALE", "AXIS_UNIT"]

AXIS_SCALE = {"x": 1e6, "y": 1e6, "z": 1e6, "alpha": 1e6, "theta_x": 1e6, "theta_y": 1e6}
AXIS_UNIT = {"x": "µm", "y": "µm", "z": "µm", "alpha": "µrad", "theta_x": "µrad", "theta_y": "µrad"}
MAX_POINTS = 20_000
ENVELOPE_S = 0.005  # comparison plots: the largest |error| per 5 ms
DPI = 110
TRANSIENT_RATIO = 3.0  # a start transient this many times the scored error does not set the error axis
MARGINS_IN = (0.85, 0.2, 0.5, 0.45)  # left, right, bottom, top (the title): fixed, no layout pass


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


def _figure(rows: int, cols: int, figsize: tuple[float, float], **kw) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=figsize, dpi=DPI)
    return fig, fig.subplots(rows, cols, squeeze=False, **kw)


def _line(ax: Axes, t: np.ndarray, y: np.ndarray, *fmt: str, **kw) -> None:
    """``ax.plot`` of a time series from its min and max per pixel column of ``ax``."""
    columns = int(ax.get_window_extent().width) or 1
    ax.plot(*minmax(t, y, columns), *fmt, **kw)


def _adjust(fig: Figure) -> None:
    """Fixed margins in inches (a layout engine would draw the figure once more to measure it)."""
    w, h = fig.get_size_inches()
    left, right, bottom, top = MARGINS_IN
    fig.subplots_adjust(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h, wspace=0.3, hspace=0.45)


def _save(fig: Figure, path: Path, files: list[Path]) -> None:
    _adjust(fig)
    files.append(path)
    fig.savefig(path, dpi=DPI)


def _error_limits(ax: Axes, t: np.ndarray, e: np.ndarray, window_s: float) -> None:
    """The error axis set by the scored window (t ≥ ``window_s``), not by a start transient before it.

    Where the samples before the window reach more than :data:`TRANSIENT_RATIO` × the window's
    largest error, the axis shows the window's range and a note gives the start's peak.
    """
    inside = t >= window_s
    if window_s <= 0 or not inside.any() or inside.all():
        return
    peak_in = float(np.nanmax(np.abs(e[inside])))
    peak_before = float(np.nanmax(np.abs(e[~inside])))
    if not (peak_in > 0 and peak_before > TRANSIENT_RATIO * peak_in):
        return
    ax.set_ylim(-1.2 * peak_in, 1.2 * peak_in)
    ax.text(0.01, 0.97, f"axis: t ≥ {window_s:g} s (scored); before it up to {peak_before:.3g}", transform=ax.transAxes,
            fontsize=7, va="top")  # fmt: skip


def _response(
    t: np.ndarray, r: np.ndarray, ym: np.ndarray, yt: np.ndarray, axes: list[int], title: str, window_s: float = 0.0
) -> Figure:
    """Reference, measured and true pose (left) and their errors (right), per axis."""
    fig, ax = _figure(len(axes), 2, (11, 2.4 * len(axes)))
    for row, j in enumerate(axes):
        a, s = POSE_AXES[j], AXIS_SCALE[POSE_AXES[j]]
        _line(ax[row, 0], t, r[:, j] * s, "k--", lw=1, label="reference")
        _line(ax[row, 0], t, ym[:, j] * s, lw=0.8, label="measured")
        _line(ax[row, 0], t, yt[:, j] * s, lw=0.8, label="true")
        ax[row, 0].set_ylabel(f"{a} [{AXIS_UNIT[a]}]")
        e_m, e_t = (r[:, j] - ym[:, j]) * s, (r[:, j] - yt[:, j]) * s
        _line(ax[row, 1], t, e_m, lw=0.6, label="error (measured)")
        _line(ax[row, 1], t, e_t, lw=0.6, label="error (true)")
        _error_limits(ax[row, 1], t, np.concatenate([e_m[:, None], e_t[:, None]], axis=1), window_s)
        ax[row, 1].set_ylabel(f"e_{a} [{AXIS_UNIT[a]}]")
    ax[0, 0].legend(fontsize=7)
    ax[0, 1].legend(fontsize=7)
    ax[-1, 0].set_xlabel("t [s]")
    ax[-1, 1].set_xlabel("t [s]")
    fig.suptitle(title)
    return fig


def _path(r: np.ndarray, ym: np.ndarray, i: int, j: int, title: str) -> Figure:
    """The path in the plane of the first two moving axes (every n-th sample: a path has no pixel columns)."""
    fig, axs = _figure(1, 1, (5, 5))
    ax = axs[0, 0]
    n = max(1, r.shape[0] // (8 * int(ax.get_window_extent().width or 1)))
    si, sj = AXIS_SCALE[POSE_AXES[i]], AXIS_SCALE[POSE_AXES[j]]
    ax.plot(r[::n, i] * si, r[::n, j] * sj, "k--", lw=1, label="reference")
    ax.plot(ym[::n, i] * si, ym[::n, j] * sj, lw=0.7, label="measured")
    ax.set_xlabel(f"{POSE_AXES[i]} [{AXIS_UNIT[POSE_AXES[i]]}]")
    ax.set_ylabel(f"{POSE_AXES[j]} [{AXIS_UNIT[POSE_AXES[j]]}]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7)
    ax.set_title(title, fontsize=9)
    return fig


def _steps(t: np.ndarray, r: np.ndarray, yt: np.ndarray, reference: Reference, band_frac: float, title: str) -> Figure:
    """E1: each step response (true pose) with the settling band about the new level."""
    fig, ax = _figure(1, len(reference.steps), (4 * len(reference.steps), 3))
    for n, st in enumerate(reference.steps):
        a, s = POSE_AXES[st.axis], AXIS_SCALE[POSE_AXES[st.axis]]
        sel = (t >= st.time_s - 0.005) & (t < st.end_s)
        level = st.size
        band = band_frac * abs(st.size)
        _line(ax[0, n], (t[sel] - st.time_s) * 1e3, yt[sel, st.axis] * s, lw=0.9, label="true")
        _line(ax[0, n], (t[sel] - st.time_s) * 1e3, r[sel, st.axis] * s, "k--", lw=0.8, label="reference")
        label = f"±{100 * band_frac:g} % band"
        ax[0, n].axhspan((level - band) * s, (level + band) * s, color="g", alpha=0.2, label=label)
        ax[0, n].set_xlabel("t − t_step [ms]")
        ax[0, n].set_ylabel(f"{a} [{AXIS_UNIT[a]}]")
    ax[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    return fig


def _staircase(t: np.ndarray, r: np.ndarray, ym: np.ndarray, reference: Reference, title: str) -> Figure:
    """E3: the measured staircase per axis (nm, nrad)."""
    axes_st = sorted({s.axis for s in reference.staircase})
    fig, ax = _figure(len(axes_st), 1, (8, 2 * len(axes_st)))
    for n, j in enumerate(axes_st):
        a, s = POSE_AXES[j], 1e9  # nm or nrad
        steps = [st for st in reference.staircase if st.axis == j]
        sel = (t >= min(st.t_start for st in steps)) & (t < max(st.t_end for st in steps))
        _line(ax[n, 0], t[sel], ym[sel, j] * s, lw=0.6, label="measured")
        _line(ax[n, 0], t[sel], r[sel, j] * s, "k--", lw=0.8, label="reference")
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
    window_s: float | None = None,
) -> list[Path]:
    """Write the run's plots into ``out``; returns their paths.

    ``data`` = (t, measured pose, true pose), e.g. the recorder's thinned copy; without
    it they are read from ``out/timeseries.csv``. E1's band is ``policy``'s (None: the
    shipped file's). ``window_s``: the scored window's start (None: the reference's first
    period), which sets the error axes.
    """
    t, ym, yt = data if data is not None else _load(out)
    r = reference.sample(t)
    axes = list(reference.moving_axes) or [0, 1, 5]
    files: list[Path] = []
    title = f"{reference.name} — {getattr(spec, 'name', '')}"
    w = window_s if window_s is not None else (reference.period_s or 0.0)
    _save(_response(t, r, ym, yt, axes, title, float(w)), out / "response.png", files)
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
    fig, ax = _figure(len(axes), 1, (9, 2.2 * len(axes)), sharex=True)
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
    _adjust(fig)
    fig.savefig(path, dpi=DPI)
    return path
