"""``stage6dof hil dcpx`` and ``stage6dof hil dcp-run`` (docs/hil-realtime.md §6).

``hil dcpx FMU --out FILE.dcpx [--control HOST:PORT]`` writes the DCP slave description of
a native FMU served by ``hil serve --transport dcp``. ``hil dcp-run`` starts a StagePlant
and a DMPC slave (each its own runner process), drives them through one whole session with
the project's master (:mod:`harness.hil.dcp_master`) and prints what each slave reported.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

from ..errors import HarnessError

__all__ = ["add_dcp_parsers", "dcp_run"]

ROOT = Path(__file__).resolve().parents[2]


def _free_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _slave_cmd(fmu: Path, port: int, stats: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "stage6dof.harness", "hil", "serve", "--transport", "dcp", "--fmu", str(fmu),
            "--bind", f"127.0.0.1:{port}", "--stats", str(stats), "--watchdog-periods", "100000", *extra]  # fmt: skip


def _info(name: str, fmu: Path, port: int, slave_id: int, data_port: int):
    from fmpy import read_model_description

    from .dcp_master import SlaveInfo
    from .dcp_slave import slave_uuid
    from .runner_plan import FmuView
    from .signals import default_signals, detect_side

    md = read_model_description(str(fmu))
    side = detect_side(FmuView.of(md).model, fmu)
    sig = default_signals(side)
    return SlaveInfo(name, ("127.0.0.1", port), slave_uuid(md.guid or "", side).bytes, slave_id,
                     list(sig.receive), list(sig.send), data_port)  # fmt: skip


def dcp_run(fmu_dir: Path, duration_s: float, scenario: str = "e5", extra: tuple[str, ...] = ()) -> dict:
    """One session of a plant and a controller slave; the master's states and each slave's statistics."""
    from .dcp_master import DcpMaster
    from .dcp_slave import time_resolution

    plant_fmu, ctrl_fmu = Path(fmu_dir) / "StagePlant.fmu", Path(fmu_dir) / "DMPC.fmu"
    for f in (plant_fmu, ctrl_fmu):
        if not f.is_file():
            raise HarnessError(f"--fmus {fmu_dir}: no {f.name} (build the native FMUs with `stage6dof build`)")
    pc, cc, pd, cd = _free_ports(4)
    env = {**os.environ, "PYTHONPATH": str(ROOT.parent)}
    with tempfile.TemporaryDirectory(prefix="s6d_dcp_run_") as tmp:
        t = Path(tmp)
        cmds = [_slave_cmd(plant_fmu, pc, t / "plant.json", *extra),
                _slave_cmd(ctrl_fmu, cc, t / "ctrl.json", "--scenario", scenario, "--duration", str(duration_s),
                           *extra)]  # fmt: skip
        procs = [subprocess.Popen(c, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                 for c in cmds]  # fmt: skip
        master = DcpMaster()
        try:
            _wait_alive(procs)
            plant, ctrl = _info("plant", plant_fmu, pc, 1, pd), _info("controller", ctrl_fmu, cc, 2, cd)
            states = master.session(plant, ctrl, duration_s, time_resolution(1e-4))
            for p in procs:
                p.wait(timeout=60)
        finally:
            master.close()
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
        stats = {n: json.loads((t / f"{n}.json").read_text()) for n in ("plant", "ctrl") if (t / f"{n}.json").is_file()}
    return {"master_states": states, "plant": stats.get("plant"), "controller": stats.get("ctrl")}


def _wait_alive(procs, timeout_s: float = 60.0) -> None:
    """Until each slave says it is alive (its stderr), or one exits."""
    import time

    end = time.monotonic() + timeout_s
    for p in procs:
        while time.monotonic() < end:
            line = p.stderr.readline()
            if "DCP slave alive" in line:
                break
            if not line and p.poll() is not None:
                raise HarnessError(f"a DCP slave exited before it was alive: {p.stderr.read()[-400:]}")
        else:
            raise HarnessError(f"a DCP slave was not alive within {timeout_s:g} s")


def _cmd_dcpx(args: argparse.Namespace) -> int:
    from .dcp_slave import write_dcpx
    from .link import parse_address

    out = write_dcpx(Path(args.fmu), Path(args.out), parse_address(args.control, "--control"))
    print(f"DCP slave description → {out}")
    return 0


def _cmd_dcp_run(args: argparse.Namespace) -> int:
    if not (args.duration > 0 and args.duration < 1e5):
        raise HarnessError(f"--duration {args.duration!r} must be a finite value > 0 s")
    extra = ("--fifo", str(args.fifo)) if args.fifo else ()
    r = dcp_run(Path(args.fmus), args.duration, args.scenario, extra)
    for name in ("plant", "controller"):
        s = r[name] or {}
        head = f"{name}: {s.get('status')} ({s.get('reason')}), {s.get('steps')} steps"
        print(f"{head}, states {s.get('states_visited')}")
        for axis, e in ((s.get("tracking") or {}).get("axes") or {}).items():
            print(f"  {axis:8s} max error {e['max_error']:.4g}, rms {e['rms_error']:.4g} (SI)")
    if args.stats:
        from .stats import write_json

        write_json(Path(args.stats), r)
    return 0


def add_dcp_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dcpx", help="write the DCP slave description (.dcpx) of a native FMU")
    p.add_argument("fmu", help="a native FMU (build/fmus/native/*.fmu or build/fmus/fmi3/*.fmu)")
    p.add_argument("--out", required=True, help="the .dcpx file to write")
    p.add_argument("--control", default="127.0.0.1:50100", help="HOST:PORT the slave listens on (hil serve --bind)")
    p.set_defaults(func=_cmd_dcpx)
    p = sub.add_parser("dcp-run", help="one DCP session: a StagePlant and a DMPC slave driven by our master")
    p.add_argument("--fmus", default="build/fmus/native", help="folder of the native FMUs (default build/fmus/native)")
    p.add_argument("--duration", type=float, default=3.0, help="run time, s (default 3)")
    p.add_argument("--scenario", default="e5", help="the controller's reference (default e5)")
    p.add_argument("--stats", help="write both slaves' statistics here (JSON)")
    p.add_argument("--fifo", type=int, default=0, help="the slaves ask for SCHED_FIFO at this priority (0: do not)")
    p.set_defaults(func=_cmd_dcp_run)
