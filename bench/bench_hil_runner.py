"""Benchmark: two native HIL runners (DMPC ↔ StagePlant) closing E5 over loopback at 10 kHz.

``run(kind, fifo) -> dict``: per side the deadline misses against the VM floor the runner
measured in its own first second (docs/hil-realtime.md §4), the step time and loop jitter
(p50/p99/max, µs), the late and stale counts, and the controller's tracking error; for FMI
2.0 (``native``) and FMI 3.0 (``fmi3``) FMUs, with and without ``--fifo``. The targets of
issue 23: misses within 1 point of the floor, p99 step ≤ 10 µs. A benchmark, never a timed
assertion: ``python bench/bench_hil_runner.py [--duration S]`` prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

try:  # python -m bench, or python bench/bench_hil_runner.py
    from .bench_hil import _ports
except ImportError:
    from bench_hil import _ports  # type: ignore[no-redef]

ROOT = Path(__file__).resolve().parent.parent


def _serve(fmu: Path, bind: int, peer: int, stats: str, *extra: str) -> list[str]:
    return [sys.executable, "-m", "stage6dof.harness", "hil", "serve", "--fmu", str(fmu), "--runner", "native",
            "--bind", f"127.0.0.1:{bind}", "--peer", f"127.0.0.1:{peer}", "--stats", stats,
            "--watchdog-periods", "5000", *extra]  # fmt: skip


def run(kind: str = "native", fifo: int = 0, duration_s: float = 3.0) -> dict:
    """One closed loop of ``duration_s`` with the FMUs of build/fmus/<kind>."""
    folder = ROOT / "build" / "fmus" / kind
    cp, pp = _ports()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    rt = ("--fifo", str(fifo)) if fifo else ()
    with tempfile.TemporaryDirectory() as tmp:
        plant_cmd = _serve(folder / "StagePlant.fmu", pp, cp, f"{tmp}/plant.json", "--duration", "60", *rt)
        plant = subprocess.Popen(plant_cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            ctrl_cmd = _serve(folder / "DMPC.fmu", cp, pp, f"{tmp}/ctrl.json", "--scenario", "e5",
                              "--duration", str(duration_s), *rt)  # fmt: skip
            subprocess.run(ctrl_cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           timeout=duration_s + 120, check=False)  # fmt: skip
            plant.wait(timeout=60)
        finally:
            if plant.poll() is None:
                plant.kill()
        out: dict = {"kind": kind, "fifo": fifo, "load": os.getloadavg(), "duration_s": duration_s}
        for side, name in (("controller", "ctrl"), ("plant", "plant")):
            s = json.loads(Path(f"{tmp}/{name}.json").read_text())
            out[side] = {
                "status": s["status"],
                "miss_pct": s.get("deadline_miss_pct"),
                "floor_miss_pct": s["vm_floor"]["deadline_miss_pct"],
                "step_time_us": s.get("step_time_us"),
                "loop_jitter_us": s.get("loop_jitter_us"),
                "scheduler": s["realtime"]["scheduler"],
                "late": s["datagrams"]["late"],
                "stale": s["datagrams"]["stale_periods"],
                "tracking": s.get("tracking"),
            }
    return out


def _f(x: float | None, f: str = ".1f") -> str:
    return "—" if x is None else format(x, f)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--fifo", type=int, default=10, help="SCHED_FIFO priority of the second row of each kind")
    a = ap.parse_args()
    print(f"{'kind':6s} {'fifo':>4s} {'side':10s} {'miss %':>7s} {'floor %':>8s} {'step µs p50/p99/max':>22s} "
          f"{'jitter µs p50/p99/max':>24s} {'late':>6s} {'x rms m':>10s}")  # fmt: skip
    for kind in ("native", "fmi3"):
        for fifo in (0, a.fifo):
            r = run(kind, fifo, a.duration)
            for side in ("controller", "plant"):
                s = r[side]
                st, jt = s["step_time_us"], s["loop_jitter_us"]
                axes = (s["tracking"] or {}).get("axes") or {}
                x = axes.get("x", {}).get("rms_error")
                step = f"{_f(st['p50'])}/{_f(st['p99'])}/{_f(st['max'], '.0f')}"
                print(f"{kind:6s} {fifo:>4d} {side:10s} {_f(s['miss_pct'], '.2f'):>7s} "
                      f"{_f(s['floor_miss_pct'], '.2f'):>8s} {step:>22s} "
                      f"{_f(jt['p50'])}/{_f(jt['p99'])}/{_f(jt['max'], '.0f'):>7s} {s['late']:>6d} "
                      f"{_f(x, '.3e'):>10s}")  # fmt: skip
            print(f"{'':6s} load average {r['load'][0]:.2f}")


if __name__ == "__main__":
    main()
