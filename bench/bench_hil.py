"""Benchmark: two HIL bridges (DMPC ↔ StagePlant) closing E5 over loopback UDP at 10 kHz (docs/interfaces.md §7).

``run() -> dict``: per side the achieved loop rate, deadline misses, step time and
loop jitter (p50/p99/max, µs) and the datagram counts of a ``duration_s`` closed loop
(each bridge its own process); ``python bench/bench_hil.py`` prints a table. A
benchmark, never a timed assertion (docs/toolchain.md §8: on this VM
even a perfect loop misses 0.6-1.8 % of 100 µs deadlines).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

from stage6dof.plant_model.conventions import fmu_dir as default_fmu_dir

ROOT = Path(__file__).resolve().parent.parent


def _ports() -> tuple[int, int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = tuple(s.getsockname()[1] for s in socks)
    for s in socks:
        s.close()
    return ports  # type: ignore[return-value]


def run(duration_s: float = 4.0, fmu_dir: Path | None = None, step_s: float = 1e-4) -> dict:
    """One closed loop of ``duration_s``; returns {"controller": {...}, "plant": {...}, "load": (1, 5, 15 min)}."""
    fmu_dir = Path(fmu_dir) if fmu_dir is not None else default_fmu_dir()
    cp, pp = _ports()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryDirectory() as tmp:
        base = [
            sys.executable,
            "-m",
            "stage6dof.harness",
            "hil",
            "serve",
            "--step",
            repr(step_s),
            "--watchdog-periods",
            "5000",
        ]
        plant = subprocess.Popen(
            base
            + [
                "--fmu",
                str(fmu_dir / "StagePlant.fmu"),
                "--bind",
                f"127.0.0.1:{pp}",
                "--peer",
                f"127.0.0.1:{cp}",
                "--duration",
                str(duration_s + 30),
                "--stats",
                f"{tmp}/plant.json",
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            subprocess.run(
                base
                + [
                    "--fmu",
                    str(fmu_dir / "DMPC.fmu"),
                    "--bind",
                    f"127.0.0.1:{cp}",
                    "--peer",
                    f"127.0.0.1:{pp}",
                    "--scenario",
                    "e5",
                    "--duration",
                    str(duration_s),
                    "--stats",
                    f"{tmp}/ctrl.json",
                ],
                cwd=ROOT,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                timeout=duration_s + 120,
                check=False,
            )
            plant.wait(timeout=30)
        finally:
            if plant.poll() is None:
                plant.kill()
        out: dict = {"load": os.getloadavg(), "duration_s": duration_s, "step_s": step_s}
        for side, name in (("controller", "ctrl"), ("plant", "plant")):
            s = json.loads(Path(f"{tmp}/{name}.json").read_text())
            d = s.get("datagrams", {})
            out[side] = {
                "status": s["status"],
                "steps": s.get("steps"),
                "achieved_rate_hz": s.get("achieved_rate_hz"),
                "deadline_misses": s.get("deadline_misses"),
                "deadline_miss_pct": s.get("deadline_miss_pct"),
                "step_time_us": s.get("step_time_us"),
                "loop_jitter_us": s.get("loop_jitter_us"),
                "late": d.get("late"),
                "stale_periods": d.get("stale_periods"),
                "lost": d.get("lost"),
                "tracking": s.get("tracking"),
            }
    return out


def _fmt(x: float | None, f: str = ".1f") -> str:
    return "—" if x is None else format(x, f)


if __name__ == "__main__":
    r = run()
    print(f"HIL closed loop E5, {r['duration_s']:g} s at {1 / r['step_s']:.0f} Hz, load average {r['load'][0]:.2f}")
    print(
        f"{'side':10s} {'rate Hz':>8s} {'misses':>7s} {'miss %':>7s}  {'step µs p50 / p99 / max':>26s}  "
        f"{'jitter µs p50 / p99 / max':>28s} {'late':>6s} {'stale':>6s}"
    )
    for side in ("controller", "plant"):
        s = r[side]
        st, jt = s["step_time_us"], s["loop_jitter_us"]
        step = f"{_fmt(st['p50'])} / {_fmt(st['p99'])} / {_fmt(st['max'], '.0f')}"
        jit = f"{_fmt(jt['p50'])} / {_fmt(jt['p99'])} / {_fmt(jt['max'], '.0f')}"
        print(
            f"{side:10s} {_fmt(s['achieved_rate_hz'], '.0f'):>8s} {s['deadline_misses']:>7d} "
            f"{_fmt(s['deadline_miss_pct'], '.2f'):>7s}  {step:>26s}  {jit:>28s} {s['late']:>6d} "
            f"{s['stale_periods']:>6d}"
        )
    tr = (r["controller"].get("tracking") or {}).get("axes") or {}
    if tr:
        print("tracking (controller side, SI): " + ", ".join(f"{a} max {e['max_error']:.3g}" for a, e in tr.items()))
