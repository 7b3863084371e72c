"""What tests/test_realtime_glue.py and its slow aarch64 twin share: the native loop's plans with
either controller, hosts built for a purpose, an FMU's sources/ compiled as a plain set.

The loop is tests/native_host.py's (Trajectory → controller → StagePlant in the C host
tests/c_host/fmi_host.c); the controller is the native DMPC or the native PID.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

from stage6dof.fmus import binary
from tests import native_host as nh

C_DIR = nh.ROOT / "fmus" / "c"
CFLAGS = ("-O2", "-Wall", "-Wextra", "-Werror")
STATE_CALLS_EVERY = 250  # -g: a state round trip every this many steps


def unpack_all(fmu_dir: Path, dest: Path) -> dict[str, nh.Unpacked]:
    """The loop's FMUs and the PID, unpacked into ``dest`` (by instance name, the PID as "pid")."""
    fmus = nh.unpack_loop(fmu_dir, dest)
    folder = dest / "PID"
    with zipfile.ZipFile(Path(fmu_dir) / "PID.fmu") as z:
        z.extractall(folder)
    pid_md = nh.read_model_description(str(folder / "modelDescription.xml"))
    outputs = {t: [v.name for v in pid_md.modelVariables if v.causality == "output" and v.type == t] for t in nh._TYPES}
    fmus["pid"] = nh.Unpacked(folder, "PID", {v.name: v.valueReference for v in pid_md.modelVariables}, outputs)
    return fmus


def loop_plans(fmus: dict[str, nh.Unpacked], dest: Path, n_steps: int, controller: str = "DMPC") -> list[Path]:
    """Plans 0, 1, 2 of the E5 loop with the DMPC, or with the PID in its place (its same inputs)."""
    dest.mkdir(parents=True, exist_ok=True)
    plans = nh.write_loop_plans(fmus, dest, n_steps, 1e-4)
    if controller == "PID":
        text = plans[0].read_text().splitlines()
        pid, dmpc = fmus["pid"], fmus["controller"]
        body = [ln for ln in text if ln.split()[0] in ("link", "steps") or ln[:1] in "0123456789"]
        head = nh._plan("controller", pid, 1e-4, [f"real {pid.vr['sample_time']} {nh._num(1e-4)}"], False)
        head.append("inputs " + " ".join(str(pid.vr[n]) for n in (*nh.POSE_REF, *nh.POSE_MEAS)))
        real = (pid.outputs["Real"], dmpc.outputs["Real"])
        assert all(real[0].index(n) == real[1].index(n) for n in nh.VOLTAGES), "the plant's links need V_i in place"
        plans[0].write_text("\n".join(head + body) + "\n")
    return plans


def compile_host(out: Path, compiler: str = "gcc", count_malloc: bool = False, static: bool = False) -> Path:
    """The C host for ``compiler``; ``count_malloc``: -DHOST_COUNT_MALLOC -rdynamic (its -a counts strays)."""
    flags = ["-DHOST_COUNT_MALLOC", "-rdynamic"] if count_malloc else []
    cmd = [compiler, *CFLAGS, *flags, *binary.include_flags(), str(nh.HOST_SRC), "-o", str(out), "-ldl"]
    cmd += ["-static"] if static else []
    _run(cmd)
    return out


def compile_sources(folder: Path, out: Path, compiler: str = "gcc", flags: tuple[str, ...] = ()) -> Path:
    """``<compiler> -shared sources/*.c`` of an unpacked FMU (with ``flags``), into ``out``."""
    sources = sorted(str(p) for p in (folder / "sources").glob("*.c"))
    _run([compiler, *CFLAGS, "-fPIC", "-shared", *flags, f"-I{folder / 'sources'}", *sources, "-o", str(out), "-lm"])
    return out


def with_binary(u: nh.Unpacked, so: Path, dest: Path) -> nh.Unpacked:
    """A copy of the unpacked FMU whose binaries/linux64/<id>.so is ``so`` (another build of its sources)."""
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(u.folder, dest)
    target = dest / "binaries" / "linux64" / f"{u.model_id}.so"
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(so, target)
    return nh.Unpacked(dest, u.model_id, u.vr, u.outputs)


def memory_line(stderr: str) -> dict[str, int]:
    """The host's ``MEMORY allocs=… stray=…`` line (-a) as numbers."""
    line = next(ln for ln in stderr.splitlines() if ln.startswith("MEMORY "))
    return {k: int(v) for k, v in (item.split("=") for item in line.split()[1:])}


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)}\n{proc.stderr[-4000:]}")
