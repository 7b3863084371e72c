"""``stage6dof --version``, ``stage6dof where`` and a light ``--help``.

``--version`` names the project version (the one pyproject.toml reads), the commit, and
for every FMU in the folder in use its GUID and the SHA-256 of the parameter file it
carries; ``where`` names the FMU folder and why (``$STAGE6DOF_FMU_DIR``, the checkout, the
per-user cache); neither, nor ``--help``, loads a numerical library.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
import zipfile
from pathlib import Path

from fmpy import read_model_description

from stage6dof.plant_model import conventions

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "osqp", "control", "matplotlib", "fmpy", "pyarrow", "dask")


def _cli(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "stage6dof.harness", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
        check=False,
    )


def test_version_names_the_version_the_commit_and_every_fmu(fmu_dir):
    proc = _cli("--version")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0] == f"stage6dof {conventions.VERSION}"
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    assert lines[1].startswith(f"commit: {head}")
    for name in conventions.FMU_NAMES:
        fmu = fmu_dir / f"{name}.fmu"
        guid = read_model_description(str(fmu)).guid
        with zipfile.ZipFile(fmu) as z:
            sha = hashlib.sha256(z.read("resources/stage6dof.toml")).hexdigest()
        assert f"python/{name}: GUID {guid}, parameter file SHA-256 {sha}" in proc.stdout


def test_version_is_the_one_pyproject_reads():
    text = (ROOT / "pyproject.toml").read_text()
    assert 'version = { attr = "stage6dof.plant_model.conventions.VERSION" }' in text
    from importlib import metadata

    assert metadata.version("stage6dof") == conventions.VERSION


def test_where_follows_the_environment_variable(tmp_path):
    import os

    env = {**os.environ, conventions.FMU_DIR_ENV: str(tmp_path / "mine")}
    proc = _cli("where", env=env)
    assert proc.returncode == 0, proc.stderr
    assert f"FMU folder: {tmp_path / 'mine'} (${conventions.FMU_DIR_ENV})" in proc.stdout
    assert "not built" in proc.stdout and "stage6dof build" in proc.stdout
    proc = _cli("where")
    assert f"FMU folder: {ROOT / 'build' / 'fmus'} (the repository checkout)" in proc.stdout


def test_help_version_and_where_load_no_numerical_library():
    code = (
        "import sys\n"
        "from stage6dof.harness.cli import main\n"
        "for argv in (['--help'], ['run', '--help'], ['sweep', '--help'], ['--version'], ['where']):\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit:\n"
        "        pass\n"
        f"print(sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == "[]"
