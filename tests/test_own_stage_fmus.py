"""Your own stage's FMUs and linear model: built from a fitted file, run, named in metrics.json.

The fitted file is the session fixture ``fitted_stage`` (tests/conftest.py).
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
from stage6dof.plant_model.conventions import FMU_DIR_ENV, FMU_NAMES
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.parameters import file_sha256

ROOT = Path(__file__).resolve().parent.parent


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
