"""Benchmark: CPU time of every fmi2DoStep of each native FMU, forced worst cases included.

``run(quick) -> dict``; ``python -m bench.bench_worst_case [--quick]`` prints the table
(docs/worst-case.md §4). Never a timed assertion.

Each native FMU of ``build/fmus/native`` is loaded with fmpy, instantiated and
initialised; then a small C helper (bench/c/dostep_timer.c) sets the inputs of step k,
calls the FMU's own ``fmi2DoStep`` and reads its integer outputs, timing the doStep alone
in CPU time of the thread (``CLOCK_THREAD_CPUTIME_ID``). Every case runs ``repeats``
times on fresh instances with the same inputs (the same work step for step); the table
gives median, p99 and max of every step's time in the first run (``raw``) and of
every step's least time over the runs (``least``: the step's own work with the machine's
disturbances — interrupts, a neighbour's cache traffic — mostly removed).

Cases (Ts = 100 µs, the FMUs' defaults otherwise):

- DMPC ``far_outside``: every reference 1 mm / 10 mrad with a random sign per axis and
  step, the measured pose random within ±1 µm / ±10 µrad: every step a new QP whose
  unconstrained move breaks the bounds (bound_active), most steps at the budget;
- DMPC ``saturated``: a constant reference 1 mm / 10 mrad outside the stroke on every
  axis, the stage at home: the constraints stay active, the warm start is exact;
- DMPC ``tracking``: a 2 µm, 200 Hz circle in X-Y with the pose following it with a
  lag: the fast path and OSQP steps of ordinary tracking;
- StagePlant ``random_volts``: every effect on, each leg's command jumping to a random
  voltage in [V_min, V_max] every step (slew limit, hysteresis and noise at work);
- PID ``random``, Trajectory ``E5``: their ordinary per-step work.

Targets (issue 21): DMPC max ≤ 50 µs (half the sample period) at the default budget;
StagePlant max ≤ 5× its median.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TARGETS = {"dmpc_max_us": 50.0, "plant_max_over_median": 5.0}
STEP_S = 1e-4
FAR_M, FAR_RAD = 1e-3, 1e-2
UNITS = np.array([FAR_M, FAR_M, FAR_RAD, FAR_RAD, FAR_RAD, FAR_M])  # pose order x y α θx θy z
P_DOUBLE = ctypes.POINTER(ctypes.c_double)
P_UINT = ctypes.POINTER(ctypes.c_uint)
P_INT = ctypes.POINTER(ctypes.c_int)


def _stats(us: np.ndarray) -> dict[str, Any]:
    return {
        "n": int(us.size),
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(np.max(us)),
    }


def _timer(tmp: Path) -> ctypes.CDLL:
    so = tmp / "libdostep_timer.so"
    src = ROOT / "bench" / "c" / "dostep_timer.c"
    cmd = ["gcc", "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared", str(src), "-o", str(so)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    lib = ctypes.CDLL(str(so))
    lib.s6d_bench_dostep.restype = ctypes.c_long
    return lib


class _Native:
    """One instantiated, initialised native FMU (fmpy) and its variables by name."""

    def __init__(self, fmu: Path, unzipped: Path, starts: dict[str, Any]) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        md = read_model_description(str(fmu))
        self.vr = {v.name: v.valueReference for v in md.modelVariables}
        self.kind = {v.name: v.type for v in md.modelVariables}
        where = extract(str(fmu), unzipdir=str(unzipped))
        s = self.slave = FMU2Slave(
            guid=md.guid,
            unzipDirectory=where,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName="bench",
        )
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        for name, value in starts.items():
            setter = {"Real": s.setReal, "Integer": s.setInteger, "Boolean": s.setBoolean}[self.kind[name]]
            setter([self.vr[name]], [value])
        s.enterInitializationMode()
        s.exitInitializationMode()

    def fn(self, name: str) -> int:
        return ctypes.cast(getattr(self.slave.dll, name), ctypes.c_void_p).value

    def close(self) -> None:
        self.slave.terminate()
        self.slave.freeInstance()


def _run_once(lib: ctypes.CDLL, fmu: Path, tmp: Path, case: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    inst = _Native(fmu, tmp / f"{fmu.stem}_{case['name']}", case.get("starts", {}))
    try:
        in_vr = np.array([inst.vr[n] for n in case["inputs"]], dtype=np.uintc)
        int_vr = np.array([inst.vr[n] for n in case.get("ints", [])], dtype=np.uintc)
        rows = np.ascontiguousarray(case["rows"], dtype=float)
        n = rows.shape[0]
        ints = np.zeros((n, max(int_vr.size, 1)), dtype=np.intc)
        ns = np.zeros(n)
        rc = lib.s6d_bench_dostep(
            ctypes.c_void_p(inst.slave.component),
            ctypes.c_void_p(inst.fn("fmi2SetReal")),
            ctypes.c_void_p(inst.fn("fmi2DoStep")),
            ctypes.c_void_p(inst.fn("fmi2GetInteger")),
            in_vr.ctypes.data_as(P_UINT),
            ctypes.c_size_t(in_vr.size),
            rows.ctypes.data_as(P_DOUBLE),
            int_vr.ctypes.data_as(P_UINT),
            ctypes.c_size_t(int_vr.size),
            ints.ctypes.data_as(P_INT),
            ctypes.c_long(n),
            ctypes.c_double(0.0),
            ctypes.c_double(STEP_S),
            ns.ctypes.data_as(P_DOUBLE),
        )
        if rc != 0:
            raise RuntimeError(f"{fmu.stem} {case['name']}: an FMI call failed at step {rc - 1}")
        return ns / 1e3, ints[:, : int_vr.size]
    finally:
        inst.close()


# ------------------------------------------------------------------------ the cases
_REFS = ["x_ref", "y_ref", "alpha_ref", "theta_x_ref", "theta_y_ref", "z_ref"]
_MEAS = ["x_meas", "y_meas", "alpha_meas", "theta_x_meas", "theta_y_meas", "z_meas"]
_VOLTS = [f"V_{i}" for i in range(1, 7)]


def _dmpc_cases(n: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    ints = ["solver_status", "qp_iterations"]
    io = _REFS + _MEAS
    far = rng.choice([-1.0, 1.0], size=(n, 6)) * UNITS
    meas = rng.uniform(-1.0, 1.0, size=(n, 6)) * UNITS * 1e-3
    saturated = np.hstack([np.tile(UNITS, (n, 1)), np.zeros((n, 6))])
    t = np.arange(n) * STEP_S
    circle = np.zeros((n, 6))
    circle[:, 0], circle[:, 1] = 2e-6 * np.cos(2 * np.pi * 200 * t), 2e-6 * np.sin(2 * np.pi * 200 * t)
    lagged = np.roll(circle, 20, axis=0)
    return [
        {"name": "far_outside", "inputs": io, "rows": np.hstack([far, meas]), "ints": ints},
        {"name": "saturated", "inputs": io, "rows": saturated, "ints": ints},
        {"name": "tracking", "inputs": io, "rows": np.hstack([circle, lagged]), "ints": ints},
    ]


def _plant_cases(n: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    from stage6dof.plant_model.parameters import load_parameters

    act = load_parameters().actuator
    volts = rng.uniform(act.V_min, act.V_max, size=(n, 6))
    return [{"name": "random_volts", "inputs": _VOLTS, "rows": volts}]


def _pid_cases(n: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    rows = np.hstack([rng.uniform(-1, 1, size=(n, 6)) * UNITS * 1e-2, rng.uniform(-1, 1, size=(n, 6)) * UNITS * 1e-2])
    return [{"name": "random", "inputs": _REFS + _MEAS, "rows": rows}]


def _trajectory_cases(n: int, rng: np.random.Generator) -> list[dict[str, Any]]:
    return [{"name": "E5", "inputs": [], "rows": np.zeros((n, 0)), "starts": {"scenario": 5}}]


CASES = {"DMPC": _dmpc_cases, "StagePlant": _plant_cases, "PID": _pid_cases, "Trajectory": _trajectory_cases}


def _status_summary(ints: np.ndarray) -> dict[str, Any]:
    status, iters = ints[:, 0], ints[:, 1]
    return {
        "status_counts": {str(k): int((status == k).sum()) for k in range(4)},
        "iterations_max": int(iters.max()),
        "iterations_median": float(np.median(iters)),
    }


def _case(lib: ctypes.CDLL, fmu: Path, tmp: Path, case: dict[str, Any], repeats: int) -> dict[str, Any]:
    runs = [_run_once(lib, fmu, tmp, case) for _ in range(repeats)]
    times = np.vstack([r[0] for r in runs])
    out: dict[str, Any] = {"raw": _stats(times[0]), "least": _stats(times.min(axis=0))}
    ints = runs[0][1]
    if ints.shape[1] == 2:
        out.update(_status_summary(ints))
        if any(not np.array_equal(r[1], ints) for r in runs[1:]):
            raise RuntimeError(f"{fmu.stem} {case['name']}: the repeated runs disagree on status/iterations")
    return out


def run(quick: bool = False, fmu_dir: Path | None = None) -> dict[str, Any]:
    """Every case of :data:`CASES` on the built native FMUs (see the module docstring)."""
    from stage6dof.plant_model.parameters import load_parameters

    n, repeats = (4000, 3) if quick else (20000, 5)
    folder = fmu_dir or ROOT / "build" / "fmus" / "native"
    out: dict[str, Any] = {"steps": n, "repeats": repeats, "step_s": STEP_S, "fmus": {}}
    out["qp_max_iter_default"] = int(load_parameters().value("qp_max_iter"))
    tmp = Path(tempfile.mkdtemp(prefix="bench_worst_"))
    try:
        lib = _timer(tmp)
        for name, make in CASES.items():
            fmu = folder / f"{name}.fmu"
            if not fmu.exists():
                raise FileNotFoundError(f"{fmu} is missing: run `make fmus` first")
            cases = make(n, np.random.default_rng(21))
            out["fmus"][name] = {c["name"]: _case(lib, fmu, tmp, c, repeats) for c in cases}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out["targets"] = _targets(out["fmus"])
    return out


def _targets(fmus: dict[str, Any]) -> dict[str, Any]:
    dmpc_max = max(c["least"]["max_us"] for c in fmus["DMPC"].values())
    plant = fmus["StagePlant"]["random_volts"]["least"]
    ratio = plant["max_us"] / plant["median_us"]
    return {
        "dmpc_max_us": dmpc_max,
        "dmpc_ok": dmpc_max <= TARGETS["dmpc_max_us"],
        "plant_max_over_median": ratio,
        "plant_ok": ratio <= TARGETS["plant_max_over_median"],
    }


def rows(res: dict[str, Any]) -> list[dict[str, Any]]:
    """One table row per FMU, case and timing (raw run, least of the runs)."""
    out = []
    for fmu, cases in res["fmus"].items():
        for name, c in cases.items():
            note = ""
            if "status_counts" in c:
                sc = c["status_counts"]
                note = f"status 0/1/2/3: {sc['0']}/{sc['1']}/{sc['2']}/{sc['3']}, iterations max {c['iterations_max']}"
            for which in ("least", "raw"):
                s = c[which]
                out.append({"fmu": fmu, "case": name, "timing": which, **s, "note": note if which == "least" else ""})
    return out


def summary_lines(res: dict[str, Any]) -> list[str]:
    lines = [
        f"per-doStep CPU time, native FMUs ({res['steps']} steps x {res['repeats']} runs, "
        f"qp_max_iter {res['qp_max_iter_default']}):",
        f"  {'FMU':<11}{'case':<14}{'timing':<7}{'median':>9}{'p99':>9}{'max':>9}  (µs)",
    ]
    for r in rows(res):
        lines.append(
            f"  {r['fmu']:<11}{r['case']:<14}{r['timing']:<7}{r['median_us']:9.2f}{r['p99_us']:9.2f}"
            f"{r['max_us']:9.2f}  {r['note']}"
        )
    t = res["targets"]
    lines.append(
        f"  targets: DMPC max {t['dmpc_max_us']:.1f} µs (≤ {TARGETS['dmpc_max_us']:.0f}: "
        f"{'met' if t['dmpc_ok'] else 'MISSED'}), StagePlant max/median {t['plant_max_over_median']:.2f} "
        f"(≤ {TARGETS['plant_max_over_median']:.0f}: {'met' if t['plant_ok'] else 'MISSED'})"
    )
    return lines


if __name__ == "__main__":
    print("\n".join(summary_lines(run(quick="--quick" in sys.argv))))
