"""The native FMUs against the Python FMUs in the closed loop, both through our master.

Spec docs/interfaces.md §1 (Gauss-Seidel, the start values copied), §2 (preview: the harness
default L = 10 on the DMPC and the Trajectory's lead), §5 (solver_status), §6 (metrics).
Trajectory → DMPC → StagePlant, every realism effect on (seed 3), 1 s of E1 (steps) and
of E5 (circle), each once with the parameter file's Δu bounds (the fast path at every
step) and once with tightened ones (OSQP on hundreds of steps, from the first step on
in E5, from step 90 in E1). Both kinds run the same system description
(:func:`harness.scenarios.build_system`, ``fmu_kind``), every output recorded:

- until the first OSQP step (of either kind) every recorded value agrees — the voltages
  to 1e-9 V, lengths (poses, leg extensions, the reference) to 1e-9 of the largest
  length in the run, angles to 1e-9 of the largest angle, the Integer and Boolean
  outputs and the time exactly;
- the DMPC takes the same path at every step (solver_status class: fast path, OSQP, held);
- every max-error metric (measured and true pose, per scored axis, scored from t = 0 so
  the start transient counts too) agrees within 0.01 percentage points.

``stage6dof run --fmu-kind native`` runs the native FMUs (their GUIDs in metrics.json),
and without the option the Python ones. The module prints what it measured (pytest -s).
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from stage6dof.harness.master import Master
from stage6dof.harness.scenarios import RunSpec, build_system, reference_for
from stage6dof.harness.scoring import BlockScorer
from stage6dof.plant_model.conventions import VOLTAGES
from stage6dof.plant_model.parameters import load_parameters

DURATION_S = 1.0
SEED = 3
TIGHT = {"du_max_in": 0.2, "du_max_out": 0.1}  # V per sample: OSQP on ~175 (E5) / ~400 (E1) steps
VOLT_TOL = 1e-9  # V
REL_TOL = 1e-9  # of the largest length (angle) in the run
POINTS_TOL = 0.01  # percentage points of the axis' range
PATH_CLASS = {0: 0, 1: 1, 2: 1, 3: 3}  # fast path | OSQP (solved, inaccurate / max-iter) | held
DISCRETE = ("controller.solver_status", "controller.qp_iterations", "controller.bound_active")
MEASURED: dict[str, float] = {}


@dataclass(frozen=True)
class Case:
    scenario: str
    tight: bool


CASES = [Case("e1", False), Case("e5", False), Case("e1", True), Case("e5", True)]


@dataclass
class Run:
    columns: list[str]
    rows: np.ndarray
    scores: dict


@pytest.fixture(scope="module", autouse=True)
def report():
    """Print what the module measured at its end (pytest -s shows it)."""
    yield
    for k, v in MEASURED.items():
        print(f"{k}: {v:.3g}")


def run(case: Case, kind: str, fmu_dir: Path) -> Run:
    """One closed-loop run through our master, every output recorded, scored from t = 0."""
    p = load_parameters()
    spec = RunSpec(case.scenario, "dmpc", duration_s=DURATION_S, seed=SEED, fmu_kind=kind)
    system = build_system(spec, p, fmu_dir)
    if case.tight:
        system = system.with_parameters("controller", **TIGHT)
    master = Master(system)
    scorer = BlockScorer(reference_for(spec, p), ["time", *master.record], 0.0)
    master.sinks.append(scorer)
    result = master.run()
    assert result.status == "ok", result.error
    return Run(result.columns, result.rows(), scorer.result())


@pytest.fixture(scope="module", params=CASES, ids=lambda c: f"{c.scenario}{'-tight' if c.tight else ''}")
def runs(request, fmu_dir, native_fmu_dir) -> tuple[Case, Run, Run]:
    case = request.param
    return case, run(case, "python", fmu_dir), run(case, "native", fmu_dir)


def path_classes(r: Run) -> np.ndarray:
    status = r.rows[:, r.columns.index("controller.solver_status")].astype(int)
    return np.vectorize(PATH_CLASS.get)(status)


def first_osqp_row(py: Run, nat: Run) -> int:
    """The first row whose controller step needed OSQP in either kind (the row count if none)."""
    hit = np.nonzero((path_classes(py) != 0) | (path_classes(nat) != 0))[0]
    return int(hit[0]) if hit.size else py.rows.shape[0]


def test_same_columns_and_the_loop_moved(runs):
    case, py, nat = runs
    assert nat.columns == py.columns and nat.rows.shape == py.rows.shape
    assert py.rows.shape[0] == round(DURATION_S / 1e-4) + 1
    x = py.columns.index("plant.x")
    assert np.ptp(py.rows[:, x]) > 0.5e-6  # both experiments move X by a micrometre
    osqp = int(np.count_nonzero(path_classes(py) == 1))
    MEASURED[f"{case.scenario}{'-tight' if case.tight else ''}: OSQP steps"] = osqp
    # each case takes the branch it is meant for: the default bounds leave the fast path only where
    # E1's steps, fed forward (docs/tracking.md §1), meet the Δu bound (24 steps at seed 3)
    assert (osqp > 50) if case.tight else (osqp < 50 and (case.scenario != "e5" or osqp == 0))


def unit_of(column: str) -> str:
    """V, rad or m: the unit of a recorded Real column (docs/interfaces.md §3)."""
    var = column.split(".", 1)[1]
    if var in VOLTAGES:
        return "V"
    return "rad" if var.split("_")[0] in ("alpha", "theta") else "m"


def test_identical_until_the_first_osqp_step(runs):
    """Volts to 1e-9 V; lengths and angles to 1e-9 of the largest length / angle in the run."""
    case, py, nat = runs
    k = first_osqp_row(py, nat)
    name = f"{case.scenario}{'-tight' if case.tight else ''}"
    MEASURED[f"{name}: first OSQP row"] = k
    assert k > 0  # row 0 (the initial outputs) precedes every step
    a, b = py.rows[:k], nat.rows[:k]
    reals = [j for j, c in enumerate(py.columns) if c != "time" and c not in DISCRETE]
    for j, col in enumerate(py.columns):
        if j not in reals:
            assert np.array_equal(a[:, j], b[:, j]), f"{col} differs before the first OSQP step"
    tol = {"V": VOLT_TOL}
    for u in ("m", "rad"):
        tol[u] = REL_TOL * max(float(np.max(np.abs(a[:, j]))) for j in reals if unit_of(py.columns[j]) == u)
    worst = {"V": 0.0, "m": 0.0, "rad": 0.0}  # the largest difference, in units of its tolerance
    for j in reals:
        u = unit_of(py.columns[j])
        d = float(np.max(np.abs(a[:, j] - b[:, j])))
        worst[u] = max(worst[u], d / tol[u])
        assert d <= tol[u], f"{py.columns[j]}: {d:.3g} apart before row {k} (tolerance {tol[u]:.3g})"
    MEASURED[f"{name}: before the first OSQP step, max |ΔV|, V"] = worst["V"] * VOLT_TOL
    MEASURED[f"{name}: before it, max Δ length / largest length"] = worst["m"] * REL_TOL
    MEASURED[f"{name}: before it, max Δ angle / largest angle"] = worst["rad"] * REL_TOL


def test_same_path_at_every_step(runs):
    _case, py, nat = runs
    a, b = path_classes(py), path_classes(nat)
    differ = np.nonzero(a != b)[0]
    assert differ.size == 0, f"the path differs at rows {differ[:10].tolist()} (python {a[differ[:10]]}, native …)"
    assert not np.any(a == 3), "a held step (solver failed) in the reference run"


def test_every_max_error_metric_within_a_hundredth_of_a_point(runs):
    case, py, nat = runs
    worst = 0.0
    compared = 0
    for axis, e in py.scores["axes"].items():
        f = nat.scores["axes"][axis]
        for key in ("max_error_pct", "max_error_true_pct"):
            if e[key] is None:
                assert f[key] is None, (axis, key)
                continue
            compared += 1
            worst = max(worst, abs(e[key] - f[key]))
            assert abs(e[key] - f[key]) <= POINTS_TOL, f"{axis} {key}: python {e[key]:.4f} %, native {f[key]:.4f} %"
    assert compared >= 4  # E1 scores X, Y, Z; E5 X, Y — measured and true
    MEASURED[f"{case.scenario}{'-tight' if case.tight else ''}: max Δ max-error metric, points"] = worst


def _guid(fmu: Path) -> str:
    from fmpy import read_model_description

    return read_model_description(str(fmu)).guid


@pytest.mark.parametrize("kind", [None, "native"])
def test_cli_run_fmu_kind(kind, fmu_dir, native_fmu_dir, tmp_path):
    """``stage6dof run e5 [--fmu-kind K]``: the run's FMUs are the kind's (default native), by their GUIDs."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "stage6dof.harness", "run", "e5", "--duration", "0.05", "--quiet", "--out", str(out)]
    cmd += ["--fmu-dir", str(fmu_dir), *(["--fmu-kind", kind] if kind else [])]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=300)
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    folder = native_fmu_dir if kind in ("native", None) else fmu_dir
    names = {"controller": "DMPC", "plant": "StagePlant", "trajectory": "Trajectory"}
    assert metrics["provenance"]["fmu_guids"] == {c: _guid(folder / f"{n}.fmu") for c, n in names.items()}
    assert metrics["status"] == "ok" and metrics["steps"] == 500
