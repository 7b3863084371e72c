"""Reproducible FMU builds: the same tree gives byte-identical .fmu files, readable by all.

Two builds of the same commit — each of the four FMUs of every kind (Python, native FMI
2.0, FMI 3.0), under a restrictive umask — give files with equal SHA-256, each validating
in fmpy; the files are mode 0644 whatever the umask, and so is every zip member, each
dated at the zip epoch and written in sorted order (fmus/archive.py); the GUID is a digest
of the content, so changing one entry of the parameter file changes it. One FMU per kind
runs in the default tier, the others in the slow one (a native build takes 8–50 s).
"""

from __future__ import annotations

import hashlib
import os
import stat
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from stage6dof.fmus import archive, build, native
from stage6dof.plant_model.conventions import FMU_KINDS, FMU_NAMES
from stage6dof.plant_model.parameters import DEFAULT_PARAMETER_FILE


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _build_twice(tmp_path: Path, make) -> tuple[list[Path], list[Path]]:
    old = os.umask(0o077)  # a restrictive umask must not make the files private
    try:
        return make(tmp_path / "a"), make(tmp_path / "b")
    finally:
        os.umask(old)


def _builder(kind: str, name: str) -> Callable[[Path], Path]:
    if kind == "python":
        spec = next(s for s in build.python_specs() if s.name == name)
        return lambda out: build.build_fmu(spec, out)
    nat = name
    if kind == "native":
        return lambda out: native.build_native_fmu(nat, out, DEFAULT_PARAMETER_FILE)
    return lambda out: native.build_fmi3_fmu(nat, out, DEFAULT_PARAMETER_FILE)


# one FMU per kind in the default tier (the Python Trajectory too: its build is cheap), the rest slow
DEFAULT_TIER = {("python", "StagePlant"), ("python", "Trajectory"), ("native", "StagePlant"), ("fmi3", "Trajectory")}
CASES = [
    pytest.param(kind, name, id=f"{kind}-{name}", marks=() if (kind, name) in DEFAULT_TIER else pytest.mark.slow)
    for kind in FMU_KINDS
    for name in FMU_NAMES
]


@pytest.mark.parametrize(("kind", "name"), CASES)
def test_two_builds_are_byte_identical_and_readable(tmp_path, kind, name):
    make = _builder(kind, name)
    a, b = _build_twice(tmp_path, make)
    assert a.name == b.name == f"{name}.fmu" and a.parent != b.parent
    assert _sha(a) == _sha(b)
    assert validate_fmu(str(a)) == []
    assert stat.S_IMODE(a.stat().st_mode) == 0o644, oct(a.stat().st_mode)
    _assert_fixed_zip_metadata(a)


def _assert_fixed_zip_metadata(fmu: Path) -> None:
    """Every member: a Unix regular file of mode 0644, dated 1980-01-01 00:00 (the zip epoch),
    written in sorted order, no folder entries (fmus/archive.py)."""
    with zipfile.ZipFile(fmu) as z:
        infos = z.infolist()
    names = [i.filename for i in infos]
    assert names == sorted(names) and "modelDescription.xml" in names
    assert any(n.startswith("binaries/") for n in names)
    for i in infos:
        assert not i.is_dir(), i.filename
        assert i.date_time == archive.ZIP_EPOCH, (i.filename, i.date_time)
        assert i.create_system == 3, i.filename  # Unix, so the mode is read
        assert i.external_attr >> 16 == stat.S_IFREG | 0o644, (i.filename, oct(i.external_attr >> 16))


def test_one_changed_parameter_entry_changes_the_guid(tmp_path):
    changed = tmp_path / "stage6dof.toml"
    text = DEFAULT_PARAMETER_FILE.read_text(encoding="utf-8")
    assert "zeta      = { value = 0.03," in text
    changed.write_text(text.replace("zeta      = { value = 0.03,", "zeta      = { value = 0.031,"), encoding="utf-8")
    spec = next(s for s in build.python_specs() if s.name == "StagePlant")
    nominal = build.build_fmu(spec, tmp_path / "nominal")
    other = build.build_fmu(spec, tmp_path / "other", parameter_file=changed)
    assert read_model_description(str(nominal)).guid != read_model_description(str(other)).guid
    nat = "StagePlant"
    n1 = native.build_native_fmu(nat, tmp_path / "n1", DEFAULT_PARAMETER_FILE)
    n2 = native.build_native_fmu(nat, tmp_path / "n2", changed)
    assert read_model_description(str(n1)).guid != read_model_description(str(n2)).guid
