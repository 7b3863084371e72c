"""``fit-report.md`` of ``stage6dof model fit``, with its Bode and time plots (µm, µrad at this edge only).

Sections: the records; the input delay; every fitted entry (prior, fitted, change, 1σ from
the Jacobian) and every kept one with the reason; the modes (prior, fitted, observed or
above the data's Nyquist frequency); the static leg gains; the hysteresis loop width; the
residuals per record and axis against the sensor noise; the plots
``fit-bode.png`` (per leg, the measured leg-space FRF, the fitted model simulated through
the same estimator, the linearised fitted and prior models) and ``fit-time.png`` (measured
and predicted pose, and their difference, per record).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..plant_model.conventions import POSE_AXES, POSE_UNITS, VOLTAGES
from ..plant_model.identification.fit import FitResult
from ..plant_model.identification.summary import (
    leg_frf,
    loop_width_pct,
    mode_rows,
    model_leg_frf,
    parameter_rows,
    record_residuals,
    static_leg_gains,
)
from ..plant_model.parameters import file_sha256
from .jsonio import write_json

__all__ = ["write_fit_report", "fit_summary"]

SCALE = {"m": (1e9, "nm"), "rad": (1e9, "nrad")}
MAX_POINTS = 6000


def _si(x: float, unit: str) -> str:
    scale, name = SCALE[unit]
    return f"{x * scale:.4g} {name}"


def _records(result: FitResult) -> list[str]:
    lines = ["## Records", "", "| record | samples | step | duration | legs driven (peak-to-peak V) | noise σ from |"]
    lines.append("|---|---|---|---|---|---|")
    for r in result.records:
        ptp = ", ".join(f"{i + 1}: {np.ptp(r.volts[:, i]):.3g}" for i in range(6) if np.ptp(r.volts[:, i]) > 0)
        src = f"{r.rest_rows} rest rows" if r.sigma_from_data else "the parameter file (too few rest rows)"
        lines.append(f"| {Path(r.name).name} | {r.n} | {r.step_s:g} s | {r.duration_s:.4g} s | {ptp} | {src} |")
    return lines + [""]


def _parameters(result: FitResult) -> list[str]:
    lines = ["## Entries", "", "| entry | prior | fitted | change | 1σ (Jacobian) | |", "|---|---|---|---|---|---|"]
    for row in parameter_rows(result):
        change = f"{100 * (row.fitted / row.prior - 1):+.2f} %" if row.prior else "—"
        std = f"±{100 * row.rel_std:.3g} %" if row.rel_std is not None and math.isfinite(row.rel_std) else "—"
        lines.append(f"| {row.name} | {row.prior:.6g} | {row.fitted:.6g} | {change} | {std} | {row.status} |")
    lines += [
        "",
        "The 1σ come from the Jacobian of the last fit of each entry (frequency domain for the structure, time "
        "domain for the rest) scaled by the residual's variance: they assume white residuals and are "
        "optimistic when the model misses something (compare the residuals with the noise below).",
        "",
    ]
    return lines


def _modes(result: FitResult) -> list[str]:
    lines = [
        "## Modes",
        "",
        f"The data's Nyquist frequency: {result.nyquist_hz:g} Hz (a mode counts as observed below 95 % of it).",
        "",
        "| mode | prior | fitted | change | |",
        "|---|---|---|---|---|",
    ]
    for m, row in enumerate(mode_rows(result), start=1):
        if row.observed:
            note = "observed"
        elif row.moved_by:
            note = f"above Nyquist: not observed; follows from {', '.join(row.moved_by)} (fitted to the modes below)"
        else:
            note = "above Nyquist: not observed; keeps its prior value"
        change = 100 * (row.fitted_hz / row.prior_hz - 1)
        lines.append(f"| {m} | {row.prior_hz:.2f} Hz | {row.fitted_hz:.2f} Hz | {change:+.2f} % | {note} |")
    return lines + [""]


def _gains(result: FitResult) -> list[str]:
    prior, fitted = static_leg_gains(result.prior), static_leg_gains(result.params)
    lines = ["## Static leg gains", "", "Each leg's own elongation per volt at DC (hysteresis and creep off).", ""]
    lines += ["| leg | prior | fitted | change |", "|---|---|---|---|"]
    for i, (p, f) in enumerate(zip(prior, fitted, strict=True)):
        lines.append(f"| {i + 1} | {p * 1e6:.5f} µm/V | {f * 1e6:.5f} µm/V | {100 * (f / p - 1):+.2f} % |")
    width_p, width_f = loop_width_pct(result.prior), loop_width_pct(result.params)
    if width_p is not None and width_f is not None:
        lines += [
            "",
            f"Hysteresis loop width (0 … 100 V, docs/model.md §4): prior {width_p:.2f} %, fitted {width_f:.2f} %.",
        ]
    return lines + [""]


def _residuals(result: FitResult, residuals) -> list[str]:
    lines = ["## Residuals", "", "RMS of measured − predicted pose per axis, against the record's sensor noise σ.", ""]
    lines += ["| record | " + " | ".join(POSE_AXES) + " |", "|---|" + "---|" * 6]
    for res in residuals:
        cells = [f"{_si(e, u)} ({e / s:.2f} σ)" for e, s, u in zip(res.rms, res.sigma, POSE_UNITS, strict=True)]
        lines.append(f"| {Path(res.name).name} | " + " | ".join(cells) + " |")
    if result.noise_ratio_time is not None:
        lines += ["", f"Time-domain fit: RMS weighted residual {result.noise_ratio_time:.3g} × the noise."]
    if result.noise_ratio_frequency is not None:
        lines += [f"Frequency-domain fit: RMS weighted residual {result.noise_ratio_frequency:.3g} × the noise."]
    return lines + [""]


def _bode(result: FitResult, residuals, path: Path) -> Path | None:
    """Per leg: measured and simulated FRF points (the records of the frequency-domain fit), linearised models."""
    measured: dict[int, list] = {}
    simulated: dict[int, list] = {}
    for i in result.band_records:
        r, res = result.records[i], residuals[i]
        for leg, f, g in leg_frf(r, r.pose, result.params):
            measured.setdefault(leg, []).append((f, g))
        for leg, f, g in leg_frf(r, res.predicted, result.params):
            simulated.setdefault(leg, []).append((f, g))
    if not measured:
        return None
    f_grid = np.logspace(0, math.log10(0.95 * result.nyquist_hz), 400)
    lin_fit = model_leg_frf(result.params, f_grid, result.step_s, result.delay)
    lin_prior = model_leg_frf(result.prior, f_grid, result.step_s, result.delay)
    fig, ax = plt.subplots(2, 6, figsize=(20, 6), sharex=True)
    points = ((measured, "C0", "o", "measured"), (simulated, "C2", "x", "fitted model, same estimator"))
    for leg in range(6):
        for series, colour, marker, label in points:
            for k, (f, g) in enumerate(series.get(leg, [])):
                lab = label if k == 0 else None
                kw = {"color": colour, "marker": marker, "ms": 2, "ls": "none", "label": lab}
                ax[0, leg].loglog(f, np.abs(g) * 1e6, **kw)
                ax[1, leg].semilogx(f, np.degrees(np.angle(g)), **kw)
        for g, style, label in ((lin_fit, "k--", "linearised, fitted"), (lin_prior, "r:", "linearised, prior")):
            ax[0, leg].loglog(f_grid, np.abs(g[:, leg]) * 1e6, style, lw=0.8, label=label)
            ax[1, leg].semilogx(f_grid, np.degrees(np.angle(g[:, leg])), style, lw=0.8, label=label)
        ax[0, leg].set_title(f"leg {leg + 1}: δ_{leg + 1} / {VOLTAGES[leg]}")
        ax[1, leg].set_xlabel("Hz")
    ax[0, 0].set_ylabel("µm/V")
    ax[1, 0].set_ylabel("phase [deg]")
    ax[0, 0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _time(result: FitResult, residuals, path: Path) -> Path:
    n = len(result.records)
    fig, ax = plt.subplots(6, 2 * n, figsize=(7 * n, 12), squeeze=False)
    for c, (r, res) in enumerate(zip(result.records, residuals, strict=True)):
        stride = max(1, r.n // MAX_POINTS)
        t = np.arange(r.n)[::stride] * r.step_s
        for j, (axis, unit) in enumerate(zip(POSE_AXES, POSE_UNITS, strict=True)):
            s, name = (1e6, "µm") if unit == "m" else (1e6, "µrad")
            ax[j, 2 * c].plot(t, r.pose[::stride, j] * s, lw=0.6, label="measured")
            ax[j, 2 * c].plot(t, res.predicted[::stride, j] * s, lw=0.6, label="fitted model")
            ax[j, 2 * c].set_ylabel(f"{axis} [{name}]")
            ax[j, 2 * c + 1].plot(t, (r.pose - res.predicted)[::stride, j] * s * 1e3, lw=0.5)
            ax[j, 2 * c + 1].set_ylabel(f"difference [{'nm' if unit == 'm' else 'nrad'}]")
        ax[0, 2 * c].set_title(Path(r.name).name)
        ax[0, 2 * c].legend(fontsize=6)
        ax[-1, 2 * c].set_xlabel("s")
        ax[-1, 2 * c + 1].set_xlabel("s")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def fit_summary(result: FitResult, residuals, parameter_file: Path | None) -> dict:
    """The report's numbers, machine-readable (``fit-summary.json``; SI)."""
    rows = parameter_rows(result)
    return {
        "parameter_file": str(parameter_file) if parameter_file is not None else None,
        "parameter_file_sha256": file_sha256(parameter_file) if parameter_file is not None else None,
        "step_s": result.step_s,
        "nyquist_hz": result.nyquist_hz,
        "input_delay_samples": result.delay,
        "input_delay_s": result.delay_s,
        "fitted": {
            r.name: {"prior": r.prior, "fitted": r.fitted, "rel_std": r.rel_std} for r in rows if r.status == "fitted"
        },
        "kept": dict(result.selection.kept),
        "modes_hz": [
            {"prior": m.prior_hz, "fitted": m.fitted_hz, "observed": m.observed, "moved_by": list(m.moved_by)}
            for m in mode_rows(result)
        ],
        "static_leg_gains_m_per_V": {
            "prior": static_leg_gains(result.prior).tolist(),
            "fitted": static_leg_gains(result.params).tolist(),
        },
        "loop_width_pct": {"prior": loop_width_pct(result.prior), "fitted": loop_width_pct(result.params)},
        "residuals": [
            {"record": res.name, "rms": res.rms.tolist(), "noise_sigma": res.sigma.tolist()} for res in residuals
        ],
        "noise_ratio": {"frequency_domain": result.noise_ratio_frequency, "time_domain": result.noise_ratio_time},
    }


def write_fit_report(result: FitResult, report: Path, parameter_file: Path | None, prior_file: Path | None) -> Path:
    """Write ``report`` (fit-report.md), ``fit-summary.json`` and the plots beside it; returns the report.

    ``parameter_file`` None: the fit was refused (docs/running.md §5) and no file was written."""
    report = Path(report)
    residuals = record_residuals(result)
    write_json(report.with_name("fit-summary.json"), fit_summary(result, residuals, parameter_file))
    bode = _bode(result, residuals, report.with_name("fit-bode.png"))
    time_plot = _time(result, residuals, report.with_name("fit-time.png"))
    prior_name = str(prior_file) if prior_file is not None else "the shipped parameter file"
    prior_sha = file_sha256(prior_file)
    lines = [
        "# Fit report",
        "",
        f"Prior: {prior_name} (SHA-256 {prior_sha}). "
        + (
            f"Fitted file: {parameter_file} (SHA-256 {file_sha256(parameter_file)}): every fitted entry's source "
            "is `measured`."
            if parameter_file is not None
            else "No parameter file written: the fit was refused (docs/running.md §5; the command said why)."
        ),
        "",
        f"Input delay: {result.delay} sample(s) = {result.delay_s:.4g} s (between the recorded voltages and "
        "the pose's response; not a plant entry: give it to the controllers as `loop_delay_samples`).",
        "",
        *_records(result),
        *_parameters(result),
        *_modes(result),
        *_gains(result),
        *_residuals(result, residuals),
        "## Plots",
        "",
    ]
    if bode is not None:
        lines.append(f"![Bode]({bode.name})")
    lines += [f"![time]({time_plot.name})", "", "## Log", "", *(f"- {line}" for line in result.log), ""]
    report.write_text("\n".join(lines), encoding="utf-8")
    return report
