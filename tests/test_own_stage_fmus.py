"""Your own stage's FMUs and linear model: built from a fitted file, run, named in metrics.json.

The fitted file is the session fixture ``fitted_stage`` (tests/conftest.py). Every kind
built from it (Python, native FMI 2.0, FMI 3.0) runs 0.2 s of E5 through ``stage6dof run
--params``, its metrics.json naming the file's SHA-256 and the GUIDs of that kind's FMUs;
the native loop agrees with the Python one within tests/test_native_loop.py's tolerances
(until the first OSQP step 1e-9 V, 1e-9 of the largest length / angle, discrete outputs
exactly; the same DMPC path at every step; every max-error metric, scored from t = 0,
within 0.01 points), the FMI 3.0 one with the native one bit for bit
(tests/test_fmi3_master.py).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from stage6dof.fmus.build import build_kinds, parameter_fmu_dir
from stage6dof.harness.cli import main
from stage6dof.harness.inventory import fmu_parameter_sha256
from stage6dof.harness.provenance import parameter_file_warning
from stage6dof.plant_model.conventions import FMU_DIR_ENV, FMU_KINDS, FMU_NAMES
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.parameters import file_sha256
from tests.test_native_loop import DISCRETE, PATH_CLASS, POINTS_TOL, REL_TOL, VOLT_TOL, unit_of

ROOT = Path(__file__).resolve().parent.parent
SHORT_S = 0.2  # s of E5 per kind
ROLES = {"controller": "DMPC", "plant": "StagePlant", "trajectory": "Trajectory"}


def _stage6dof(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "stage6dof.harness", *args], capture_output=True, text=True, timeout=600, env=env
    )


@pytest.fixture(scope="module")
def own_fmus(fitted_stage, tmp_path_factory):
    """Every FMU kind built from the fitted file, the FMU folder moved to a temporary one."""
    base = tmp_path_factory.mktemp("fmu-home")
    old = os.environ.get(FMU_DIR_ENV)
    os.environ[FMU_DIR_ENV] = str(base / "fmus")
    try:
        paths = build_kinds(None, "all", fitted_stage.file)
        folder = parameter_fmu_dir(fitted_stage.file)
    finally:
        if old is None:
            del os.environ[FMU_DIR_ENV]
        else:
            os.environ[FMU_DIR_ENV] = old
    return folder, paths, base


def test_every_kind_is_built_from_the_file_into_its_own_folder(fitted_stage, own_fmus):
    folder, paths, base = own_fmus
    sha = file_sha256(fitted_stage.file)
    assert folder == base / f"fmus-{sha[:8]}"
    assert {p.name for p in paths if p.parent == folder} == {f"{n}.fmu" for n in FMU_NAMES}
    assert (folder / "native" / "StagePlant.fmu") in paths
    for fmu in paths:
        assert fmu_parameter_sha256(fmu) == sha, fmu
        with zipfile.ZipFile(fmu) as z:
            assert z.read("resources/stage6dof.toml") == fitted_stage.file.read_bytes()
    assert not (base / "fmus").exists()  # the default FMU folder is left alone


def test_the_fitted_fmus_run_the_e5_loop_and_name_the_file(fitted_stage, own_fmus, tmp_path):
    folder = own_fmus[0]
    out = tmp_path / "e5"
    proc = _stage6dof("run", "e5", "--fmu-dir", str(folder), "--params", str(fitted_stage.file), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "warning" not in proc.stderr
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    prov = metrics["provenance"]
    sha = file_sha256(fitted_stage.file)
    assert prov["parameter_file_sha256"] == sha
    assert prov["fmu_parameter_file_sha256"] == {"controller": sha, "plant": sha, "trajectory": sha}
    for axis in ("x", "y"):  # the DMPC, designed on the fitted file, tracks the circle of the fitted stage
        assert metrics["axes"][axis]["max_error_pct"] < 2.0
    proc = _stage6dof("run", "e5", "--fmu-dir", str(folder), "--duration", "0.2", "--out", str(tmp_path / "w"))
    assert proc.returncode == 0, proc.stderr
    warning = [line for line in proc.stderr.splitlines() if "warning" in line]
    assert len(warning) == 1 and sha[:12] in warning[0] and "--params" in warning[0]


@pytest.fixture(scope="module")
def short_e5(fitted_stage, own_fmus, tmp_path_factory) -> dict[str, tuple[dict, list[str], np.ndarray]]:
    """{kind: (metrics, columns, rows)} of 0.2 s of E5 on the fitted FMUs of each kind, scored from t = 0."""
    runs = {}
    for kind in FMU_KINDS:
        out = tmp_path_factory.mktemp(f"e5-{kind}")
        args = ["run", "e5", "--fmu-dir", str(own_fmus[0]), "--fmu-kind", kind, "--params", str(fitted_stage.file)]
        proc = _stage6dof(*args, "--duration", str(SHORT_S), "--window-start", "0", "--quiet", "--out", str(out))
        assert proc.returncode == 0, proc.stderr
        assert "warning" not in proc.stderr, proc.stderr
        metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
        columns = (out / "timeseries.csv").read_text(encoding="utf-8").splitlines()[0].split(",")
        runs[kind] = metrics, columns, np.loadtxt(out / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
    return runs


@pytest.mark.parametrize("kind", list(FMU_KINDS))
def test_each_kind_of_fitted_fmus_runs_e5_and_names_the_file(fitted_stage, own_fmus, short_e5, kind):
    from fmpy import read_model_description

    metrics, columns, rows = short_e5[kind]
    sha = file_sha256(fitted_stage.file)
    prov = metrics["provenance"]
    assert prov["parameter_file_sha256"] == sha
    assert prov["fmu_parameter_file_sha256"] == {"controller": sha, "plant": sha, "trajectory": sha}
    folder = own_fmus[0] / FMU_KINDS[kind]
    guids = {role: read_model_description(str(folder / f"{name}.fmu")).guid for role, name in ROLES.items()}
    assert prov["fmu_guids"] == guids  # the run's FMUs are this kind's, built from the fitted file
    assert metrics["status"] == "ok" and metrics["steps"] == round(SHORT_S / 1e-4)
    assert rows.shape == (metrics["steps"] + 1, len(columns))
    assert np.ptp(rows[:, columns.index("plant.x")]) > 0.5e-6  # the loop moved X by half a micrometre


def _path_classes(columns: list[str], rows: np.ndarray) -> np.ndarray:
    return np.vectorize(PATH_CLASS.get)(rows[:, columns.index("controller.solver_status")].astype(int))


def test_the_native_fitted_loop_agrees_with_the_python_one(short_e5):
    """tests/test_native_loop.py's tolerances, on the fitted stage."""
    (pm, cols, py), (nm, ncols, nat) = short_e5["python"], short_e5["native"]
    assert ncols == cols and nat.shape == py.shape
    a, b = _path_classes(cols, py), _path_classes(cols, nat)
    assert np.array_equal(a, b) and not np.any(a == 3)  # the same DMPC path at every step, never held
    hit = np.nonzero(a != 0)[0]
    k = int(hit[0]) if hit.size else py.shape[0]
    assert k > 0
    reals = [j for j, c in enumerate(cols) if c != "time" and c not in DISCRETE]
    tol = {"V": VOLT_TOL}
    for u in ("m", "rad"):
        tol[u] = REL_TOL * max(float(np.max(np.abs(py[:k, j]))) for j in reals if unit_of(cols[j]) == u)
    for j, col in enumerate(cols):
        d = np.abs(py[:k, j] - nat[:k, j])
        assert np.all(d == 0) if j not in reals else float(d.max()) <= tol[unit_of(col)], (col, float(d.max()))
    compared = 0
    for axis, e in pm["axes"].items():
        for key in ("max_error_pct", "max_error_true_pct"):
            f = nm["axes"][axis][key]
            if e[key] is None:
                assert f is None, (axis, key)
                continue
            compared += 1
            assert abs(e[key] - f) <= POINTS_TOL, (axis, key, e[key], f)
    assert compared == 4  # E5 scores X and Y, measured and true


def test_the_fmi3_fitted_loop_equals_the_native_one_bit_for_bit(short_e5):
    (_, cols, nat), (m3, cols3, three) = short_e5["native"], short_e5["fmi3"]
    assert cols3 == cols and np.array_equal(three, nat), float(np.max(np.abs(three - nat)))
    assert m3["axes"] == short_e5["native"][0]["axes"]


def test_the_warning_names_the_fmus_that_differ():
    prov = {"parameter_file": "a.toml", "parameter_file_sha256": "a" * 64}
    assert parameter_file_warning({**prov, "fmu_parameter_file_sha256": {"plant": "a" * 64}}) is None
    text = parameter_file_warning({**prov, "fmu_parameter_file_sha256": {"plant": "b" * 64, "controller": "a" * 64}})
    assert "(plant)" in text and "bbbbbbbbbbbb" in text and "a.toml" in text


def test_make_fmus_params_builds_from_the_file():
    dry = subprocess.run(["make", "-n", "fmus", "PARAMS=my-stage.toml"], cwd=ROOT, capture_output=True, text=True)
    assert dry.returncode == 0, dry.stderr
    assert "-m stage6dof.fmus.build --params my-stage.toml" in dry.stdout
    assert "--out build/fmus" not in dry.stdout


def test_linearise_the_fitted_file(fitted_stage, tmp_path, capsys):
    out = tmp_path / "plant.mat"
    assert main(["model", "linearise", "--params", str(fitted_stage.file), "--with-amplifier", "--out", str(out)]) == 0
    mat = scipy.io.loadmat(out)
    lam = np.linalg.eigvals(mat["A"])
    freqs = np.sort(np.abs(lam[lam.imag > 0])) / (2 * np.pi)
    assert freqs == pytest.approx(StageDynamics(fitted_stage.fitted).mode_frequencies_hz, rel=1e-9)
    assert str(mat["parameter_file_sha256"][0]) == file_sha256(fitted_stage.file)
    assert main(["model", "linearise", "--out", str(tmp_path / "plant.txt")]) == 2
    assert ".npz or .mat" in capsys.readouterr().err
