"""The native closed loop in the C host tests/c_host/fmi_host.c: compile it, write its plans, read its record.

Shared by tests/test_native_hosts.py and bench/bench_native.py. The loop is our master's
(docs/interfaces.md §1): Trajectory → DMPC → StagePlant, Gauss-Seidel in the order controller,
plant, trajectory (plans 0, 1, 2), the connected outputs' start values copied into the
inputs before the first step (``-s``), every output of every FMU recorded at t_0 and
after every step (``-o``: float64 rows) — the same rows as
``Master(build_system(RunSpec(scenario, "dmpc", preview=L, seed=…, fmu_kind="native")))``.
The instances are named like the master's components, so a record column is named like
the master's (``controller.V_1``, ``plant.x_meas``, …). On Windows (the mingw build run
under wine) paths are handed over as ``Z:/…`` (wine's drive for /).
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy import read_model_description

from stage6dof.fmus import binary
from stage6dof.plant_model.conventions import POSE_MEAS, POSE_REF, VOLTAGES

ROOT = Path(__file__).resolve().parents[1]
HOST_SRC = ROOT / "tests" / "c_host" / "fmi_host.c"
MINGW = "x86_64-w64-mingw32-gcc"
LOOP = (("controller", "DMPC"), ("plant", "StagePlant"), ("trajectory", "Trajectory"))  # plans 0, 1, 2
_TYPES = {"Real": "outputs", "Integer": "integer_outputs", "Boolean": "boolean_outputs"}

__all__ = ["HOST_SRC", "LOOP", "Unpacked", "compile_host", "unpack_loop", "write_loop_plans", "run_host", "read_record"]


def compile_host(out_dir: Path, compiler: str = "gcc") -> Path:
    """gcc (or mingw: ``fmi_host.exe``) the host into ``out_dir``; raises with the compiler's message."""
    exe = Path(out_dir) / ("fmi_host.exe" if compiler == MINGW else "fmi_host")
    libs = [] if compiler == MINGW else ["-ldl"]
    flags = ["-O2", "-Wall", "-Wextra", "-Werror", *binary.include_flags()]
    cmd = [compiler, *flags, str(HOST_SRC), "-o", str(exe), *libs]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}\n{proc.stderr}")
    return exe


@dataclass(frozen=True)
class Unpacked:
    """One FMU unpacked for the host: its folder, model identifier and outputs by type."""

    folder: Path
    model_id: str
    vr: dict[str, int]
    outputs: dict[str, list[str]]  # "Real" | "Integer" | "Boolean" → output names, model-description order


def unpack_loop(fmu_dir: Path, dest: Path) -> dict[str, Unpacked]:
    """The loop's three FMUs of ``fmu_dir`` unpacked into ``dest``, by instance name."""
    out = {}
    for instance, name in LOOP:
        fmu = Path(fmu_dir) / f"{name}.fmu"
        folder = Path(dest) / name
        if folder.exists():
            shutil.rmtree(folder)
        with zipfile.ZipFile(fmu) as z:
            z.extractall(folder)
        md = read_model_description(str(fmu))
        outputs: dict[str, list[str]] = {t: [] for t in _TYPES}
        for v in md.modelVariables:
            if v.causality == "output" and v.type in outputs:
                outputs[v.type].append(v.name)
        vr = {v.name: v.valueReference for v in md.modelVariables}
        out[instance] = Unpacked(folder, md.coSimulation.modelIdentifier, vr, outputs)
    return out


def _num(x: float) -> str:
    return repr(float(x))  # 17 significant digits: strtod gives back the same double


def _host_path(path: Path, windows: bool) -> str:
    return f"Z:{Path(path).resolve().as_posix()}" if windows else str(path)


def record_columns(fmus: dict[str, Unpacked]) -> list[str]:
    """The record's columns: time, then each plan's Real, Integer and Boolean outputs."""
    cols = ["time"]
    for instance, _ in LOOP:
        for kind in _TYPES:
            cols += [f"{instance}.{n}" for n in fmus[instance].outputs[kind]]
    return cols


def _plan(instance: str, u: Unpacked, h: float, params: list[str], windows: bool) -> list[str]:
    lines = [f"fmu {_host_path(u.folder, windows)} {u.model_id}", f"instance {instance}", f"time 0 {_num(h)}", *params]
    for kind, directive in _TYPES.items():
        if u.outputs[kind]:
            lines.append(f"{directive} " + " ".join(str(u.vr[n]) for n in u.outputs[kind]))
    return lines


def write_loop_plans(
    fmus: dict[str, Unpacked],
    dest: Path,
    n_steps: int,
    h: float,
    scenario: int = 5,
    preview: int = 10,
    seed: int = 0,
    windows: bool = False,
    controller_reals: dict[str, float] | None = None,
) -> list[Path]:
    """Plans 0, 1, 2 (controller, plant, trajectory) of the master's loop; returns their paths.

    ``controller_reals``: more Real parameters of the DMPC (``du_max_in`` …)."""
    c, p, t = fmus["controller"], fmus["plant"], fmus["trajectory"]
    reals = {"sample_time": h, **(controller_reals or {})}
    ctrl = _plan(
        "controller",
        c,
        h,
        [*(f"real {c.vr[k]} {_num(v)}" for k, v in reals.items()), f"integer {c.vr['preview_samples']} {preview}"],
        windows,
    )
    ctrl.append("inputs " + " ".join(str(c.vr[n]) for n in (*POSE_REF, *POSE_MEAS)))
    ctrl += [f"link {j} 2 {p_out}" for j, p_out in enumerate(t.outputs["Real"].index(n) for n in POSE_REF)]
    ctrl += [f"link {6 + j} 1 {p.outputs['Real'].index(n)}" for j, n in enumerate(POSE_MEAS)]
    ctrl += ["steps", " ".join("0" for _ in range(12))]  # every input linked: the values are never used
    plant = _plan("plant", p, h, [f"nsteps {n_steps}", f"integer {p.vr['seed']} {seed}"], windows)
    plant.append("inputs " + " ".join(str(p.vr[n]) for n in VOLTAGES))
    plant += [f"link {j} 0 {c.outputs['Real'].index(n)}" for j, n in enumerate(VOLTAGES)]
    plant += ["steps", " ".join("0" for _ in range(6))]
    traj = _plan(
        "trajectory",
        t,
        h,
        [
            f"integer {t.vr['scenario']} {scenario}",
            f"integer {t.vr['lead_samples']} {preview}",
            f"real {t.vr['sample_time']} {_num(h)}",
        ],
        windows,
    )
    traj += ["inputs", "steps", "-"]
    paths = []
    for i, lines in enumerate((ctrl, plant, traj)):
        path = Path(dest) / f"loop_{i}.plan"
        path.write_text("\n".join(lines) + "\n")
        paths.append(path)
    return paths


def run_host(
    exe: Path,
    plans: list[Path],
    *flags: str,
    record: Path | None = None,
    prefix: tuple[str, ...] = (),
    windows: bool = False,
    env: dict[str, str] | None = None,
    timeout: float = 600,
) -> subprocess.CompletedProcess:
    """Run the host: ``prefix`` (valgrind …, wine) + exe + flags (+ ``-s -o record``) + plans."""
    rec = ["-s", "-o", _host_path(record, windows)] if record is not None else []
    cmd = [*prefix, str(exe), *flags, *rec, *(_host_path(p, windows) for p in plans)]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, check=False, timeout=timeout)


def read_record(path: Path, columns: list[str]) -> np.ndarray:
    """The host's record file as rows × columns."""
    data = np.fromfile(path, dtype=np.float64)
    assert data.size % len(columns) == 0, f"{path}: {data.size} values are not rows of {len(columns)}"
    return data.reshape(-1, len(columns))
