"""The Python FMUs carry the project's packages verbatim: no source text is rewritten (docs/toolchain.md).

fmus/build.py stages ``plant_model``, ``controller``, ``fmus/adapters`` and ``fmus/interfaces`` under the
versioned package name (``resources/stage6dof_v0_1_0/…``); they import each other
relatively, so the copies need no edit. For each of the four Python FMUs: every carried
file of those packages is byte-identical to the repository's file of the same relative
path, and the carried set is exactly the repository's files minus what the build leaves
out (``_SKIP_PARTS``: caches, the C twins, the offline fit; ``_SKIP_SUFFIXES``), which is
not empty; the only files the build writes itself are the two package ``__init__.py``
stubs and the FMU's entry module; pythonfmu's own package is carried as installed.
"""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest
import pythonfmu

from stage6dof.fmus import build
from stage6dof.plant_model.conventions import FMU_NAMES, FMU_PACKAGE

ROOT = build.PACKAGE_ROOT  # the folder the packages are copied from (the checkout)
CARRIED = ("plant_model", "controller", "fmus/adapters", "fmus/interfaces")
PREFIX = f"resources/{FMU_PACKAGE}/"
WRITTEN = {"__init__.py", "fmus/__init__.py"}  # the stubs stage_packages writes


def _repository_files() -> tuple[set[str], set[str]]:
    """(the files the FMUs should carry, the ones left out), as paths relative to ROOT."""
    kept, left_out = set(), set()
    for top in CARRIED:
        for path in (ROOT / top).rglob("*"):
            if not path.is_file():
                continue
            rel = path.relative_to(ROOT)
            inner = rel.relative_to(top)
            skipped = build._SKIP_PARTS.intersection(inner.parts) or path.suffix in build._SKIP_SUFFIXES
            (left_out if skipped else kept).add(rel.as_posix())
    return kept, left_out


def _members(fmu: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(fmu) as z:
        return {n: z.read(n) for n in z.namelist() if not n.endswith("/")}


@pytest.mark.parametrize("name", FMU_NAMES)
def test_the_carried_packages_are_the_repositorys_files_byte_for_byte(fmu_dir, name):
    members = _members(fmu_dir / f"{name}.fmu")
    carried = {m[len(PREFIX) :]: data for m, data in members.items() if m.startswith(PREFIX)}
    kept, left_out = _repository_files()
    assert set(carried) - WRITTEN == kept  # nothing missing, nothing extra
    for rel in sorted(kept):
        assert carried[rel] == (ROOT / rel).read_bytes(), f"{name}.fmu carries {rel} rewritten"
    assert sum(r.endswith(".py") for r in kept) > 20
    assert any("/c/" in r for r in left_out) and any("/identification/" in r for r in left_out)
    for rel in WRITTEN:
        assert carried[rel].decode().lstrip().startswith('"""'), rel  # a docstring stub, nothing else
        assert len(carried[rel].decode().splitlines()) == 1, rel
    entry = f"resources/{FMU_PACKAGE}_{name.lower()}.py"
    top = {m for m in members if m.startswith("resources/") and m.endswith(".py") and m.count("/") == 1}
    assert top == {entry}  # the entry module, written from build.ENTRY_TEMPLATE
    assert f"{name} FMU entry point" in members[entry].decode()


@pytest.mark.parametrize("name", FMU_NAMES)
def test_pythonfmus_package_is_carried_as_installed(fmu_dir, name):
    members = _members(fmu_dir / f"{name}.fmu")
    installed = Path(pythonfmu.__file__).parent
    carried = {m[len("resources/pythonfmu/") :]: d for m, d in members.items() if m.startswith("resources/pythonfmu/")}
    assert "fmi2slave.py" in carried
    for rel, data in carried.items():
        assert data == (installed / rel).read_bytes(), rel
