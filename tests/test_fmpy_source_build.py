"""The native FMUs build from the sources they ship, by fmpy's cmake build, and run as shipped.

FMI 2.0 §2.3 (``<SourceFiles>`` of the model description), FMI 3.0 §2.4
(``sources/buildDescription.xml``); docs/interfaces.md §5. For each native FMU of both kinds:
the FMU minus its ``binaries/`` is built by ``fmpy.build.build_platform_binary`` (cmake, the
importer's own build, no flag of ours) into exactly one platform binary; the FMU so rebuilt,
put in place of the shipped one in our master's closed loop (E5 with the DMPC and tightened
Δu bounds, so OSQP solves from the first step; E5 with the PID for the PID), gives the same
recorded outputs as the loop of the shipped FMUs, bit for bit (noise on).

Why bit for bit and not a tolerance: the same C sources through the same gcc on the same
machine; cmake's Release flags (-O3 -DNDEBUG) instead of our -O2 change no floating-point
result, since gcc makes no value-changing transformation without -ffast-math, and x86-64's
baseline instruction set has no fused multiply-add, so the -ffp-contract=off that our
build passes and the FMI 2.0 source listing cannot carry is moot here.

The FMI 3.0 StagePlant's cmake build is tests/test_fmi3.py's; the native FMI 2.0 StagePlant
runs in the default tier, every other FMU in the slow one (each build takes 4–10 s).
"""

from __future__ import annotations

import shutil
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from stage6dof.fmus import archive
from stage6dof.harness.master import Master
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.harness.system import Component

DURATION_S = 0.2
SEED = 4
TIGHT = {"du_max_in": 0.2, "du_max_out": 0.1}  # V per sample: OSQP from the first E5 step (test_native_loop.py)
ROLE = {"StagePlant": "plant", "DMPC": "controller", "PID": "controller", "Trajectory": "trajectory"}
PLATFORM = {"native": "linux64", "fmi3": "x86_64-linux"}

pytestmark = pytest.mark.skipif(
    shutil.which("cmake") is None,
    reason="cmake is not installed (fmpy's source build needs it: apt-get install cmake, or make native-tools)",
)

CASES = [
    pytest.param("native", "StagePlant", id="native-StagePlant"),
    *(pytest.param("native", n, id=f"native-{n}", marks=pytest.mark.slow) for n in ("DMPC", "PID", "Trajectory")),
    *(pytest.param("fmi3", n, id=f"fmi3-{n}", marks=pytest.mark.slow) for n in ("DMPC", "PID", "Trajectory")),
]


def rebuilt_by_fmpy(fmu: Path, tmp: Path) -> Path:
    """``fmu`` without its binaries, its sources built by fmpy's cmake build, zipped again."""
    from fmpy.build import build_platform_binary

    folder = tmp / "unzipped"
    with zipfile.ZipFile(fmu) as z:
        for m in z.namelist():
            if not m.startswith("binaries/"):
                z.extract(m, folder)
    assert not (folder / "binaries").exists()
    (tmp / "cmake").mkdir()
    build_platform_binary(folder, tmp / "cmake")
    members = {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}
    return archive.write_fmu(tmp / fmu.name, members)


def _loop(kind: str, name: str, fmu_dir: Path, swap: Path | None = None) -> tuple[list[str], np.ndarray]:
    spec = RunSpec("e5", "pid" if name == "PID" else "dmpc", duration_s=DURATION_S, seed=SEED, fmu_kind=kind)
    desc = build_system(spec, fmu_dir=fmu_dir)
    if name != "PID":
        desc = desc.with_parameters("controller", **TIGHT)
    if swap is not None:
        comps = tuple(Component(c.name, swap, c.parameters) if c.name == ROLE[name] else c for c in desc.components)
        assert sum(c.fmu == swap for c in comps) == 1
        desc = replace(desc, components=comps)
    result = Master(desc).run()
    assert result.status == "ok", result.error
    return result.columns, result.rows()


@pytest.mark.parametrize(("kind", "name"), CASES)
def test_fmpys_build_of_the_shipped_sources_runs_as_the_shipped_binary(kind, name, fmu_dir, native_fmu_dirs, tmp_path):
    shipped = native_fmu_dirs[kind] / f"{name}.fmu"
    rebuilt = rebuilt_by_fmpy(shipped, tmp_path)
    binaries = sorted(m for m in zipfile.ZipFile(rebuilt).namelist() if m.startswith("binaries/"))
    assert binaries == [f"binaries/{PLATFORM[kind]}/{name}.so"]  # one binary, from the sources alone
    assert read_model_description(str(rebuilt)).guid == read_model_description(str(shipped)).guid
    cols, rows = _loop(kind, name, fmu_dir)
    cols2, rows2 = _loop(kind, name, fmu_dir, swap=rebuilt)
    assert cols2 == cols and rows.shape == rows2.shape == (round(DURATION_S / 1e-4) + 1, len(cols))
    assert np.array_equal(rows2, rows), float(np.max(np.abs(rows2 - rows)))
    assert np.ptp(rows[:, cols.index("controller.V_2")]) > 1.0  # the loop moved the stage
    if name != "PID":  # the DMPC's OSQP path ran in both (status 1 solved, 2 at the budget: docs/interfaces.md §5)
        assert np.count_nonzero(np.isin(rows[:, cols.index("controller.solver_status")], (1, 2))) > 50
