"""Hostile input files, round two: every reader bounded (docs/limits.md §1, §2).

Each Python reader of a user's file — the CSV reference, the identification record, the
excitation, the parameter TOML — is handed special files (a FIFO, ``/dev/zero``, a folder),
a 131 072-byte line, a run of blank lines and deeply nested TOML, in one child process
under a 3 GB address-space limit (``RLIMIT_AS``, what ``prlimit --as`` sets) and a time
limit: every case is a one-line refusal of the reader's own error type naming the path,
never a hang, a traceback or an unbounded allocation. The native readers get the same
special files through the Trajectory FMU in tests/test_hostile_states.py.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

AS_LIMIT = 3 << 30  # bytes of address space for the child

PROBE = r"""
import json, sys
from stage6dof.controller.reference_csv import load_reference_csv
from stage6dof.plant_model.excitation import load_excitation_csv
from stage6dof.plant_model.identification.records import load_record
from stage6dof.plant_model.parameters import load_parameters

params = load_parameters()
READERS = {
    "reference": lambda p: load_reference_csv(p, params),
    "record": lambda p: load_record(p, params),
    "excitation": lambda p: load_excitation_csv(p, params),
    "parameters": lambda p: load_parameters(p),
}
for reader, path in json.loads(sys.argv[1]):
    try:
        READERS[reader](path)
        verdict = ["accepted", ""]
    except ValueError as exc:  # every reader's error type is a ValueError (DataFileError, ParameterError …)
        verdict = ["refused", str(exc)]
    except Exception as exc:  # a traceback-class failure: reported, the test fails on it
        verdict = ["crashed", f"{type(exc).__name__}: {exc}"]
    print(json.dumps([reader, path, *verdict]), flush=True)
"""


def _limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))


def _files(tmp: Path, heavy: bool) -> dict[str, str]:
    fifo = tmp / "fifo.csv"
    os.mkfifo(fifo)
    folder = tmp / "folder.csv"
    folder.mkdir()
    long_line = tmp / "long.csv"
    long_line.write_text("time,x,y,alpha,theta_x,theta_y,z\n" + "0," * 65536 + "0\n", encoding="utf-8")
    blank = tmp / "blank.csv"
    rows = "time,x,y,alpha,theta_x,theta_y,z\n0,0,0,0,0,0,0\n0.001,0,0,0,0,0,0\n"
    blank.write_bytes(rows.encode() + b"\n" * ((300 << 20) if heavy else (8 << 20)))
    nested = tmp / "nested.toml"
    nested.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    digits = tmp / "digits.toml"
    digits.write_text("a = " + "9" * 5000 + "\n", encoding="utf-8")
    files = {"FIFO": str(fifo), "/dev/zero": "/dev/zero", "folder": str(folder), "long line": str(long_line)}
    files["blank lines"] = str(blank)
    files["nested TOML"], files["5000 digits"] = str(nested), str(digits)
    return files


def _probe(tmp: Path, heavy: bool) -> list[list[str]]:
    files = _files(tmp, heavy)
    toml_only = ("nested TOML", "5000 digits")
    cases = [
        [reader, path]
        for label, path in files.items()
        for reader in ("reference", "record", "excitation", "parameters")
        if (reader == "parameters") == (label in toml_only) or label in ("FIFO", "/dev/zero", "folder")
    ]
    done = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(cases)],
        capture_output=True,
        text=True,
        timeout=120 if heavy else 60,
        preexec_fn=_limits,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    out = [json.loads(line) for line in done.stdout.splitlines()]
    assert [o[:2] for o in out] == cases
    return out


def _check(results: list[list[str]]) -> None:
    for reader, path, verdict, message in results:
        assert verdict == "refused", (reader, path, verdict, message)
        assert "\n" not in message and path in message, (reader, path, message)


def test_special_and_huge_files_are_refused_in_one_line(tmp_path):
    results = _probe(tmp_path, heavy=False)
    _check(results)
    by = {(r[0], r[1]): r[3] for r in results}
    assert "FIFO" in by[("reference", str(tmp_path / "fifo.csv"))]
    assert "character device" in by[("record", "/dev/zero")]


@pytest.mark.slow
def test_300_mb_of_blank_lines_are_refused_within_the_limits(tmp_path):
    _check(_probe(tmp_path, heavy=True))
