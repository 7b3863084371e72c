"""Benchmark (README "Benchmarks", section 5): one doStep with its set/get, per FMU, per host, per binary.

For each of StagePlant, DMPC, PID and Trajectory: ``fmi2SetReal`` of the real inputs,
``fmi2DoStep``, ``fmi2GetReal`` of the real outputs, ``steps`` times, with

- hosts: fmpy (``FMU2Slave.setReal/doStep/getReal``, list-based) and the C host
  tests/c_host/fmi_host.c (``-q -t``);
- binaries: ours (build/fmus, fmus/c/pyfmi2.c) and pythonfmu 0.7.0's own
  (``python -m stage6dof.fmus.build --pythonfmu-binary --out <tmp>``);
- for reference, the adapter slave class called directly from Python (no FMI).

The inputs are a recorded E5 closed loop (DMPC, preview 0, seed 0): the plant gets the
DMPC's voltages, the controllers the reference and the measured pose of that run, so
each FMU does the work it does in the loop. Every measurement runs in its own process
(pythonfmu's binary may abort at exit; the exit codes are recorded), ours and
pythonfmu's interleaved, ``repeats`` times. fmpy and direct: per-step times (median /
p99 / max) and the mean; the C host reports only the loop's total (mean per step).

``run() -> dict``; ``python -m bench.bench_fmus`` prints it. Never a timed assertion.
"""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from stage6dof.plant_model.conventions import FMU_NAMES, POSE_MEAS, POSE_REF, VOLTAGES

ROOT = Path(__file__).resolve().parents[1]
HOST_SRC = ROOT / "tests" / "c_host" / "fmi_host.c"
OUR_FMUS = ROOT / "build" / "fmus"
NAMES = FMU_NAMES
INPUTS = {
    "StagePlant": list(VOLTAGES),
    "DMPC": [*POSE_REF, *POSE_MEAS],
    "PID": [*POSE_REF, *POSE_MEAS],
    "Trajectory": [],
}
PARAMS: dict[str, list[tuple[str, str, Any]]] = {  # (kind, name, value)
    "StagePlant": [("integer", "seed", 0)],
    "DMPC": [("integer", "preview_samples", 0)],
    "PID": [],
    "Trajectory": [("integer", "scenario", 5)],
}


def _stats(t_us: np.ndarray) -> dict[str, float]:
    return {
        "n": int(t_us.size),
        "mean_us": float(np.mean(t_us)),
        "median_us": float(np.median(t_us)),
        "p99_us": float(np.percentile(t_us, 99)),
        "max_us": float(np.max(t_us)),
    }


# --------------------------------------------------------------------------------------
# preparation


def _recorded_inputs(steps: int) -> dict[str, np.ndarray]:
    """(steps, n_inputs) per FMU, from the direct E5 loop (DMPC, preview 0, seed 0)."""
    from stage6dof.controller.catalogue import scenario_reference
    from stage6dof.controller.closed_loop import simulate
    from stage6dof.controller.dmpc import DMPC
    from stage6dof.controller.settings import DMPCSettings
    from stage6dof.plant_model.parameters import load_parameters
    from stage6dof.plant_model.plant import StagePlant

    p = load_parameters()
    ref = scenario_reference("e5", p)
    res = simulate(
        StagePlant(p, seed=0),
        DMPC(p, DMPCSettings.from_parameters(p)),
        ref,
        steps * p.value("sample_time"),
        p.value("sample_time"),
        seed=0,
    )
    ctrl_in = np.hstack([res.reference, res.pose_measured])
    return {"StagePlant": res.volts, "DMPC": ctrl_in, "PID": ctrl_in, "Trajectory": np.zeros((steps, 0))}


def _variables(fmu: Path) -> dict[str, tuple[int, str, str]]:
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    return {v.name: (v.valueReference, v.causality, v.type) for v in md.modelVariables}


def _prepare(tmp: Path, steps: int) -> dict[str, Any]:
    """Unpack ours, build + unpack pythonfmu's, compile the C host, write inputs and plans."""
    from stage6dof.fmus.binary import C_DIR

    for name in NAMES:
        if not (OUR_FMUS / f"{name}.fmu").exists():
            raise RuntimeError(f"{OUR_FMUS / name}.fmu missing: run `make fmus` first")
    orig_dir = tmp / "orig_fmus"
    proc = subprocess.run(
        [sys.executable, "-m", "stage6dof.fmus.build", "--pythonfmu-binary", "--out", str(orig_dir)],
        capture_output=True,
        text=True,
        check=False,
        cwd=ROOT,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"building the pythonfmu-binary FMUs failed:\n{proc.stderr[-4000:]}")
    exe = tmp / "fmi_host"
    proc = subprocess.run(
        ["gcc", "-O2", "-Wall", "-Wextra", f"-I{C_DIR}", str(HOST_SRC), "-o", str(exe), "-ldl"],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the C host failed:\n{proc.stderr}")
    inputs = _recorded_inputs(steps)
    specs: dict[str, dict[str, Any]] = {"ours": {}, "orig": {}}
    for binary, src in (("ours", OUR_FMUS), ("orig", orig_dir)):
        for name in NAMES:
            fmu = src / f"{name}.fmu"
            d = tmp / binary / name
            with zipfile.ZipFile(fmu) as z:
                z.extractall(d)
            var = _variables(fmu)
            in_vr = [var[v][0] for v in INPUTS[name]]
            out_vr = [vr for vr, caus, typ in var.values() if caus == "output" and typ == "Real"]
            params = [(kind, var[pname][0], value) for kind, pname, value in PARAMS[name]]
            npy = tmp / f"{name}_inputs.npy"
            np.save(npy, inputs[name])
            plan = tmp / f"{binary}_{name}.plan"
            lines = [f"fmu {d} {name}", "time 0 0.0001", f"nsteps {steps}"]
            lines += [f"{kind} {vr} {value}" for kind, vr, value in params]
            lines += ["inputs " + " ".join(map(str, in_vr)), "outputs " + " ".join(map(str, out_vr)), "steps"]
            if in_vr:
                lines += [" ".join(repr(float(x)) for x in row) for row in inputs[name]]
            else:
                lines.append("-")
            plan.write_text("\n".join(lines) + "\n")
            specs[binary][name] = {
                "dir": str(d),
                "in_vr": in_vr,
                "out_vr": out_vr,
                "params": params,
                "inputs": str(npy),
                "plan": str(plan),
            }
    return {"exe": exe, "specs": specs}


# --------------------------------------------------------------------------------------
# workers


def _set_params(setter: dict, params: list) -> None:
    for kind, vr, value in params:
        setter[kind]([vr], [value])


def _fmpy_worker(spec_file: str, direct: bool) -> None:
    """Child process: every FMU of the spec file in fmpy (and directly); prints JSON."""
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    specs = json.loads(Path(spec_file).read_text())
    clock = time.perf_counter_ns
    out: dict[str, Any] = {}
    for name, s in specs.items():
        u = np.load(s["inputs"])
        rows = [list(map(float, r)) for r in u]
        in_vr, out_vr = s["in_vr"], s["out_vr"]
        md = read_model_description(str(Path(s["dir"]) / "modelDescription.xml"))
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=s["dir"], modelIdentifier=name, instanceName=name)
        fmu.instantiate()
        _set_params({"integer": fmu.setInteger, "real": fmu.setReal, "boolean": fmu.setBoolean}, s["params"])
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        set_real, do_step, get_real = fmu.setReal, fmu.doStep, fmu.getReal
        t = np.empty(len(rows))
        h = 1e-4
        for k, row in enumerate(rows):
            t0 = clock()
            if in_vr:
                set_real(in_vr, row)
            do_step(k * h, h)
            get_real(out_vr)
            t[k] = clock() - t0
        fmu.terminate()
        fmu.freeInstance()
        out[name] = {"fmpy": _stats(t * 1e-3)}
        if direct:
            out[name]["direct"] = _stats(_direct_slave(name, s, rows) * 1e-3)
    print("RESULT " + json.dumps(out), flush=True)


def _direct_slave(name: str, s: dict, rows: list[list[float]]) -> np.ndarray:
    """The adapter slave class from the FMU's resources, called directly (ns per step)."""
    import importlib

    resources = Path(s["dir"]) / "resources"
    sys.path.insert(0, str(resources))
    module = importlib.import_module((resources / "slavemodule.txt").read_text().strip())
    slave = getattr(module, name)(instance_name="direct", resources=str(resources))
    _set_params({"integer": slave.set_integer, "real": slave.set_real, "boolean": slave.set_boolean}, s["params"])
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    in_vr, out_vr = s["in_vr"], s["out_vr"]
    clock = time.perf_counter_ns
    t = np.empty(len(rows))
    h = 1e-4
    for k, row in enumerate(rows):
        t0 = clock()
        if in_vr:
            slave.set_real(in_vr, row)
        slave.do_step(k * h, h)
        slave.get_real(out_vr)
        t[k] = clock() - t0
    return t


def _run_fmpy(specs: dict, tmp: Path, binary: str, direct: bool) -> tuple[dict, int]:
    spec_file = tmp / f"{binary}_specs.json"
    spec_file.write_text(json.dumps(specs))
    args = [sys.executable, "-m", "bench.bench_fmus", "--fmpy-worker", str(spec_file)]
    args += ["--direct"] if direct else []
    proc = subprocess.run(args, capture_output=True, text=True, check=False, cwd=ROOT)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:]), proc.returncode
    raise RuntimeError(f"fmpy worker ({binary}) gave no result (exit {proc.returncode}):\n{proc.stderr[-3000:]}")


def _run_c_host(exe: Path, plan: str) -> tuple[float, int]:
    from stage6dof.fmus.binary import host_env

    env = dict(os.environ)
    env.update(host_env())
    proc = subprocess.run([str(exe), "-q", "-t", plan], capture_output=True, text=True, env=env, check=False)
    m = re.search(r"us_per_step=([0-9.]+)", proc.stderr)
    if m is None:
        raise RuntimeError(f"C host gave no timing for {plan} (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    return float(m.group(1)), proc.returncode


# --------------------------------------------------------------------------------------


def run(steps: int = 5000, repeats: int = 2) -> dict:
    """µs per (set, doStep, get) for every FMU × host × binary, side by side (module docstring)."""
    with tempfile.TemporaryDirectory(prefix="bench_fmus_") as tmpdir:
        tmp = Path(tmpdir)
        prep = _prepare(tmp, steps)
        fmpy_runs: dict[str, list[dict]] = {"ours": [], "orig": []}
        fmpy_exit: dict[str, list[int]] = {"ours": [], "orig": []}
        host_runs: dict[str, dict[str, list[tuple[float, int]]]] = {b: {n: [] for n in NAMES} for b in ("ours", "orig")}
        for rep in range(repeats):
            for binary in ("ours", "orig"):
                res, rc = _run_fmpy(prep["specs"][binary], tmp, binary, direct=binary == "ours" and rep == 0)
                fmpy_runs[binary].append(res)
                fmpy_exit[binary].append(rc)
                for name in NAMES:
                    host_runs[binary][name].append(_run_c_host(prep["exe"], prep["specs"][binary][name]["plan"]))
    table: dict[str, Any] = {}
    for name in NAMES:
        row: dict[str, Any] = {}
        for binary in ("ours", "orig"):
            runs = [r[name]["fmpy"] for r in fmpy_runs[binary]]
            best = min(runs, key=lambda r: r["median_us"])  # the quieter repeat, reported whole
            row[f"fmpy_{binary}"] = {
                **best,
                "mean_runs_us": [r["mean_us"] for r in runs],
                "exit_codes": fmpy_exit[binary],
            }
            h = host_runs[binary][name]
            row[f"c_host_{binary}"] = {
                "mean_us": statistics.median(x for x, _ in h),
                "runs_us": [x for x, _ in h],
                "exit_codes": [rc for _, rc in h],
            }
        row["direct"] = fmpy_runs["ours"][0][name]["direct"]
        table[name] = row
    return {"steps": steps, "repeats": repeats, "fmus": table}


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "--fmpy-worker":
        _fmpy_worker(sys.argv[2], "--direct" in sys.argv[3:])
    else:
        print(json.dumps(run(), indent=1))
