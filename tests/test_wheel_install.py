"""``pip install stage6dof`` as a user would: a wheel from the checkout, a fresh venv, an empty folder.

The wheel is built from the checkout (``python -m build``), installed non-editable into a
fresh venv with the locked dependencies; in an empty folder ``stage6dof build`` and
``stage6dof run e5 --duration 0.2`` work, the FMUs land in the per-user cache folder
(``XDG_CACHE_HOME`` set to a temp path), and site-packages holds no ``build/`` and no
top-level ``plant_model``, ``controller``, ``fmus`` or ``harness``. The sdist carries the
C sources, headers and the parameter file. Slow: it creates a venv and installs the
dependencies from the registry (or pip's cache).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NEEDED = (
    "plant_model/data/stage6dof.toml",
    "plant_model/c/s6d_plant.c",
    "plant_model/c/s6d_common.h",
    "controller/c/s6d_dmpc.c",
    "fmus/c/s6d_fmi2.c",
    "fmus/c/s6d_state.h",
    "fmus/c/models/s6d_stageplant.c",
)


def _run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, check=False, **kw)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.fixture(scope="module")
def dist(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(ROOT)])
    return out


@pytest.mark.slow
def test_sdist_and_wheel_carry_the_c_sources_and_the_parameter_file(dist):
    wheel = next(dist.glob("stage6dof-*.whl"))
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
    for rel in NEEDED:
        assert f"stage6dof/{rel}" in names, rel
    tops = {n.split("/")[0] for n in names}
    assert tops <= {"stage6dof", next(n for n in tops if n.endswith(".dist-info"))}, tops
    sdist = next(dist.glob("stage6dof-*.tar.gz"))
    with tarfile.open(sdist) as t:
        members = {m.name.split("/", 1)[1] for m in t.getmembers() if "/" in m.name}
    for rel in NEEDED:
        assert rel in members, rel


@pytest.mark.slow
def test_installed_wheel_builds_and_runs_in_an_empty_folder(dist, tmp_path):
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", str(venv)])
    py = venv / "bin" / "python"
    _run(
        [
            str(py),
            "-m",
            "pip",
            "install",
            "-q",
            "--disable-pip-version-check",
            "--require-hashes",
            "--no-deps",
            "-r",
            str(ROOT / "requirements.lock"),
        ]
    )
    wheel = next(dist.glob("stage6dof-*.whl"))
    _run([str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", "--no-deps", str(wheel)])
    work = tmp_path / "empty"
    work.mkdir()
    env = {"PATH": f"{venv / 'bin'}:/usr/bin:/bin", "HOME": str(tmp_path), "XDG_CACHE_HOME": str(tmp_path / "cache")}
    where = _run([str(venv / "bin" / "stage6dof"), "where"], cwd=work, env=env).stdout
    assert str(tmp_path / "cache") in where
    _run([str(venv / "bin" / "stage6dof"), "build"], cwd=work, env=env)
    built = sorted(p.name for p in (tmp_path / "cache").rglob("*.fmu"))
    assert {"StagePlant.fmu", "DMPC.fmu", "PID.fmu", "Trajectory.fmu"} <= set(built), built
    _run(
        [str(venv / "bin" / "stage6dof"), "run", "e5", "--duration", "0.2", "--out", "run", "--quiet"],
        cwd=work,
        env=env,
    )
    metrics = json.loads((work / "run" / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip())
    present = {p.name for p in site.iterdir()}
    assert not present & {"plant_model", "controller", "fmus", "harness"}, present
    assert not list(site.rglob("*.fmu")), "FMUs were written into site-packages"
    if "build" in present:  # only PyPA's build (a dev dependency in the lock), never an FMU folder of ours
        assert (site / "build" / "__init__.py").is_file() and list(site.glob("build-*.dist-info")), present
    assert list(work.iterdir()) == [work / "run"]  # nothing written into the folder but the run
