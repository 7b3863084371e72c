"""The same bits on aarch64 (docs/realtime.md §5; slow tier): every native FMU built from its
sources/ alone with Debian's gcc-aarch64-linux-gnu and its default flags, no fused
multiply-add in the object code, and the E5 loop — Trajectory → DMPC or PID → StagePlant —
run under qemu-user giving the x86-64 rows bit for bit.

``make cross-tools`` installs the tools (``make test-slow`` runs it first); without them
the test skips naming what is missing.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests import native_host as nh
from tests import realtime_glue as rg

pytestmark = pytest.mark.slow

CC, OBJDUMP, QEMU = "aarch64-linux-gnu-gcc", "aarch64-linux-gnu-objdump", "qemu-aarch64"
SYSROOT = Path("/usr/aarch64-linux-gnu")
N_STEPS = 4000
# every fused multiply-add (and multiply-subtract) of AArch64, scalar and vector
FMA = re.compile(r"\s(fmadd|fmsub|fnmadd|fnmsub|fmla|fmls)\s")


def _missing() -> list[str]:
    missing = [t for t in (CC, OBJDUMP, QEMU) if shutil.which(t) is None]
    return missing + ([] if (SYSROOT / "lib").is_dir() else [f"{SYSROOT}/lib (libc6-dev-arm64-cross)"])


@pytest.fixture(scope="module")
def cross(native_fmu_dir, tmp_path_factory) -> dict:
    missing = _missing()
    if missing:
        pytest.skip(f"no aarch64 cross toolchain: {', '.join(missing)} missing (make cross-tools installs them)")
    tmp = tmp_path_factory.mktemp("aarch64")
    fmus = rg.unpack_all(native_fmu_dir, tmp / "fmus")
    arm = {}
    for key, u in fmus.items():
        so = rg.compile_sources(u.folder, tmp / f"{u.model_id}.aarch64.so", compiler=CC)
        arm[key] = rg.with_binary(u, so, tmp / "aarch64" / u.model_id)
    return {
        "tmp": tmp,
        "fmus": fmus,
        "arm": arm,
        "host": rg.compile_host(tmp / "fmi_host"),
        "arm_host": rg.compile_host(tmp / "fmi_host.aarch64", compiler=CC),
    }


@pytest.mark.parametrize("name", ["StagePlant", "DMPC", "PID", "Trajectory"])
def test_the_aarch64_object_code_has_no_fused_multiply_add(cross, name):
    so = next(u for u in cross["arm"].values() if u.model_id == name).folder / "binaries" / "linux64" / f"{name}.so"
    code = subprocess.run([OBJDUMP, "-d", str(so)], capture_output=True, text=True, check=True).stdout
    assert "ret" in code and len(code) > 10_000  # the disassembly of a real binary
    fused = FMA.findall(code)
    assert not fused, f"{name}: {len(fused)} fused multiply-adds ({sorted(set(fused))})"


def _rows(cross: dict, fmus: dict, host: Path, prefix: tuple[str, ...], name: str, controller: str) -> np.ndarray:
    plans = rg.loop_plans(fmus, cross["tmp"] / f"plans_{name}", N_STEPS, controller)
    record = cross["tmp"] / f"{name}.bin"
    proc = nh.run_host(host, plans, "-q", record=record, prefix=prefix, timeout=1800)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return np.fromfile(record, dtype=np.float64)


@pytest.mark.parametrize("controller", ["DMPC", "PID"])
def test_the_aarch64_loop_under_qemu_gives_the_x86_64_rows_bit_for_bit(cross, controller):
    x86 = _rows(cross, cross["fmus"], cross["host"], (), f"x86_{controller}", controller)
    arm = _rows(cross, cross["arm"], cross["arm_host"], (QEMU, "-L", str(SYSROOT)), f"arm_{controller}", controller)
    assert arm.size == x86.size > N_STEPS * 10
    differ = np.flatnonzero(arm.view(np.uint64) != x86.view(np.uint64))
    assert differ.size == 0, f"{differ.size} of {x86.size} values differ, first at {differ[:5]}"
