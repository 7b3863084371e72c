"""Reproducible FMU builds: the same tree gives byte-identical .fmu files, readable by all.

Two builds of the same commit — every kind of FMU — give files with equal SHA-256, each
validating in fmpy; the GUID is a digest of the content, so changing one entry of the
parameter file changes it; the files are mode 0644 whatever the umask.
"""

from __future__ import annotations

import hashlib
import os
import stat
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from stage6dof.fmus import build, native
from stage6dof.plant_model.parameters import DEFAULT_PARAMETER_FILE


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _build_twice(tmp_path: Path, make) -> tuple[list[Path], list[Path]]:
    old = os.umask(0o077)  # a restrictive umask must not make the files private
    try:
        return make(tmp_path / "a"), make(tmp_path / "b")
    finally:
        os.umask(old)


@pytest.mark.parametrize("kind", ["python", "native"])
def test_two_builds_are_byte_identical_and_readable(tmp_path, kind):
    if kind == "python":
        specs = [s for s in build.FMUS if s.name in ("StagePlant", "Trajectory")]
        make = lambda out: [build.build_fmu(s, out) for s in specs]  # noqa: E731
    else:
        make = lambda out: [native.build_native_fmu(s, out, DEFAULT_PARAMETER_FILE) for s in native.NATIVE.values()]  # noqa: E731
    first, second = _build_twice(tmp_path, make)
    for a, b in zip(first, second, strict=True):
        assert _sha(a) == _sha(b), a.name
        assert validate_fmu(str(a)) == [], a.name
        assert stat.S_IMODE(a.stat().st_mode) == 0o644, oct(a.stat().st_mode)


def test_one_changed_parameter_entry_changes_the_guid(tmp_path):
    changed = tmp_path / "stage6dof.toml"
    text = DEFAULT_PARAMETER_FILE.read_text(encoding="utf-8")
    assert "zeta      = { value = 0.03," in text
    changed.write_text(text.replace("zeta      = { value = 0.03,", "zeta      = { value = 0.031,"), encoding="utf-8")
    spec = next(s for s in build.FMUS if s.name == "StagePlant")
    nominal = build.build_fmu(spec, tmp_path / "nominal")
    other = build.build_fmu(spec, tmp_path / "other", parameter_file=changed)
    assert read_model_description(str(nominal)).guid != read_model_description(str(other)).guid
    nat = native.NATIVE["StagePlant"]
    n1 = native.build_native_fmu(nat, tmp_path / "n1", DEFAULT_PARAMETER_FILE)
    n2 = native.build_native_fmu(nat, tmp_path / "n2", changed)
    assert read_model_description(str(n1)).guid != read_model_description(str(n2)).guid
