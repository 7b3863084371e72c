"""``stage6dof reproduce``: every experiment with every controller, and the report (docs/model.md §6).

E1-E10 of docs/model.md §6 with the four controllers (PID ``paper``, PI ``margins``, DMPC in the
paper's form, DMPC with preview; E2 is open loop), co-simulated through the FMUs by our
master in worker processes, then ``report.md`` and its HTML twin ``report.html``: the
paper-vs-simulation tables, the assumptions, where and why the simulation differs
from the paper, and the plots.
"""

from __future__ import annotations

import datetime
import html
import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..controller.catalogue import scenario_number, scenario_reference
from ..plant_model.conventions import POSE_AXES
from ..plant_model.conventions import fmu_dir as default_fmu_dir
from ..plant_model.parameters import DEFAULT_PARAMETER_FILE, file_sha256, load_parameters
from .paper import PAPER
from .plots import AXIS_SCALE, AXIS_UNIT, comparison_plot
from .provenance import git_commit
from .scenarios import REPORT_CONTROLLERS, RunSpec

__all__ = ["reproduce", "EXPERIMENTS", "write_report"]

EXPERIMENTS = tuple(f"e{k}" for k in range(1, 11))
CONTROLLER_TITLES = {
    "pid-paper": "PID (paper tuning, 25 Hz)",
    "pi-margins": "PI (margins tuning)",
    "dmpc-paper": "DMPC (paper's form)",
    "dmpc-preview": "DMPC (10-sample preview)",
    "open-loop": "open loop",
}


def run_duration(exp: str, scored_s: float | None) -> float | None:
    """A tracking run's duration for ``--duration S``: its first period plus S scored seconds.

    E1-E3 (scored their own way) and E6 (one segment per axis) keep their full length,
    so every experiment still scores every axis it scores; None keeps every length.
    """
    ref = scenario_reference(exp)
    if scored_s is None or ref.kind != "tracking" or ref.period_s is None:
        return None
    return min(ref.duration_s, ref.period_s + scored_s)


def _jobs(experiments: list[str], scored_s: float | None, seed: int, fmu_kind: str = "python") -> list[RunSpec]:
    jobs = []
    for exp in experiments:
        duration = run_duration(exp, scored_s)
        if scenario_number(exp) == 2:
            jobs.append(RunSpec(exp, "none", label="open-loop", duration_s=duration, seed=seed, fmu_kind=fmu_kind))
            continue
        for c in REPORT_CONTROLLERS:
            jobs.append(replace(c, scenario=exp, duration_s=duration, seed=seed, fmu_kind=fmu_kind))
    return jobs


def _run_one(spec: RunSpec, out: str, fmu_dir: str) -> dict[str, Any]:
    from .run import run_scenario

    try:
        return run_scenario(spec, Path(out), fmu_dir=Path(fmu_dir))
    except Exception as exc:  # one failing run is a row of the report, not the end
        return {"scenario": spec.scenario, "controller": spec.label, "status": "error", "error": str(exc), "axes": {}}


def reproduce(
    out: Path,
    duration_s: float | None = None,
    fmu_dir: Path | None = None,
    experiments: list[str] | None = None,
    seed: int = 0,
    workers: int | None = None,
    fmu_kind: str = "python",
) -> Path:
    """Run the experiments and write the report; returns the report's path."""
    from tqdm import tqdm

    fmu_dir = Path(fmu_dir) if fmu_dir is not None else default_fmu_dir()
    exps = [e.lower() for e in (experiments or EXPERIMENTS)]
    for e in exps:
        scenario_number(e)  # refuses an unknown experiment before anything runs
    out.mkdir(parents=True, exist_ok=True)
    jobs = _jobs(exps, duration_s, seed, fmu_kind)
    n_workers = workers or min(len(jobs), os.cpu_count() or 1, 2)
    results: dict[tuple[str, str], dict] = {}
    with ProcessPoolExecutor(max_workers=n_workers) as pool:
        futures = {
            pool.submit(_run_one, spec, str(out / "runs" / spec.scenario / spec.label), str(fmu_dir)): spec
            for spec in jobs
        }
        for fut in tqdm(as_completed(futures), total=len(futures), desc="reproduce", unit="run"):
            spec = futures[fut]
            results[(spec.scenario, spec.label)] = fut.result()
    summary = {f"{e}/{c}": m for (e, c), m in sorted(results.items())}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n", encoding="utf-8")
    return write_report(out, results, exps)


# --------------------------------------------------------------------------------------
# the report: blocks rendered to Markdown and HTML alike


def _fmt(x: float | None, digits: int = 2) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def _scored_axes(exp: str) -> list[str]:
    ref = scenario_reference(exp)
    return [POSE_AXES[j] for j in ref.moving_axes]


def _tracking_table(exp: str, results: dict) -> tuple[list[str], list[list[str]]]:
    axes = _scored_axes(exp)
    header = ["controller"] + [f"{a} meas / true [%]" for a in axes] + [f"{a} paper [%]" for a in axes]
    rows = []
    for c in [c.label for c in REPORT_CONTROLLERS]:
        m = results.get((exp, c))
        if m is None:
            continue
        paper = PAPER.get(exp, {}).get("pid" if c.startswith("pid") else "dmpc" if c.startswith("dmpc") else "", {})
        cells = [CONTROLLER_TITLES[c]]
        for a in axes:
            e = m.get("axes", {}).get(a, {}) if m.get("status") == "ok" else {}
            cells.append(
                f"{_fmt(e.get('max_error_pct'))} / {_fmt(e.get('max_error_true_pct'))}"
                if e
                else f"error: {m.get('error')}"
            )
        cells += [_fmt(paper.get(a)) if paper.get(a) is not None else "—" for a in axes]
        rows.append(cells)
    return header, rows


def _e1_table(results: dict) -> tuple[list[str], list[list[str]]]:
    paper = PAPER["e1"]["settling_time_s"]
    header = ["controller"] + [f"{a} settling [ms]" for a in ("x", "y", "z")]
    rows = []
    for c in [c.label for c in REPORT_CONTROLLERS]:
        m = results.get(("e1", c))
        if m is None:
            continue
        st = m.get("settling_time_s") or {}
        rows.append([CONTROLLER_TITLES[c]] + [_fmt(None if st.get(a) is None else st[a] * 1e3, 1) for a in "xyz"])
    rows.append(["paper"] + [_fmt(paper[a] * 1e3, 0) for a in "xyz"])
    return header, rows


def _e2_table(results: dict) -> tuple[list[str], list[list[str]]]:
    m = results.get(("e2", "open-loop"), {})
    strokes = m.get("strokes") or {}
    header = ["axis", "simulated (true)", "simulated (measured)", "model §3 (linear)", "paper"]
    rows = []
    for a in POSE_AXES:
        s = strokes.get(a, {})
        k, u = AXIS_SCALE[a], AXIS_UNIT[a]
        rows.append(
            [
                f"{a} [{u}]",
                _fmt(None if s.get("reached") is None else s["reached"] * k),
                _fmt(None if s.get("reached_measured") is None else s["reached_measured"] * k),
                _fmt(None if s.get("expected") is None else s["expected"] * k),
                _fmt(PAPER["e2"]["strokes"][a] * k, 1),
            ]
        )
    return header, rows


def _e3_table(results: dict) -> tuple[list[str], list[list[str]]]:
    header = ["controller"] + [f"{a}" for a in POSE_AXES]
    rows = []
    for c in [c.label for c in REPORT_CONTROLLERS]:
        m = results.get(("e3", c))
        if m is None:
            continue
        d = m.get("steps_distinguishable") or {}
        cells = [f"{d[a]['distinguishable']}/{d[a]['total']}" if a in d else "—" for a in POSE_AXES]
        rows.append([CONTROLLER_TITLES[c], *cells])
    return header, rows


DIFFERENCES = [
    "The paper's strokes cannot all hold with symmetric kinematics (X < Y stroke; the tilt strokes against the "
    "Z stroke unless Tz ≈ 86 mm): r, Tz and the per-channel k_amp trims are a compromise that keeps every stroke "
    "within 10 % (docs/model.md §3); E2 compares the simulated strokes with both.",
    "Table I's modes 5, 8 and 9 (ring yaw, lateral modes of the ring) lie outside a 6-DOF rigid-body model.",
    "The plant adds what the paper's linear model leaves out: Bouc-Wen hysteresis (12.3 % loop), creep, amplifier "
    "low-pass and slew limit, sensor noise, 16-bit quantisation and a ±1 % misalignment (docs/model.md §4). "
    "The DMPC's design model is the linear plant; its observer sees only the measured pose.",
    "Measured-pose errors have a floor from the sensor noise (about 0.4 % of a 5 µm range over 1 s); true-pose "
    "errors include the misalignment, which the controller cannot see (up to ~0.5 % in two-axis tests).",
    "The paper's PID numbers are matched by the 'paper' tuning (25 Hz integral loops); the fair baseline is the PI "
    "at the highest gains with ≥ 45° and ≥ 6 dB margins, which is much faster than the paper's PID.",
    "E3 (resolution): the fast loops (margins PI, DMPC) feed the sensor noise back into the motion, so the "
    "measured pose jitters by several nrad within a hold; the smallest steps (20 nrad θx, 25 nrad θy) then fail the "
    "3σ criterion that the slow paper-tuned PID passes. The previewing DMPC starts each next step about 1 ms "
    "early, inside the 10 ms window that is scored, and loses one step per axis that way.",
    "Reference amplitudes and frequencies marked 'assumed' in docs/model.md §6 (E1 step height, E4/E5/E6 "
    "amplitudes and 1 Hz, E9's 5 s lap) are our choices where the paper gives none.",
]


def _assumptions() -> list[list[str]]:
    p = load_parameters()
    rows = []
    for name, e in p.entries.items():
        if e.source in ("assumed", "compromise", "fitted"):
            rows.append([name, str(e.value), e.unit, e.source, e.note])
    return rows


def _leg_response(f_hz):
    """The linear plant's own-leg responses δ_i / V_i at ``f_hz`` (complex, 6 × len(f)), python-control."""
    import control
    import numpy as np

    from ..plant_model.dynamics import StageDynamics

    dyn = StageDynamics(load_parameters())
    A, B = dyn.continuous
    C = np.hstack([dyn.T, np.zeros((6, 6))])
    resp = control.frequency_response(control.ss(A, B, C, np.zeros((6, 6))), 2 * np.pi * f_hz)
    return np.array([resp.complex[i, i] for i in range(6)])


LEG_STYLES = ("-", "--", ":")  # legs of one stage share their curve within the k_amp trims: told apart by style


def _bode(out: Path) -> Path:
    """Bode magnitude and phase of the leg channels, in-plane (legs 1-3) and out-of-plane (4-6) apart."""
    import numpy as np
    from matplotlib.figure import Figure

    f = np.logspace(1, 4.3, 600)
    h = _leg_response(f)
    fig = Figure(figsize=(10, 6), dpi=110)
    ax = fig.subplots(2, 2, sharex=True)
    for col, (legs, title) in enumerate((((0, 1, 2), "in-plane legs 1-3"), ((3, 4, 5), "out-of-plane legs 4-6"))):
        for style, i in zip(LEG_STYLES, legs, strict=True):
            dc = abs(h[i, 0]) * 1e6
            ax[0, col].loglog(f, np.abs(h[i]) * 1e6, style, lw=1.1, label=f"leg {i + 1} ({dc:.4g} µm/V at DC)")
            ax[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(h[i]))), style, lw=1.1, label=f"leg {i + 1}")
        ax[0, col].set_title(title, fontsize=9)
        ax[0, col].legend(fontsize=7)
        ax[1, col].set_xlabel("frequency [Hz]")
        for a in ax[:, col]:
            a.grid(True, which="both", lw=0.3)
    ax[0, 0].set_ylabel("|δ_i / V_i| [µm/V]")
    ax[1, 0].set_ylabel("phase [°]")
    fig.suptitle("Linear plant, leg channels (no hysteresis, amplifier or sensor)")
    fig.tight_layout()
    path = out / "bode_legs.png"
    fig.savefig(path, dpi=110)
    return path


def _modes_by_motion(dyn) -> dict[str, float]:
    """Each mode's frequency (Hz) under the pose axis that dominates its mass-weighted shape."""
    import numpy as np

    out = {}
    for k, f in enumerate(dyn.mode_frequencies_hz):
        shape = np.abs(np.sqrt(np.diag(dyn.M)) * dyn.mode_shapes[:, k])
        out[POSE_AXES[int(np.argmax(shape))]] = float(f)
    return out


def _mode_table() -> tuple[list[str], list[list[str]]]:
    """The model's modes (with and without the PEAs' stiffness), by their dominant motion, beside Table I."""
    from ..plant_model.dynamics import StageDynamics

    p = load_parameters()
    with_peas = _modes_by_motion(StageDynamics(p))
    without = _modes_by_motion(StageDynamics(p, with_peas=False))
    header = ["motion", "model [Hz]", "model without PEAs [Hz]", "paper Table I, without PEAs [Hz]"]
    rows = [
        [axis, _fmt(f, 1), _fmt(without.get(axis), 1), _fmt(PAPER["modes_hz"].get(axis), 1)]
        for axis, f in sorted(with_peas.items(), key=lambda kv: kv[1])
    ]
    return header, rows


def write_report(out: Path, results: dict, experiments: list[str]) -> Path:
    """report.md and report.html from the runs' metrics."""
    blocks: list[tuple[str, Any]] = []
    now = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    blocks.append(("h1", "stage6dof — the paper's experiments, co-simulated through the FMUs"))
    blocks.append(
        (
            "p",
            f"Generated {now}; commit {git_commit()}; parameter file SHA-256 "
            f"{file_sha256(DEFAULT_PARAMETER_FILE)[:16]}…; noise seed as in each run's metrics.json.",
        )
    )
    blocks.append(
        (
            "p",
            "Errors are max |r − y| after the first period, in % of the reference's peak-to-peak range, "
            "for the measured pose (what the controller sees) and the true pose (docs/model.md §6). The paper's "
            "column is what it reports (DMPC, or PID where it gives one).",
        )
    )
    titles = {}
    for e in experiments:
        titles[e] = scenario_reference(e).name
    for e in experiments:
        blocks.append(("h2", titles[e]))
        if e == "e1":
            blocks.append(("table", _e1_table(results)))
        elif e == "e2":
            blocks.append(("table", _e2_table(results)))
        elif e == "e3":
            blocks.append(("table", _e3_table(results)))
        else:
            blocks.append(("table", _tracking_table(e, results)))
        if e not in ("e1", "e2", "e3"):
            runs = {c.label: out / "runs" / e / c.label for c in REPORT_CONTROLLERS}
            png = comparison_plot(out / f"compare_{e}.png", scenario_reference(e), runs)
            if png is not None:
                blocks.append(("img", (png.name, f"{titles[e]} — tracking error of the four controllers")))
        for c in ("dmpc-preview", "pi-margins", "open-loop"):
            run_dir = out / "runs" / e / c
            for png in ("response.png", "path.png", "steps.png", "staircase.png"):
                if (run_dir / png).exists():
                    blocks.append(("img", (str((run_dir / png).relative_to(out)), f"{titles[e]} — {c} — {png}")))
    blocks.append(("h2", "Plant modes and frequency response"))
    blocks.append(("table", _mode_table()))
    blocks.append(("img", (str(_bode(out).relative_to(out)), "Bode magnitude and phase of the leg channels")))
    blocks.append(("h2", "Where the simulation differs from the paper, and why"))
    blocks.append(("ul", DIFFERENCES))
    blocks.append(("h2", "Assumptions (parameter file entries that are not measurements)"))
    blocks.append(("table", (["entry", "value", "unit", "source", "note"], _assumptions())))
    md = _markdown(blocks)
    (out / "report.md").write_text(md, encoding="utf-8")
    (out / "report.html").write_text(_html(blocks), encoding="utf-8")
    return out / "report.md"


def _markdown(blocks: list) -> str:
    lines = []
    for kind, data in blocks:
        if kind == "h1":
            lines += [f"# {data}", ""]
        elif kind == "h2":
            lines += [f"## {data}", ""]
        elif kind == "p":
            lines += [data, ""]
        elif kind == "ul":
            lines += [f"- {x}" for x in data] + [""]
        elif kind == "table":
            header, rows = data
            lines.append("| " + " | ".join(header) + " |")
            lines.append("|" + "---|" * len(header))
            lines += ["| " + " | ".join(r) + " |" for r in rows]
            lines.append("")
        elif kind == "img":
            src, alt = data
            lines += [f"![{alt}]({src})", ""]
    return "\n".join(lines)


def _html(blocks: list) -> str:
    e = html.escape
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>stage6dof report</title>",
        "<style>body{font-family:sans-serif;max-width:70em;margin:auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #999;padding:2px 6px;font-size:90%}img{max-width:100%}</style></head><body>",
    ]
    for kind, data in blocks:
        if kind in ("h1", "h2"):
            parts.append(f"<{kind}>{e(data)}</{kind}>")
        elif kind == "p":
            parts.append(f"<p>{e(data)}</p>")
        elif kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{e(x)}</li>" for x in data) + "</ul>")
        elif kind == "table":
            header, rows = data
            parts.append("<table><tr>" + "".join(f"<th>{e(h)}</th>" for h in header) + "</tr>")
            parts += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in rows]
            parts.append("</table>")
        elif kind == "img":
            src, alt = data
            parts.append(f"<p><img src='{e(src)}' alt='{e(alt)}'></p>")
    parts.append("</body></html>")
    return "\n".join(parts)
