"""The options of ``stage6dof hil serve`` that choose and tune the runner (docs/hil-realtime.md §2).

``--runner native|python|auto`` (default ``auto``: the native C runner for a compiled FMU,
FMI 2.0 or 3.0; the Python bridge for a Python FMU); ``--spin-us``, ``--mlock``, ``--fifo``,
``--floor-s`` tune the native runner and are refused with the Python bridge.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import HarnessError

__all__ = ["add_runner_options", "make_bridge", "choose_runner"]

RUNNERS = ("auto", "native", "python")


def add_runner_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--runner",
        choices=RUNNERS,
        default="auto",
        help="native: the C runner (compiled FMUs, FMI 2.0/3.0, no Python in the loop); python: the Python "
        "bridge; auto (default): native where the FMU allows it",
    )
    p.add_argument(
        "--spin-us", type=float, default=None, help="native: spin this long before each deadline, µs (default 50)"
    )
    p.add_argument("--mlock", action="store_true", help="native: lock the runner's memory (mlockall)")
    p.add_argument("--fifo", type=int, default=None, help="native: ask for SCHED_FIFO at this priority (1 … 99)")
    p.add_argument(
        "--floor-s", type=float, default=None, help="native: measure the VM floor this long first, s (default 1)"
    )
    p.add_argument(
        "--transport",
        choices=("udp", "dcp"),
        default="udp",
        help="udp: our datagram (docs/interfaces.md §7); dcp: the native runner as a DCP 1.0 slave on --bind",
    )


def choose_runner(requested: str, fmu: Path) -> str:
    """``native`` or ``python`` for ``--runner requested`` and this FMU."""
    from .runner import is_native_fmu

    if requested == "auto":
        return "native" if Path(fmu).is_file() and is_native_fmu(Path(fmu)) else "python"
    return requested


def make_bridge(cfg, args: argparse.Namespace):
    """The bridge that serves ``cfg``: :class:`NativeBridge` or the Python :class:`Bridge`."""
    from .bridge import Bridge
    from .runner import NativeBridge, NativeOptions

    runner = choose_runner(args.runner, cfg.fmu)
    if args.transport == "dcp" and runner == "python":
        raise HarnessError("--transport dcp: the DCP slave is the native runner (a compiled FMU, not --runner python)")
    tuned = {"--spin-us": args.spin_us, "--fifo": args.fifo, "--floor-s": args.floor_s}
    if runner == "python":
        given = [k for k, v in tuned.items() if v is not None] + (["--mlock"] if args.mlock else [])
        if given:
            raise HarnessError(f"{', '.join(given)}: options of the native runner, not of --runner python")
        return Bridge(cfg)
    opts = NativeOptions(
        spin_us=50.0 if args.spin_us is None else args.spin_us,
        mlock=args.mlock,
        fifo=0 if args.fifo is None else args.fifo,
        floor_s=1.0 if args.floor_s is None else args.floor_s,
    )
    if args.transport == "dcp":
        from .dcp_slave import DcpSlave

        return DcpSlave(cfg, opts)
    return NativeBridge(cfg, opts)
