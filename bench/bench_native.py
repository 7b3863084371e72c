"""Benchmark: the native (C) FMUs — the closed loop in the C host and through our master, beside
the Python FMUs; the DMPC's OSQP path in C; sweep throughput of either kind.

``run(quick) -> dict``; ``python -m bench.bench_native [--quick]`` prints the table. Never
a timed assertion; every ratio is formed from figures of this one run.

1. Three loops, interleaved ``repeats`` times, each 1 s of E5 (10 000 steps) with the
   DMPC at L = 10, every realism effect on, recording as a user's run does:

   - ``c_host``: the native FMUs in tests/c_host/fmi_host.c (tests/native_host.py: the
     master's Gauss-Seidel loop, start values copied), every output of every FMU written
     each step to a file (float64 rows through a 1 MiB stdio buffer); the host's own
     timing of its stepping loop (``-t``);
   - ``master_native`` / ``master_native_py`` / ``master_python``: ``harness.run.run_scenario``
     (what ``stage6dof run e5 --preview 10 --duration 1 [--fmu-kind native] [--loop …]``
     runs) without the plots: every output to timeseries.csv, the streaming scorer and
     the plots' thinned copy; the native FMUs through the master's C loop
     (harness/c/s6d_cosim.c) and its Python loop (harness/stepping.py), the Python FMUs
     with ``--loop auto``; µs per step = the master's stepping loop (``wall_s``) / steps.

   Targets: the C host ≥ 50× real time (≤ 2 µs per step, OSQP steps included), our
   master on the native FMUs ≥ 10× (≤ 10 µs per step). Where the master's time goes
   (native FMUs): the same master recording in memory and recording nothing, each loop
   (CPU: ``RunResult.loop_cpu_s``, the stepping thread), the FMUs' own share (the C
   host without recording), and the cost of one FMI call through
   :class:`harness.fmu_instance.FmuInstance`'s ctypes hot path.
2. The DMPC's own C (controller/c/s6d_dmpc.c and OSQP's generated C, generated as the
   native FMU generates it, built with the FMU's flags) replaying the inputs of two
   saturating closed-loop runs of the Python DMPC (1 s each, L = 10: E5 at 1.6× the
   circle radius, a 5 µm X step), every step timed in C (tests/c_dmpc_replay.c):
   median / p99 / max of the OSQP steps and of the fast-path steps. Targets: OSQP
   median ≤ 30 µs, p99 ≤ 100 µs.
3. Sweep throughput: a sweep of 1 s E5 runs (DMPC, L = 10, one noise seed per run) on 2
   local workers, native and Python FMUs, runs per minute from a cold start. The full
   bench runs 1 000 runs of each kind; ``--quick`` runs fewer and gives the rate per
   minute extrapolated from them (the output says so).
"""

from __future__ import annotations

import ctypes
import json
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

TARGETS = {"c_host_us": 2.0, "master_us": 10.0, "osqp_median_us": 30.0, "osqp_p99_us": 100.0}
SWEEP_RUNS = 1000
QUICK_SWEEP_RUNS = {"native": 24, "python": 12}
P_DOUBLE = ctypes.POINTER(ctypes.c_double)


def _stats(us: np.ndarray) -> dict[str, Any]:
    us = np.asarray(us, dtype=float)
    if us.size == 0:
        return {"n": 0, "median_us": None, "p99_us": None, "max_us": None}
    return {
        "n": int(us.size),
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(np.max(us)),
    }


# --------------------------------------------------------------------------------------
# 1. the loops


def _host_once(work: dict, record: bool) -> tuple[float, float]:
    """(wall, CPU) µs per step of the host's stepping loop (its ``-t`` line)."""
    from tests import native_host as nh

    rec = work["tmp"] / "record.f64" if record else None
    proc = nh.run_host(work["exe"], work["plans"], "-q", "-t", record=rec)
    if proc.returncode != 0:
        raise RuntimeError(f"the C host failed:\n{proc.stderr[-3000:]}")
    if record and nh.read_record(rec, work["columns"]).shape[0] != work["steps"] + 1:
        raise RuntimeError("the C host's record misses rows")
    m = re.search(r" us_per_step=([0-9.eE+-]+) cpu_us_per_step=([0-9.eE+-]+)", proc.stderr)
    return float(m.group(1)), float(m.group(2))


def _user_run(kind: str, duration_s: float, preview: int, out: Path, loop: str = "auto") -> tuple[float, None]:
    from stage6dof.harness.run import run_scenario
    from stage6dof.harness.scenarios import RunSpec

    spec = RunSpec("e5", "dmpc", preview=preview, duration_s=duration_s, fmu_kind=kind)
    m = run_scenario(spec, out, plots=False, loop=loop)
    if m["status"] != "ok":
        raise RuntimeError(f"{kind} run failed: {m['error']}")
    if loop != "auto" and m["loop"] != loop:
        raise RuntimeError(f"{kind} run: the {m['loop']} loop ran, not the {loop} loop")
    return m["wall_s"] / m["steps"] * 1e6, None


def _master_once(system: Any, record_nothing: bool, loop: str) -> tuple[float, float]:
    """(wall, CPU of the stepping thread) µs per step of our master's ``loop`` (RunResult.loop_cpu_s)."""
    from stage6dof.harness.master import Master

    kw: dict[str, Any] = {"record": [], "keep_rows": False} if record_nothing else {}
    res = Master(system, loop=loop, **kw).run()
    if res.status != "ok" or res.loop != loop:
        raise RuntimeError(f"master run ({res.loop} loop) failed: {res.error}")
    return res.wall_s / res.steps * 1e6, res.loop_cpu_s / res.steps * 1e6


def fmi_call_ns(calls: int = 100_000) -> float:
    """CPU ns (this thread) per fmi2GetReal of one value through FmuInstance's ctypes hot path, native
    plant: the least of five rounds."""
    from fmpy import read_model_description

    from stage6dof.harness.fmu_instance import FmuInstance
    from stage6dof.plant_model.conventions import fmu_dir

    fmu = fmu_dir("native") / "StagePlant.fmu"
    md = read_model_description(str(fmu), validate=False)
    inst = FmuInstance("plant", fmu, md)
    try:
        inst.setup(0.0, 1.0)
        inst.enter_initialization()
        inst.exit_initialization()
        vr, buf = FmuInstance.arrays([next(v.valueReference for v in md.modelVariables if v.name == "x")])
        get = inst.get_real
        best = float("inf")
        for _ in range(5):  # the least of five: the call's cost, not the machine's other work
            t0 = time.thread_time()
            for _ in range(calls // 5):
                get(vr, buf)
            best = min(best, (time.thread_time() - t0) / (calls // 5) * 1e9)
        return best
    finally:
        inst.close()


def _host_work(tmp: Path, n: int, preview: int) -> dict:
    from stage6dof.plant_model.conventions import fmu_dir
    from stage6dof.plant_model.parameters import load_parameters
    from tests import native_host as nh

    fmus = nh.unpack_loop(fmu_dir("native"), tmp / "fmus")
    h = load_parameters().value("sample_time")
    return {
        "tmp": tmp,
        "exe": nh.compile_host(tmp),
        "plans": nh.write_loop_plans(fmus, tmp, n, h, preview=preview, seed=0),
        "columns": nh.record_columns(fmus),
        "steps": n,
    }


def loops(duration_s: float = 1.0, preview: int = 10, repeats: int = 3) -> dict[str, Any]:
    """The three loops and the master's breakdown, ``repeats`` interleaved rounds (medians)."""
    from stage6dof.harness.scenarios import RunSpec, build_system

    n = int(round(duration_s / 1e-4))
    native = build_system(RunSpec("e5", "dmpc", preview=preview, duration_s=duration_s, fmu_kind="native"))
    tmp = Path(tempfile.mkdtemp(prefix="bench_native_"))
    runs = {
        "c_host": lambda r: _host_once(work, True),
        "c_host_no_record": lambda r: _host_once(work, False),
        "master_native": lambda r: _user_run("native", duration_s, preview, tmp / f"nat{r}", "c"),
        "master_native_py": lambda r: _user_run("native", duration_s, preview, tmp / f"natpy{r}", "python"),
        "master_python": lambda r: _user_run("python", duration_s, preview, tmp / f"py{r}"),
        "memory": lambda r: _master_once(native, False, "c"),
        "memory_py": lambda r: _master_once(native, False, "python"),
        "nothing": lambda r: _master_once(native, True, "c"),
        "nothing_py": lambda r: _master_once(native, True, "python"),
    }
    wall: dict[str, list[float]] = {k: [] for k in runs}
    cpu: dict[str, list[float]] = {k: [] for k in runs}
    try:
        work = _host_work(tmp, n, preview)
        for rep in range(repeats):
            for key, fn in runs.items():
                w, c = fn(rep)
                wall[key].append(w)
                if c is not None:
                    cpu[key].append(c)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med = {k: statistics.median(v) for k, v in wall.items()}
    med_cpu = {k: statistics.median(v) for k, v in cpu.items() if v}
    call_ns = fmi_call_ns()
    return {
        "duration_s": duration_s,
        "steps": n,
        "preview": preview,
        "repeats": repeats,
        "runs_us": wall,
        "us_per_step": med,
        "cpu_runs_us": cpu,
        "cpu_us_per_step": med_cpu,  # the C host: its process; the master: its stepping thread
        "least_disturbed_us": {k: min(v) for k, v in wall.items()},  # the fastest round, beside the median
        "cpu_least_disturbed_us": {k: min(v) for k, v in cpu.items() if v},
        "realtime_factor": {k: 100.0 / v for k, v in med.items()},  # h = 100 µs
        "breakdown_native_master": {  # CPU µs per step: less sensitive to a loaded machine than wall time
            "fmus_own_us": med_cpu["c_host_no_record"],
            "master_loop_c_us": med_cpu["nothing"] - med_cpu["c_host_no_record"],
            "master_loop_python_us": med_cpu["nothing_py"] - med_cpu["c_host_no_record"],
            "recording_in_memory_us": med_cpu["memory"] - med_cpu["nothing"],
            "recording_in_memory_py_us": med_cpu["memory_py"] - med_cpu["nothing_py"],
            "recording_user_run_wall_us": med["master_native"] - med["nothing"],
            "fmi_call_ns": call_ns,
            "fmi_calls_per_step": 9,  # 3 × (SetReal, DoStep, GetReal); a recorded row adds 2 discrete fetches
            "fmi_calls_us": 9 * call_ns * 1e-3,
        },
        "targets": {
            "c_host_ok": med["c_host"] <= TARGETS["c_host_us"],
            "master_ok": med["master_native"] <= TARGETS["master_us"],
        },
    }


# --------------------------------------------------------------------------------------
# 2. the DMPC's OSQP path in C


class _Config(ctypes.Structure):
    _fields_ = [
        ("r_w", ctypes.c_double),
        ("u_min", ctypes.c_double * 6),
        ("u_max", ctypes.c_double * 6),
        ("du_max", ctypes.c_double * 6),
        ("preview_samples", ctypes.c_int),
        ("force_qp", ctypes.c_int),
        ("max_iter", ctypes.c_int),
        ("reference_feedforward", ctypes.c_int),
        ("learning_period", ctypes.c_int),
        ("learning_gain", ctypes.c_double),
        ("learning_q_halfwidth", ctypes.c_int),
    ]  # s6d_dmpc_config (controller/c/s6d_dmpc.h), field for field


def _build_dmpc(out: Path) -> ctypes.CDLL:
    """The native FMU's DMPC (its generation settings) and the replay helper, as one .so."""
    from stage6dof.controller.codegen import OSQP_WARNING_FLAGS, write_dmpc_sources
    from stage6dof.fmus.native import CFLAGS, Inputs, dmpc_generation
    from stage6dof.plant_model.parameters import DEFAULT_PARAMETER_FILE, load_parameters

    design, settings = dmpc_generation(Inputs(Path(DEFAULT_PARAMETER_FILE), load_parameters()))
    src = write_dmpc_sources(out / "gen", design, settings)
    objs = out / "obj"
    objs.mkdir()
    inc = [f"-I{p}" for p in src.osqp_include_dirs]
    cmd = ["gcc", *CFLAGS, *OSQP_WARNING_FLAGS, "-fPIC", "-fvisibility=hidden", *inc, "-c", *map(str, src.osqp_sources)]
    subprocess.run(cmd, cwd=objs, check=True, capture_output=True, text=True)
    isystem = [a for p in src.osqp_include_dirs for a in ("-isystem", str(p))]
    so = out / "libdmpc_replay.so"
    cmd = ["gcc", *CFLAGS, "-fPIC", "-shared", *(f"-I{p}" for p in src.include_dirs), *isystem]
    cmd += [*map(str, src.own_sources), str(ROOT / "tests" / "c_dmpc_replay.c"), *map(str, objs.glob("*.o"))]
    subprocess.run([*cmd, "-o", str(so), "-lm"], check=True, capture_output=True, text=True)
    lib = ctypes.CDLL(str(so))
    lib.s6d_dmpc_size.restype = ctypes.c_size_t
    return lib


def _recording(name: str, preview: int, duration_s: float) -> tuple[np.ndarray, np.ndarray]:
    """What the Python DMPC received (r(t_k + L Ts), measured pose) in a closed-loop run."""
    from stage6dof.controller.catalogue import scenario_reference
    from stage6dof.controller.closed_loop import simulate
    from stage6dof.controller.dmpc import DMPC
    from stage6dof.controller.references import Reference
    from stage6dof.controller.settings import DMPCSettings
    from stage6dof.plant_model.parameters import load_parameters
    from stage6dof.plant_model.plant import StagePlant

    p = load_parameters()
    if name == "E5x1.6":
        ref = scenario_reference(5, p.with_values(circle_radius=1.6 * p.value("circle_radius")))
    else:

        def step(t: np.ndarray) -> np.ndarray:
            out = np.zeros((t.size, 6))
            out[:, 0] = np.where(t >= 0.01, 5e-6, 0.0)
            return out

        ref = Reference("X step 5 µm", 1.0, None, (0,), step)
    st = DMPCSettings.from_parameters(p, preview_samples=preview)
    res = simulate(
        StagePlant(p, seed=0), DMPC(p, st), ref, duration_s, p.value("sample_time"), lead_samples=preview, seed=0
    )
    k = np.arange(res.t.size, dtype=np.int64)
    return ref.sample((k + preview) * p.value("sample_time")), res.pose_measured.copy()


def _replay(lib: ctypes.CDLL, refs: np.ndarray, meas: np.ndarray, preview: int) -> tuple[np.ndarray, np.ndarray]:
    cfg = _Config()
    lib.s6d_dmpc_default_config(ctypes.byref(cfg))
    cfg.preview_samples = preview
    mem = (ctypes.c_double * (lib.s6d_dmpc_size() // 8 + 1))()
    err = ctypes.create_string_buffer(512)
    if lib.s6d_dmpc_init(mem, ctypes.byref(cfg), err) != 0:
        raise RuntimeError(err.value.decode())
    n = refs.shape[0]
    refs, meas = np.ascontiguousarray(refs), np.ascontiguousarray(meas)
    V, status, ns = np.zeros((n, 6)), np.zeros((n, 3), dtype=np.int64), np.zeros(n)
    args = (refs.ctypes.data_as(P_DOUBLE), meas.ctypes.data_as(P_DOUBLE), ctypes.c_long(n))
    outs = (V.ctypes.data_as(P_DOUBLE), status.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)))
    if lib.s6d_dmpc_test_replay(mem, *args, *outs, ns.ctypes.data_as(P_DOUBLE), err) != 0:
        raise RuntimeError(err.value.decode())
    return status[:, 0], ns * 1e-3


def osqp_path(preview: int = 10, duration_s: float = 1.0) -> dict[str, Any]:
    """µs per s6d_dmpc_step by path, on two saturating recordings (see the module docstring)."""
    tmp = Path(tempfile.mkdtemp(prefix="bench_osqp_"))
    out: dict[str, Any] = {"preview": preview, "duration_s": duration_s, "cases": {}}
    try:
        lib = _build_dmpc(tmp)
        osqp_all, fast_all = [], []
        for name in ("E5x1.6", "Xstep5um"):
            refs, meas = _recording(name, preview, duration_s)
            status, us = _replay(lib, refs, meas, preview)
            osqp, fast = us[status > 0], us[status == 0]
            out["cases"][name] = {"osqp": _stats(osqp), "fast": _stats(fast), "osqp_share": float(np.mean(status > 0))}
            osqp_all.append(osqp)
            fast_all.append(fast)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    out["osqp"] = _stats(np.concatenate(osqp_all))
    out["fast"] = _stats(np.concatenate(fast_all))
    out["targets"] = {
        "median_ok": out["osqp"]["median_us"] <= TARGETS["osqp_median_us"],
        "p99_ok": out["osqp"]["p99_us"] <= TARGETS["osqp_p99_us"],
    }
    return out


# --------------------------------------------------------------------------------------
# 3. sweep throughput


def sweep(runs: dict[str, int], duration_s: float = 1.0, workers: int = 2) -> dict[str, Any]:
    """Runs per minute of the same kind of sweep with each FMU kind (cold start each)."""
    from stage6dof.harness.sweep.driver import run_sweep
    from stage6dof.harness.sweep.results import read_parquet
    from stage6dof.harness.sweep.spec import parse_sweep

    out: dict[str, Any] = {"duration_s": duration_s, "workers": workers, "target_runs": SWEEP_RUNS, "kinds": {}}
    with tempfile.TemporaryDirectory(prefix="bench-native-sweep-") as tmp:
        for kind, n in runs.items():
            doc = {
                "sweep": {
                    "name": f"bench-{kind}",
                    "scenario": "e5",
                    "duration_s": duration_s,
                    "window_start_s": duration_s / 2,  # E5's first period is 1 s: score the second half
                    "fmu_kind": kind,
                },
                "controllers": [{"type": "dmpc", "preview": 10}],
                "grid": {"seed": list(range(n))},
            }
            spec = parse_sweep(doc)
            t0 = time.perf_counter()
            summary = run_sweep(spec, Path(tmp) / kind, engine="local", workers=workers, progress=False, report=False)
            elapsed = time.perf_counter() - t0
            rows = read_parquet(summary.parquet)
            cosim = [r["sim_wall_s"] or 0.0 for r in rows]
            out["kinds"][kind] = {
                "runs": len(rows),
                "ok": sum(r["status"] == "ok" for r in rows),
                "elapsed_s": elapsed,
                "runs_per_min": 60.0 * len(rows) / elapsed,
                "extrapolated": len(rows) < SWEEP_RUNS,
                "minutes_for_target": SWEEP_RUNS / (60.0 * len(rows) / elapsed),
                "cosim_s_per_run": statistics.mean(cosim),
                "wall_s_per_run": statistics.mean(r["wall_s"] for r in rows),
            }
    k = out["kinds"]
    if "native" in k and "python" in k:
        out["native_over_python"] = k["native"]["runs_per_min"] / k["python"]["runs_per_min"]
    return out


# --------------------------------------------------------------------------------------


def run(quick: bool = False) -> dict[str, Any]:
    """Every part of the section; ``quick``: 2 rounds of the loops and a short sweep (extrapolated)."""
    return {
        "quick": quick,
        "loops": loops(repeats=2 if quick else 3),
        "osqp": osqp_path(),
        "sweep": sweep(QUICK_SWEEP_RUNS if quick else {"native": SWEEP_RUNS, "python": SWEEP_RUNS}),
    }


def rows(res: dict[str, Any]) -> list[dict[str, Any]]:
    """The section's rows for bench/__main__.py's table."""
    lp, us = res["loops"], res["loops"]["us_per_step"]
    rf = lp["realtime_factor"]
    labels = {
        "c_host": "native loop in the C host, every output to a file",
        "master_native": "native FMUs, our master's C loop (stage6dof run --fmu-kind native)",
        "master_native_py": "native FMUs, our master's Python loop (… --loop python)",
        "master_python": "Python FMUs, our master (stage6dof run, --loop auto)",
        "c_host_no_record": "  C host recording nothing (the FMUs' own share)",
        "memory": "  native FMUs, master's C loop, rows in memory",
        "memory_py": "  native FMUs, master's Python loop, rows in memory",
        "nothing": "  native FMUs, master's C loop, recording nothing",
        "nothing_py": "  native FMUs, master's Python loop, recording nothing",
    }
    out = []
    for key, label in labels.items():
        note = f"{rf[key]:.1f}x real time; runs {', '.join(f'{x:.2f}' for x in lp['runs_us'][key])}"
        if key in lp["cpu_us_per_step"]:
            note += f"; CPU {lp['cpu_us_per_step'][key]:.2f} µs/step"
        out.append({"what": label, "mean_us": us[key], "note": note})
    b = lp["breakdown_native_master"]
    out.append(
        {
            "what": "  one FMI call via FmuInstance (ctypes)",
            "mean_us": b["fmi_call_ns"] * 1e-3,
            "note": "CPU; 9 per step, 11 with a recorded row",
        }
    )
    for path in ("osqp", "fast"):
        s = res["osqp"][path]
        share = ", ".join(f"{c} {100 * v['osqp_share']:.0f} % OSQP" for c, v in res["osqp"]["cases"].items())
        out.append(
            {
                "what": f"DMPC in C (s6d_dmpc_step), {'OSQP' if path == 'osqp' else 'fast-path'} steps, L=10",
                **{k: s[k] for k in ("median_us", "p99_us", "max_us")},
                "note": f"{s['n']} steps; {share}",
            }
        )
    return out


def summary_lines(res: dict[str, Any]) -> list[str]:
    """The targets (MET / NOT MET), the master's breakdown and the sweep throughput."""
    lp, us, o = res["loops"], res["loops"]["us_per_step"], res["osqp"]["osqp"]
    b, c = lp["breakdown_native_master"], lp["cpu_us_per_step"]

    def met(ok: bool) -> str:
        return "MET" if ok else "NOT MET"

    lines = [
        f"target: native loop in the C host ≤ {TARGETS['c_host_us']:.0f} µs/step (≥ 50x real time): "
        f"{us['c_host']:.2f} µs → {met(lp['targets']['c_host_ok'])} (least disturbed run "
        f"{min(lp['runs_us']['c_host']):.2f} µs)",
        f"target: native FMUs through our master ≤ {TARGETS['master_us']:.0f} µs/step (≥ 10x real time): "
        f"C loop {us['master_native']:.1f} µs → {met(lp['targets']['master_ok'])}; Python loop "
        f"{us['master_native_py']:.1f} µs (× {us['master_native_py'] / us['master_native']:.1f}); "
        f"Python FMUs: {us['master_python']:.1f} µs",
        f"  master loop µs/step, native FMUs, Python vs C (wall; CPU of the stepping thread): user's run "
        f"{us['master_native_py']:.2f} vs {us['master_native']:.2f}; rows in memory {us['memory_py']:.2f} vs "
        f"{us['memory']:.2f} (CPU {c['memory_py']:.2f} vs {c['memory']:.2f}); recording nothing "
        f"{us['nothing_py']:.2f} vs {us['nothing']:.2f} (CPU {c['nothing_py']:.2f} vs {c['nothing']:.2f})",
        f"  where the master's time goes (native FMUs, CPU µs/step): the FMUs {b['fmus_own_us']:.1f}; the master's "
        f"loop in Python {b['master_loop_python_us']:.1f} (~{b['fmi_calls_us']:.1f} of it the 9 ctypes FMI calls "
        f"at {b['fmi_call_ns']:.0f} ns), in C {b['master_loop_c_us']:.1f}; recording a row in memory "
        f"{b['recording_in_memory_py_us']:.1f} (Python loop) / {b['recording_in_memory_us']:.1f} (C loop); a user's "
        f"run's recording (CSV, scorer, plot copy) adds {b['recording_user_run_wall_us']:.1f} µs wall (C loop)",
        f"target: DMPC's OSQP path in C median ≤ {TARGETS['osqp_median_us']:.0f} µs, p99 ≤ "
        f"{TARGETS['osqp_p99_us']:.0f} µs: {o['median_us']:.1f} / {o['p99_us']:.1f} µs → "
        f"{met(res['osqp']['targets']['median_ok'] and res['osqp']['targets']['p99_ok'])}",
    ]
    sw = res["sweep"]
    for kind, k in sw["kinds"].items():
        how = (
            f"measured on {k['runs']} runs, extrapolated per minute (--quick; {sw['target_runs']} runs would take "
            f"~{k['minutes_for_target']:.1f} min)"
            if k["extrapolated"]
            else f"{k['runs']} runs in {k['elapsed_s'] / 60:.1f} min"
        )
        lines.append(
            f"sweep of 1 s E5 runs on {sw['workers']} local workers, {kind} FMUs: {k['runs_per_min']:.0f} runs/min "
            f"({how}; {k['ok']} ok; co-simulation {k['cosim_s_per_run']:.2f} s, whole run {k['wall_s_per_run']:.2f} s)"
        )
    if "native_over_python" in sw:
        lines.append(f"  native / Python sweep throughput: × {sw['native_over_python']:.1f}")
    return lines


if __name__ == "__main__":
    result = run(quick="--quick" in sys.argv)
    print(json.dumps(result, indent=1))
    print("\n".join(summary_lines(result)))
