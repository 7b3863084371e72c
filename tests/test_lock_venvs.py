"""Two fresh venvs from requirements.lock hold the same packages (slow: two full installs, ~2 min).

Each venv is made the way the Makefile's ``venv`` target makes ``.venv``: ``python -m venv``,
then ``pip install --require-hashes --no-deps -r requirements.lock``, then the project
itself, editable, ``--no-deps --no-build-isolation``. The two are built side by side in
temporary folders; their ``pip freeze --all`` outputs are equal line for line (pip and
setuptools included; the editable project line too, since both install the same checkout,
so nothing is excluded), and hold exactly the lock's pins (setuptools among them) plus
ensurepip's pip and the project — every package at the version the lock names, nothing
resolved anew.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "requirements.lock"
PIP = ("-m", "pip", "install", "-q", "--disable-pip-version-check")
BOOTSTRAP = {"pip", "setuptools"}  # what python -m venv may put in (ensurepip)

pytestmark = pytest.mark.slow


def _name(raw: str) -> str:
    return re.sub(r"[-_.]+", "-", raw).lower()  # PEP 503 normalisation


def _lock_pins() -> dict[str, str]:
    text = LOCK.read_text(encoding="utf-8")
    return {_name(m[0]): m[1] for m in re.findall(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)", text, re.M)}


def _make_venvs(folders: list[Path]) -> None:
    """The Makefile's three venv steps, each step run in every folder at once."""
    steps = [
        lambda v: [sys.executable, "-m", "venv", str(v)],
        lambda v: [str(v / "bin" / "python"), *PIP, "--require-hashes", "--no-deps", "-r", str(LOCK)],
        lambda v: [str(v / "bin" / "python"), *PIP, "--no-deps", "--no-build-isolation", "-e", str(ROOT)],
    ]
    for step in steps:
        procs = [subprocess.Popen(step(v), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for v in folders]
        for p in procs:
            out, err = p.communicate(timeout=1800)
            assert p.returncode == 0, f"{' '.join(p.args)}\n{err.decode()[-3000:]}"


def _freeze(venv: Path) -> list[str]:
    cmd = [str(venv / "bin" / "python"), "-m", "pip", "freeze", "--all", "--disable-pip-version-check"]
    return subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=300).stdout.splitlines()


def test_two_fresh_venvs_from_the_lock_freeze_the_same(tmp_path):
    folders = [tmp_path / "venv-a", tmp_path / "venv-b"]
    try:
        _make_venvs(folders)
        a, b = _freeze(folders[0]), _freeze(folders[1])
    finally:
        for f in folders:
            shutil.rmtree(f, ignore_errors=True)
    assert a == b
    pins = _lock_pins()
    assert len(pins) > 40
    pairs = [line.split("==") for line in a if "==" in line and not line.startswith(("#", "-e"))]
    frozen = {_name(n): v for n, v in pairs}
    assert {k: frozen.get(k) for k in pins} == pins  # every pin at the lock's version
    assert set(frozen) - set(pins) <= BOOTSTRAP  # nothing else but ensurepip's pip (setuptools is pinned)
    assert any(line.startswith("-e ") for line in a)  # and the project, editable
