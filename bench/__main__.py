"""``python -m bench`` (``make bench``): every benchmark, one table, bench/results.json.

Sections (each figure µs per step unless noted; median, p99 and max per step, plus the
mean where a run's wall time is what counts):

1. DMPC decision, library (bench/bench_dmpc.py): fast-path and OSQP steps separately, on
   an E5 circle and on a step that drives leg voltages into their bounds, beside the same
   runs with OSQP forced at every step; preview 0 and 10.
2. StagePlant.step, library, every realism effect on (bench/bench_plant.py).
3. The closed loop Trajectory → DMPC → StagePlant through our master, 3 s of E5 at
   10 kHz, beside the FMI floor (three trivial FMUs, same interface) and the direct
   library loop (bench/bench_loop.py), with the targets of README "Benchmarks".
4. Memory: peak RSS of ``stage6dof run e5 --duration 60`` against ``--duration 1``
   (skipped with ``--quick``).
5. The FMU table: one set/doStep/get per FMU in fmpy and in the C host, our binary and
   pythonfmu's (bench/bench_fmus.py).
6. Recording (bench/bench_recorder.py): the path of ``stage6dof run e5 --controller dmpc
   --duration 3`` end to end (loop, closing the recorder, scoring), every output recorded
   to CSV / Arrow / Parquet / memory, beside the same master recording nothing; µs per
   recorded row per format, also for the recorder alone. Target: recording adds ≤ 10 %.
7. The native FMUs (bench/bench_native.py): 1 s of E5 at L = 10, recording as a user's
   run does, in the C host, through our master, and the Python FMUs through our master,
   with where the master's time goes; the DMPC's OSQP path in C; sweep throughput of
   either kind on 2 local workers (1 000 runs; ``--quick``: fewer, extrapolated).
   Targets: ≤ 2 µs / ≤ 10 µs per step, OSQP median ≤ 30 µs, p99 ≤ 100 µs.
8. Worst case (bench/bench_worst_case.py, docs/worst-case.md §4): CPU time of every
   fmi2DoStep of each native FMU, forced worst cases included (DMPC references far
   outside the stroke, every constraint active), with the DMPC's status counts and
   iterations. Targets: DMPC max ≤ 50 µs at the default budget, StagePlant max ≤ 5×
   its median.

9. The user's command as a whole (bench/bench_command.py): ``stage6dof run e5 --duration 3``
   from start to exit, with the plots and with ``--no-plots``, beside its stepping loop and
   the C host's start-to-end run of the same native FMUs (fmusim-like). Targets: ≤ 1.0 s,
   ≤ 0.4 s (seconds, not µs per step).

``--only NAME[,NAME]`` runs some sections (dmpc, plant, loop, fmus, recorder, native,
worst_case, command, memory).

Every ratio is formed from figures measured in this one run (the machine is shared and
noisy). Never a timed assertion: the exit code is 0 whether or not a target is met.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from importlib import metadata
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results.json"
PACKAGES = ("numpy", "scipy", "osqp", "fmpy", "pythonfmu")


# --------------------------------------------------------------------------------------
# machine and provenance


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _git(*args: str) -> str | None:
    try:
        proc = subprocess.run(["git", *args], capture_output=True, text=True, cwd=ROOT, check=False, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def machine() -> dict[str, Any]:
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    return {
        "cpu_model": _cpu_model(),
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "versions": versions,
        "date": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "git_commit": _git("rev-parse", "HEAD"),
        "git_dirty": bool(dirty) if dirty is not None else None,
        "loadavg_start": list(os.getloadavg()),
    }


# --------------------------------------------------------------------------------------
# section 4: memory


def _stage6dof() -> list[str]:
    exe = Path(sys.executable).parent / "stage6dof"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "stage6dof.harness"]


_RSS_WRAPPER = (
    "import resource, subprocess, sys, time\n"
    "t = time.perf_counter()\n"
    "rc = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL).returncode\n"
    "print('RSS', resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, rc, time.perf_counter() - t)\n"
)


def peak_rss(duration_s: float) -> dict[str, Any]:
    """Peak RSS (MiB) of ``stage6dof run e5 --duration D --quiet`` in a process of its own."""
    with tempfile.TemporaryDirectory(prefix="bench_rss_") as tmp:
        cmd = [*_stage6dof(), "run", "e5", "--duration", repr(duration_s), "--quiet", "--out", str(Path(tmp) / "run")]
        proc = subprocess.run(
            [sys.executable, "-c", _RSS_WRAPPER, *cmd], capture_output=True, text=True, cwd=ROOT, check=False
        )
    for line in proc.stdout.splitlines():
        if line.startswith("RSS "):
            _, kib, rc, wall = line.split()
            return {
                "duration_s": duration_s,
                "peak_rss_mib": int(kib) / 1024.0,
                "exit_code": int(rc),
                "wall_s": float(wall),
            }
    raise RuntimeError(f"peak-RSS wrapper failed:\n{proc.stderr[-3000:]}")


def memory() -> dict[str, Any]:
    short, long = peak_rss(1.0), peak_rss(60.0)
    return {"run_1s": short, "run_60s": long, "ratio_60s_over_1s": long["peak_rss_mib"] / short["peak_rss_mib"]}


# --------------------------------------------------------------------------------------
# the table

Row = dict[str, Any]


def _row(section: str, label: str, s: dict | None = None, mean: float | None = None, note: str = "") -> Row:
    s = s or {}
    return {
        "section": section,
        "what": label,
        "mean_us": s.get("mean_us", mean),
        "median_us": s.get("median_us"),
        "p99_us": s.get("p99_us"),
        "max_us": s.get("max_us"),
        "note": note,
    }


def _dmpc_rows(res: dict) -> list[Row]:
    rows = []
    names = {"circle": "E5 circle", "step": "saturating 5 µm X step"}
    for preview, runs in res.items():
        for kind, label in names.items():
            base, forced = runs[kind], runs[f"{kind}_qp_every_step"]
            share = f"OSQP on {100 * base['osqp_share']:.1f} % of steps"
            rows.append(_row("1 DMPC", f"{label}, L={preview}: fast path", base["fast_path"], note=share))
            if base["osqp"].get("n"):
                it = f"{base['osqp']['n']} steps, median {base['qp_iterations_median']:.0f} iterations"
                rows.append(_row("1 DMPC", f"{label}, L={preview}: OSQP steps", base["osqp"], note=it))
            rows.append(_row("1 DMPC", f"{label}, L={preview}: OSQP every step", forced["osqp"]))
    return rows


def _loop_rows(res: dict) -> list[Row]:
    labels = {
        "master": "closed loop, our master (E5, L=10)",
        "floor": "FMI floor: master + 3 trivial FMUs",
        "direct": "direct library loop (no FMI)",
    }
    rows = []
    for key, label in labels.items():
        r = res["loops"][key]
        note = f"{r['realtime_factor']:.2f}x real time; CPU {r['cpu_us_per_step']:.1f} µs/step"
        rows.append(_row("3 loop", label, {**r["per_step"], "mean_us": r["us_per_step"]}, note=note))
    return rows


def _fmu_rows(res: dict) -> list[Row]:
    rows = []
    for name, r in res["fmus"].items():
        rows.append(_row("5 FMUs", f"{name}: fmpy, our binary", r["fmpy_ours"]))
        rows.append(
            _row("5 FMUs", f"{name}: fmpy, pythonfmu's", r["fmpy_orig"], note=f"exit {r['fmpy_orig']['exit_codes']}")
        )
        rows.append(
            _row(
                "5 FMUs",
                f"{name}: C host, our binary",
                mean=r["c_host_ours"]["mean_us"],
                note=f"loop mean; exit {r['c_host_ours']['exit_codes']}",
            )
        )
        rows.append(
            _row(
                "5 FMUs",
                f"{name}: C host, pythonfmu's",
                mean=r["c_host_orig"]["mean_us"],
                note=f"loop mean; exit {r['c_host_orig']['exit_codes']}",
            )
        )
        rows.append(_row("5 FMUs", f"{name}: slave class direct, no FMI", r["direct"]))
    return rows


def _recorder_rows(res: dict) -> list[Row]:
    rows = []
    e2e = res["end_to_end"]["variants"]
    for name, r in e2e.items():
        note = f"CPU {r['cpu_us_per_step']:.1f} µs/step"
        if name != "nothing":
            note = (
                f"+{r['overhead_pct']:.1f} % vs nothing (best runs +{r['min_overhead_pct']:.1f} %); "
                f"{r['us_per_row']:.2f} µs/row (CPU {r['cpu_us_per_row']:.2f}); " + note
            )
        label = {"nothing": "E5 3 s, record nothing", "csv-reals": "E5 3 s, Real outputs only → csv"}.get(
            name, f"E5 3 s, every output → {name}"
        )
        rows.append(_row("6 record", label, mean=r["us_per_step"], note=note))
    for name, us in res["recorder"]["us_per_row"].items():
        rows.append(_row("6 record", f"recorder alone, 34 columns: {name}", mean=us, note="µs per row"))
    return rows


def _fmt(x: float | None) -> str:
    return "—" if x is None else f"{x:.1f}" if x < 1000 else f"{x:.0f}"


def _native_rows(res: dict) -> list[Row]:
    from bench import bench_native

    return [
        _row(
            "7 native",
            r["what"],
            {k: r[k] for k in ("median_us", "p99_us", "max_us") if k in r},
            r.get("mean_us"),
            r["note"],
        )
        for r in bench_native.rows(res)
    ]


def _worst_case_rows(res: dict) -> list[Row]:
    from bench import bench_worst_case

    return [
        _row("8 worst", f"{r['fmu']} {r['case']} ({r['timing']})", r, None, r["note"])
        for r in bench_worst_case.rows(res)
    ]


def print_table(rows: list[Row], results: dict) -> None:
    m = results["machine"]
    v = m["versions"]
    print(
        f"stage6dof benchmarks — {m['date']}, {m['cpu_model']}, {m['cores']} cores, commit "
        f"{(m['git_commit'] or '?')[:10]}{' (dirty)' if m['git_dirty'] else ''}"
    )
    print("python " + ", ".join(f"{k} {v[k]}" for k in ("python", *PACKAGES)))
    print("µs per step (mean = wall time / steps)")
    width = max((len(r["what"]) for r in rows), default=20) + 2
    head = f"{'':<7} {'what':<{width}} {'mean':>7} {'median':>7} {'p99':>7} {'max':>7}  note"
    print(head)
    print("-" * len(head))
    section = None
    for r in rows:
        sec = r["section"] if r["section"] != section else ""
        section = r["section"]
        print(
            f"{sec:<7} {r['what']:<{width}} {_fmt(r['mean_us']):>7} {_fmt(r['median_us']):>7} "
            f"{_fmt(r['p99_us']):>7} {_fmt(r['max_us']):>7}  {r['note']}"
        )
    loop = results["sections"].get("loop")
    if loop:
        t = loop["targets"]
        mst, flr, drc = (loop["loops"][k]["us_per_step"] for k in ("master", "floor", "direct"))
        print(
            f"target: closed loop ≤ {t['abs_us']:.0f} µs/step (≥ 4x real time): {mst:.1f} µs → "
            f"{'MET' if t['abs_ok'] else 'NOT MET'}"
        )
        print(
            f"target: closed loop ≤ floor + 1.3 × direct = {flr:.1f} + 1.3 × {drc:.1f} = "
            f"{t['relative_budget_us']:.1f} µs: {mst:.1f} µs → {'MET' if t['relative_ok'] else 'NOT MET'} "
            f"(master − floor = {t['master_minus_floor_over_direct']:.2f} × direct)"
        )
    rec = results["sections"].get("recorder")
    if rec:
        t = rec["end_to_end"]["target"]
        print(
            f"target: recording every output to a file adds ≤ {t['overhead_pct']:.0f} % end to end: worst "
            f"{t['worst_file_min_overhead_pct']:.1f} % in the least disturbed runs (medians "
            f"{t['worst_file_overhead_pct']:.1f} %) → {'MET' if t['ok'] else 'NOT MET'}"
        )
    mem = results["sections"].get("memory")
    if mem:
        a, b = mem["run_1s"], mem["run_60s"]
        print(
            f"memory: peak RSS `stage6dof run e5` 1 s: {a['peak_rss_mib']:.0f} MiB, 60 s: "
            f"{b['peak_rss_mib']:.0f} MiB (× {mem['ratio_60s_over_1s']:.2f}; wall {a['wall_s']:.0f} s / "
            f"{b['wall_s']:.0f} s; exit {a['exit_code']}/{b['exit_code']})"
        )
    elif results.get("quick"):
        print("memory: skipped (--quick)")
    native = results["sections"].get("native")
    if native:
        from bench import bench_native

        print("\n".join(bench_native.summary_lines(native)))
    worst = results["sections"].get("worst_case")
    if worst:
        from bench import bench_worst_case

        print(bench_worst_case.summary_lines(worst)[-1].strip())
    command = results["sections"].get("command")
    if command:
        from bench import bench_command

        print("\n".join(bench_command.summary_lines(command)))


# --------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench", description="run every benchmark, print one table")
    ap.add_argument("--quick", action="store_true", help="skip the 60 s memory run (section 4)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="results file (default bench/results.json)")
    ap.add_argument("--only", default=None, help="comma-separated sections to run (default: all)")
    args = ap.parse_args(argv)

    sys.path.insert(0, str(ROOT))
    from bench import (
        bench_command,
        bench_dmpc,
        bench_fmus,
        bench_loop,
        bench_native,
        bench_plant,
        bench_recorder,
        bench_worst_case,
    )

    results: dict[str, Any] = {"machine": machine(), "quick": args.quick, "sections": {}, "seconds": {}}
    steps: list[tuple[str, Any]] = [
        ("dmpc", lambda: {"preview_0": bench_dmpc.run(steps=10000), "preview_10": bench_dmpc.run(10000, 10)}),
        ("plant", lambda: bench_plant.run(steps=20000)),
        ("loop", lambda: bench_loop.run(duration_s=3.0, preview=10, repeats=2)),
        ("fmus", lambda: bench_fmus.run(steps=5000, repeats=2)),
        ("recorder", lambda: bench_recorder.run(duration_s=3.0, repeats=5)),
        ("native", lambda: bench_native.run(quick=args.quick)),
        ("worst_case", lambda: bench_worst_case.run(quick=args.quick)),
        ("command", lambda: bench_command.run(repeats=3 if args.quick else 5)),
    ]
    if not args.quick:
        steps.append(("memory", memory))
    if args.only:
        wanted = {w.strip() for w in args.only.split(",")}
        unknown = wanted - {name for name, _ in steps} - {"memory"}
        if unknown:
            ap.error(f"--only: no section {', '.join(sorted(unknown))}")
        steps = [(name, fn) for name, fn in steps if name in wanted]
    for name, fn in steps:
        print(f"[bench] {name} …", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        results["sections"][name] = fn()
        results["seconds"][name] = time.perf_counter() - t0
    results["machine"]["loadavg_end"] = list(os.getloadavg())
    sec = results["sections"]
    rows: list[Row] = []
    for name, make in (
        ("dmpc", _dmpc_rows),
        ("plant", lambda r: [_row("2 plant", "StagePlant.step, all effects on", r)]),
        ("loop", _loop_rows),
        ("fmus", _fmu_rows),
        ("recorder", _recorder_rows),
        ("native", _native_rows),
        ("worst_case", _worst_case_rows),
    ):
        if name in sec:
            rows += make(sec[name])
    results["table"] = rows
    args.out.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    print_table(rows, results)
    print(
        f"(written {args.out}; sections took "
        + ", ".join(f"{k} {v:.0f} s" for k, v in results["seconds"].items())
        + ")"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
