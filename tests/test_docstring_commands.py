"""The commands the generators' docstrings give run as written (from any folder, installed or not)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from stage6dof.controller import codegen_pid_trajectory
from stage6dof.plant_model import rng_tables

ROOT = Path(__file__).resolve().parents[1]


def _command_of(doc: str, start: str) -> list[str]:
    """The ``python -m …`` command of a docstring (up to its first ``[``-option or closing backticks)."""
    text = doc[doc.index(start) :]
    return text[: text.index("``")].split("[")[0].split()


def test_the_rng_tables_command_writes_the_committed_header(tmp_path):
    cmd = _command_of(rng_tables.__doc__, "python -m ")
    assert cmd == ["python", "-m", "stage6dof.plant_model.rng_tables"]
    out = tmp_path / "s6d_ziggurat.h"
    subprocess.run([sys.executable, *cmd[1:], str(out)], cwd=tmp_path, check=True, capture_output=True)
    assert out.read_bytes() == (ROOT / "plant_model" / "c" / "s6d_ziggurat.h").read_bytes()


@pytest.mark.slow
def test_the_codegen_command_writes_both_headers(tmp_path):
    cmd = _command_of(codegen_pid_trajectory.__doc__, "python -m ")
    assert cmd[:3] == ["python", "-m", "stage6dof.controller.codegen_pid_trajectory"]
    args = [sys.executable, *cmd[1:3], "--out", str(tmp_path), "--delays", "0"]
    subprocess.run(args, cwd=tmp_path, check=True, capture_output=True)
    names = {codegen_pid_trajectory.PID_HEADER, codegen_pid_trajectory.TRAJECTORY_HEADER}
    assert {p.name for p in tmp_path.iterdir()} == names
