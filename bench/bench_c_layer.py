"""Benchmark: our FMI 2.0 C layer (fmus/c/pyfmi2.c) vs pythonfmu 0.7.0's own binary.

Loop per step: set 6 reals, doStep, get 6 reals; ``steps`` steps of ``step_s`` on the
pass-through FMU (tests/fixtures/passthrough_slave.py, numpy inside).  Hosts: fmpy's
``FMU2Slave`` methods and the C host tests/c_host/fmi_host.c, each measurement in its own
process (pythonfmu's binary may abort at process exit), repeated ``repeats`` times with
ours and the original interleaved; the median is reported.  The slave class called
directly from Python (no FMI) is timed in-process for reference.

``run() -> dict``; ``python bench/bench_c_layer.py`` prints a table.  A benchmark, never a
timed assertion.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SLAVE = ROOT / "tests" / "fixtures" / "passthrough_slave.py"
HOST_SRC = ROOT / "tests" / "c_host" / "fmi_host.c"
MODEL_ID = "PassThroughSlave"
U_VR = list(range(6))
Y_VR = list(range(6, 12))
U = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6]


def _fmpy_worker(unpacked: str, steps: int, step_s: float) -> None:
    """Child process: time the FMU2Slave loop, print {"us_per_step": ...} as JSON."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(Path(unpacked) / "modelDescription.xml"))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unpacked, modelIdentifier=MODEL_ID, instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    set_real, do_step, get_real = fmu.setReal, fmu.doStep, fmu.getReal
    for k in range(200):  # warm-up
        set_real(U_VR, U)
        do_step(k * step_s, step_s)
        get_real(Y_VR)
    t0 = time.perf_counter()
    for k in range(steps):
        set_real(U_VR, U)
        do_step(k * step_s, step_s)
        get_real(Y_VR)
    us = (time.perf_counter() - t0) / steps * 1e6
    fmu.terminate()
    fmu.freeInstance()
    print(json.dumps({"us_per_step": us}), flush=True)


def _direct(steps: int, step_s: float) -> float:
    """µs per step calling the slave class directly (set_real, do_step, get_real)."""
    spec = importlib.util.spec_from_file_location("_bench_passthrough_slave", SLAVE)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    slave = mod.PassThroughSlave(instance_name="direct")
    for k in range(200):
        slave.set_real(U_VR, U)
        slave.do_step(k * step_s, step_s)
        slave.get_real(Y_VR)
    t0 = time.perf_counter()
    for k in range(steps):
        slave.set_real(U_VR, U)
        slave.do_step(k * step_s, step_s)
        slave.get_real(Y_VR)
    return (time.perf_counter() - t0) / steps * 1e6


def _prepare(tmp: Path) -> dict[str, Path]:
    """Build the FMU (orig + ours), unpack both, compile the C host."""
    from stage6dof.fmus.binary import C_DIR, replace_binary

    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pythonfmu",
            "build",
            "-f",
            str(SLAVE),
            "-d",
            str(tmp),
            "--handle-state",
            "--serialize-state",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"pythonfmu build failed:\n{proc.stdout}\n{proc.stderr}")
    orig = tmp / f"{MODEL_ID}.fmu"
    ours = tmp / "ours.fmu"
    shutil.copy(orig, ours)
    replace_binary(ours, MODEL_ID)
    dirs = {}
    for name, fmu in (("orig", orig), ("ours", ours)):
        d = tmp / name
        with zipfile.ZipFile(fmu) as z:
            z.extractall(d)
        dirs[name] = d
    exe = tmp / "fmi_host"
    proc = subprocess.run(
        ["gcc", "-O2", "-Wall", "-Wextra", f"-I{C_DIR}", str(HOST_SRC), "-o", str(exe), "-ldl"],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the C host failed:\n{proc.stderr}")
    dirs["host"] = exe
    return dirs


def _c_host(exe: Path, unpacked: Path, plan: Path, steps: int, step_s: float) -> tuple[float, int]:
    from stage6dof.fmus.binary import host_env

    plan.write_text(
        f"fmu {unpacked} {MODEL_ID}\ntime 0 {step_s!r}\nnsteps {steps}\n"
        f"inputs {' '.join(map(str, U_VR))}\noutputs {' '.join(map(str, Y_VR))}\n"
        f"steps\n{' '.join(map(repr, U))}\n"
    )
    env = dict(os.environ)
    env.update(host_env())
    proc = subprocess.run([str(exe), "-q", "-t", str(plan)], capture_output=True, text=True, env=env, check=False)
    m = re.search(r"us_per_step=([0-9.]+)", proc.stderr)
    if m is None:
        raise RuntimeError(f"C host gave no timing (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    return float(m.group(1)), proc.returncode


def _fmpy(unpacked: Path, steps: int, step_s: float) -> tuple[float, int]:
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--fmpy-worker", str(unpacked), str(steps), repr(step_s)],
        capture_output=True,
        text=True,
        check=False,
    )
    for line in proc.stdout.splitlines():
        if line.startswith("{"):
            return float(json.loads(line)["us_per_step"]), proc.returncode
    raise RuntimeError(f"fmpy worker gave no timing (exit {proc.returncode}):\n{proc.stderr[-2000:]}")


def run(steps: int = 20000, step_s: float = 1.0e-4, repeats: int = 3) -> dict:
    """Measure µs per step for ours vs pythonfmu's binary in fmpy and in the C host.

    Returns ``{"steps", "step_s", "repeats", "direct_python_us", "results": {host: {binary:
    {"us_per_step", "runs_us", "exit_codes"}}}, "speedup": {host: orig/ours}}``.
    """
    with tempfile.TemporaryDirectory(prefix="bench_c_layer_") as tmpdir:
        tmp = Path(tmpdir)
        paths = _prepare(tmp)
        raw: dict[str, dict[str, list[tuple[float, int]]]] = {
            "fmpy": {"ours": [], "orig": []},
            "c_host": {"ours": [], "orig": []},
        }
        for _ in range(repeats):
            for binary in ("ours", "orig"):
                raw["fmpy"][binary].append(_fmpy(paths[binary], steps, step_s))
                raw["c_host"][binary].append(
                    _c_host(paths["host"], paths[binary], tmp / f"plan_{binary}.txt", steps, step_s)
                )
        direct = _direct(steps, step_s)
    results: dict[str, dict[str, dict]] = {}
    for host, per_bin in raw.items():
        results[host] = {}
        for binary, runs in per_bin.items():
            results[host][binary] = {
                "us_per_step": statistics.median(r[0] for r in runs),
                "runs_us": [r[0] for r in runs],
                "exit_codes": [r[1] for r in runs],
            }
    speedup = {h: results[h]["orig"]["us_per_step"] / results[h]["ours"]["us_per_step"] for h in results}
    return {
        "steps": steps,
        "step_s": step_s,
        "repeats": repeats,
        "direct_python_us": direct,
        "results": results,
        "speedup": speedup,
    }


def print_table(res: dict) -> None:
    print(f"pass-through FMU, set 6 reals + doStep + get 6 reals, {res['steps']} steps of {res['step_s']:g} s")
    print(f"{'host':<8} {'ours µs/step':>13} {'pythonfmu µs/step':>18} {'speed-up':>9}  exit codes (ours | orig)")
    for host, r in res["results"].items():
        print(
            f"{host:<8} {r['ours']['us_per_step']:>13.2f} {r['orig']['us_per_step']:>18.2f} "
            f"{res['speedup'][host]:>8.1f}x  {r['ours']['exit_codes']} | {r['orig']['exit_codes']}"
        )
    print(f"slave class called directly from Python (no FMI): {res['direct_python_us']:.2f} µs/step")


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--fmpy-worker":
        _fmpy_worker(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]))
    else:
        print_table(run())
