"""The sweep's summary: ``DIR/report.md`` and its PNGs.

- the distribution of the max error (% of range, measured pose) per controller and axis
  (box plots, one figure per scenario: ``max_error_<scenario>.png``);
- a table per controller: runs, failures, median / 95th percentile / worst of the
  worst-axis max error;
- the worst cases with their parameters;
- for a tuning grid (a controller with grid axes): a heat map of the worst-axis max
  error over its two first axes, averaged over everything else
  (``heatmap_<scenario>_<controller>.png``), or a line over its one axis;
- the failed runs and their reasons.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...plant_model.conventions import POSE_AXES
from .spec import SweepSpec

__all__ = ["write_report"]

WORST_CASES = 10


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _fmt(v: Any) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def _moving_axes(rows: Sequence[dict]) -> list[str]:
    return [a for a in POSE_AXES if any(r.get(f"max_error_pct_{a}") is not None for r in rows)]


OUTLIER_RATIO = 10.0  # the largest value over the median beyond which a linear axis would flatten the boxes


def _log_scale(values: Sequence[float]) -> bool:
    """A log axis when every value is positive and the largest is :data:`OUTLIER_RATIO` × the median or more
    (a few 250 % runs beside 0.5 % ones would leave every box a line on a linear axis)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return bool(v.size and np.all(v > 0) and v.max() >= OUTLIER_RATIO * np.median(v))


def _box_plot(out: Path, scenario: str, rows: Sequence[dict], controllers: list[str]) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = _moving_axes(rows)
    if not axes:
        return None
    fig, subplots = plt.subplots(1, len(axes), figsize=(3.2 * len(axes) + 1, 3.6), squeeze=False)
    for ax, a in zip(subplots[0], axes, strict=True):
        data = [
            [r[f"max_error_pct_{a}"] for r in rows if r["controller"] == c and r.get(f"max_error_pct_{a}") is not None]
            for c in controllers
        ]
        keep = [(c, d) for c, d in zip(controllers, data, strict=True) if d]
        ax.boxplot([d for _, d in keep], tick_labels=[c for c, _ in keep], showmeans=True)
        log = _log_scale([x for _, d in keep for x in d])
        if log:
            ax.set_yscale("log")
        ax.set_title(f"{scenario} {a}" + (" (log scale: outliers)" if log else ""), fontsize=9)
        ax.set_ylabel("max error, % of range (measured)")
        ax.tick_params(axis="x", rotation=30)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    name = f"max_error_{_safe(scenario)}.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _heat_map(out: Path, scenario: str, controller: str, axes: list[str], rows: Sequence[dict]) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r.get("worst_max_error_pct") is not None]
    if not ok:
        return None
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    if len(axes) == 1:
        xs = sorted({r[f"ctrl.{axes[0]}"] for r in ok})
        ys = [np.mean([r["worst_max_error_pct"] for r in ok if r[f"ctrl.{axes[0]}"] == x]) for x in xs]
        ax.plot(xs, ys, "o-")
        ax.set_xlabel(axes[0])
        ax.set_ylabel("worst-axis max error, % (mean)")
    else:
        a0, a1 = axes[0], axes[1]
        xs = sorted({r[f"ctrl.{a0}"] for r in ok})
        ys = sorted({r[f"ctrl.{a1}"] for r in ok})
        grid = np.full((len(ys), len(xs)), np.nan)
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                vals = [r["worst_max_error_pct"] for r in ok if r[f"ctrl.{a0}"] == x and r[f"ctrl.{a1}"] == y]
                if vals:
                    grid[i, j] = float(np.mean(vals))
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(xs)), [_fmt(x) for x in xs])
        ax.set_yticks(range(len(ys)), [_fmt(y) for y in ys])
        ax.set_xlabel(a0)
        ax.set_ylabel(a1)
        for i in range(len(ys)):
            for j in range(len(xs)):
                if math.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.2f}", ha="center", va="center", color="w", fontsize=8)
        fig.colorbar(im, ax=ax, label="worst-axis max error, % (mean)")
    ax.set_title(f"{scenario} / {controller}")
    fig.tight_layout()
    name = f"heatmap_{_safe(scenario)}_{_safe(controller)}.png"
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _inputs(row: dict) -> str:
    parts = [
        f"{k.split('.', 1)[1]}={_fmt(v)}" for k, v in row.items() if k.startswith(("ctrl.", "plant.")) and v is not None
    ]
    return ", ".join(parts + [f"seed={row['seed']}"] + ([f"draw={row['draw']}"] if row.get("draw") is not None else []))


def write_report(out_dir: str | Path, spec: SweepSpec, rows: Sequence[dict]) -> Path:
    """Write ``report.md`` and the PNGs for the finished ``rows`` of ``spec``."""
    out = Path(out_dir)
    total = len(spec.runs)
    failed = [r for r in rows if r.get("status") != "ok"]
    lines = [
        f"# Sweep `{spec.name}`",
        "",
        f"{len(rows)} of {total} runs finished ({len(rows) - len(failed)} ok, {len(failed)} failed); "
        f"source `{spec.source}`. Errors are max |r − y| over the window, % of the axis' range, "
        "measured pose (true pose in `runs.parquet`).",
        "",
    ]
    for scenario in spec.scenarios:
        lines += _scenario_section(out, spec, scenario, [r for r in rows if r["scenario"] == scenario])
    if failed:
        lines += ["## Failed runs", "", "| run_id | controller | inputs | reason |", "|---|---|---|---|"]
        for r in failed:
            reason = (r.get("error") or "").replace("|", "\\|")
            lines.append(f"| `{r['run_id']}` | {r['controller']} | {_inputs(r)} | {reason} |")
        lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def _scenario_section(out: Path, spec: SweepSpec, scenario: str, srows: list[dict]) -> list[str]:
    """One scenario: the box plot, the per-controller table, the worst cases, the tuning heat maps."""
    controllers = [c.label for c in spec.controllers]
    ok = [r for r in srows if r.get("status") == "ok"]
    lines = [f"## {scenario}", ""]
    png = _box_plot(out, scenario, ok, controllers)
    if png:
        lines += [f"![max error per controller and axis]({png})", ""]
    axes = _moving_axes(ok)
    lines += [
        "| controller | runs | failed | " + " | ".join(f"{a} median / p95 / worst" for a in axes) + " |",
        "|---|---|---|" + "---|" * len(axes),
    ]
    for c in controllers:
        crows = [r for r in srows if r["controller"] == c]
        cells = []
        for a in axes:
            v = np.array([r[f"max_error_pct_{a}"] for r in crows if r.get(f"max_error_pct_{a}") is not None])
            cells.append(f"{np.median(v):.3f} / {np.percentile(v, 95):.3f} / {v.max():.3f}" if v.size else "—")
        nfail = sum(r.get("status") != "ok" for r in crows)
        lines.append(f"| {c} | {len(crows)} | {nfail} | " + " | ".join(cells) + " |")
    lines += [
        "",
        f"### Worst cases ({scenario})",
        "",
        "| run_id | controller | worst % | " + " | ".join(f"{a} %" for a in axes) + " | inputs |",
        "|---|---|---|" + "---|" * len(axes) + "---|",
    ]
    ranked = sorted(
        (r for r in ok if r.get("worst_max_error_pct") is not None), key=lambda r: -r["worst_max_error_pct"]
    )[:WORST_CASES]
    for r in ranked:
        cells = [_fmt(r.get(f"max_error_pct_{a}")) for a in axes]
        lines.append(
            f"| `{r['run_id']}` | {r['controller']} | {r['worst_max_error_pct']:.3f} | "
            + " | ".join(cells)
            + f" | {_inputs(r)} |"
        )
    lines.append("")
    for ctrl in spec.controllers:
        grid_axes = [k for k, values in ctrl.grid if len(values) > 1]
        if not grid_axes:
            continue
        png = _heat_map(out, scenario, ctrl.label, grid_axes[:2], [r for r in ok if r["controller"] == ctrl.label])
        if png:
            lines += [f"### Tuning grid: {ctrl.label} ({' × '.join(grid_axes[:2])})", "", f"![heat map]({png})", ""]
    return lines
