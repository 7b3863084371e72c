"""``stage6dof hil serve``: run one FMU as a real-time HIL bridge (docs/interfaces.md §7);
``stage6dof hil play``: drive a real-time target with an excitation, recording a data set.

Picked up by :mod:`harness.cli` through :func:`add_parser`. Exit status: 0 when the run
completed or the peer stopped it within the limits of :mod:`harness.hil.verdict`
(docs/running.md §4), 4 when it completed degraded (deadline misses, stale periods or
saturated rows past their limits; 0 with ``--accept-degraded``), 3 when it ended in the
watchdog's safe state, 130 on Ctrl-C/SIGTERM, 2 on a user error (bad option, protocol
mismatch, FMU failure) or an error in the run (after the safe-state path; the statistics
say ``error`` and why). Every run ends with one ``verdict:`` line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import HarnessError

__all__ = ["add_parser", "config_from_args"]

EXIT = {"completed": 0, "peer stopped": 0, "safe state": 3, "interrupted": 130, "error": 2}
EVENTS_SHOWN = 3  # safe-state events of one kind printed in full; the rest summarised


def _set_values(items: list[str] | None) -> dict[str, str]:
    out: dict[str, str] = {}
    for item in items or []:
        name, eq, value = item.partition("=")
        if not eq or not name.strip():
            raise HarnessError(f"--set {item!r} is not NAME=VALUE")
        out[name.strip()] = value.strip()
    return out


def config_from_args(args: argparse.Namespace):
    from .bridge import BridgeConfig
    from .inject import parse_inject
    from .link import parse_address

    return BridgeConfig(
        fmu=Path(args.fmu),
        bind=parse_address(args.bind, "--bind") if args.bind else None,
        peer=parse_address(args.peer, "--peer") if args.peer else None,
        signals=Path(args.signals) if args.signals else None,
        duration_s=args.duration,
        stats=Path(args.stats) if args.stats else None,
        scenario=args.scenario.lower() if args.scenario else None,
        reference_csv=Path(args.reference) if args.reference else None,
        preview=args.preview,
        inject=parse_inject(args.inject),
        seed=args.seed,
        watchdog_periods=args.watchdog_periods,
        hold_periods=args.hold_periods,
        step_s=args.step,
        align=args.align,
        record=Path(args.record) if args.record else None,
        connect_timeout_s=args.connect_timeout,
        start_after=args.start_after,
        set_values=_set_values(args.set),
        cpu=args.cpu,
    )


def _summary(s: dict) -> str:
    b, d = s["bridge"], s.get("run_datagrams") or s.get("datagrams", {})
    lines = [
        f"hil {b['side']} ({Path(b['fmu']).name}) {b['bind']} ↔ {b['peer']}: {s['status']} "
        f"({s.get('reason')}), {s.get('steps', 0)} steps, "
        f"{s.get('deadline_misses', 0)} deadline misses"
    ]
    c = (s.get("connect") or {}).get("datagrams")
    if c:
        lines.append(
            f"  connect phase: {s['connect']['periods']} periods, datagrams sent {c['sent']}, received {c['received']}"
        )
    if d:
        lines.append(
            f"  run: datagrams sent {d['sent']}, received {d['received']}: lost {d['lost']}, "
            f"late {d['late']}, duplicate {d['duplicate']}, out-of-order {d['out_of_order']}, "
            f"out-of-window {d['out_of_window']}, malformed {d['malformed']}, "
            f"from other addresses {d['foreign']}"
        )
    if s.get("record_error"):
        lines.append(f"  {s['record_error']}")
    lines += _event_lines(s.get("safe_state_events", []))
    tr = s.get("tracking") or {}
    for axis, e in (tr.get("axes") or {}).items():
        if e.get("max_error_pct") is not None:
            lines.append(f"  {axis:8s} max error {e['max_error_pct']:.3f} % (measured) of range")
    if tr.get("axes") and tr.get("window_start_s") is not None:
        lines.append(f"  errors scored over t ≥ {tr['window_start_s']:g} s ({tr.get('samples')} samples)")
    return "\n".join(lines)


def _event_lines(events: list[dict]) -> list[str]:
    """The safe-state events: each kind's first :data:`EVENTS_SHOWN` in full, then one line per kind."""
    lines, seen = [], {}
    for e in events:
        n = seen[e["event"]] = seen.get(e["event"], 0) + 1
        if n <= EVENTS_SHOWN:
            lines.append(f"  t = {e['time_s']:.4f} s: {e['event']} ({e['reason']})")
    for kind, n in seen.items():
        if n > EVENTS_SHOWN:
            last = [e for e in events if e["event"] == kind][-1]
            lines.append(
                f"  … {kind}: {n - EVENTS_SHOWN} more ({n} in all, the last at t = {last['time_s']:.4f} s; "
                "every event is in the statistics JSON)"
            )
    return lines


def _serve_verdict(stats: dict, accept: bool) -> tuple[bool, str]:
    from .verdict import judge

    counts = {
        "deadline misses": int(stats.get("deadline_misses") or 0),
        "stale periods": int((stats.get("datagrams") or {}).get("stale_periods") or 0),
        "saturated rows": int(stats.get("saturated_rows") or 0),
    }
    return judge(stats["status"], counts, int(stats.get("steps") or 0), "periods", accept)


def _exit(status: str, degraded: bool, accept: bool) -> int:
    from .verdict import DEGRADED_EXIT

    if degraded and not accept:
        return DEGRADED_EXIT
    return EXIT.get(status, 1)


def _cmd_serve(args: argparse.Namespace) -> int:
    from .runner_cli import make_bridge

    cfg = config_from_args(args)
    cfg.on_running = lambda side: print(f"stage6dof hil: {side} running", file=sys.stderr, flush=True)
    bridge = make_bridge(cfg, args)
    try:
        stats = bridge.run()
    except KeyboardInterrupt:
        print("stage6dof hil: interrupted before the run started", file=sys.stderr)
        return 130
    degraded, verdict = _serve_verdict(stats, args.accept_degraded)
    stats["verdict"] = verdict
    if args.stats:
        from .stats import write_json

        write_json(Path(args.stats), stats)
    print(_summary(stats), flush=True)
    print(verdict, flush=True)
    if stats["status"] == "error":
        print(f"stage6dof hil: error: {stats.get('reason')}", file=sys.stderr, flush=True)
    return _exit(stats["status"], degraded, args.accept_degraded)


def _cmd_play(args: argparse.Namespace) -> int:
    from .link import parse_address
    from .play import DEFAULT_BIND, PlayConfig, play

    cfg = PlayConfig(
        excitation=Path(args.excitation),
        peer=parse_address(args.peer, "--peer"),
        out=Path(args.out),
        bind=parse_address(args.bind, "--bind") if args.bind else DEFAULT_BIND,
        params=Path(args.params) if args.params else None,
        stats=Path(args.stats) if args.stats else None,
        connect_timeout_s=args.connect_timeout,
        start_after=args.start_after,
        watchdog_periods=args.watchdog_periods,
        align=args.align,
    )
    from .verdict import judge

    stats = play(cfg)
    d = stats["datagrams"]
    print(
        f"hil play {stats['bind']} ↔ {stats['peer']}: {stats['status']}, {stats['rows']} of {stats['rows_planned']} "
        f"rows → {stats['out']} (received {d['received']}, lost {d['lost']}, late {d['late']}, "
        f"stale periods {stats['stale_periods']})",
        flush=True,
    )
    for e in stats["events"]:
        print(f"  row {e['row']}: {e['event']} ({e['reason']})")
    counts = {k: int(stats[k.replace(" ", "_")]) for k in ("deadline misses", "stale periods", "saturated rows")}
    degraded, verdict = judge(stats["status"], counts, int(stats["rows"]), "rows", args.accept_degraded)
    print(verdict, flush=True)
    return _exit(stats["status"], degraded, args.accept_degraded)


def _add_play(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "play",
        help="drive a real-time target with an excitation and record a data set",
        description="Send an excitation (stage6dof model excite) to a real-time target over the §7 datagram, "
        "ramping from the bias and back, and record time, V_1 … V_6, x_meas … z_meas for stage6dof model fit.",
    )
    p.add_argument("excitation", help="excitation CSV: time, V_1 … V_6 (SI)")
    p.add_argument(
        "--peer", required=True, help="HOST:PORT of the target (it receives V_1 … V_6, sends x_meas … z_meas)"
    )
    p.add_argument("--out", required=True, help="the recorded data set (CSV)")
    p.add_argument("--bind", help="HOST:PORT to listen on (default 127.0.0.1:50001)")
    p.add_argument("--params", help="parameter file: the bias and slew limits of the ramps (default: the shipped one)")
    p.add_argument("--stats", help="write the statistics JSON here")
    p.add_argument("--connect-timeout", type=float, default=30.0, help="wait this long for the target, s")
    p.add_argument("--start-after", type=int, default=200, help="start after this many datagrams from the target")
    p.add_argument(
        "--watchdog-periods", type=int, default=100, help="periods without a datagram before ramping to the bias"
    )
    p.add_argument(
        "--align", choices=("lead", "peer"), default="lead", help="lead (default) or align to the target's periods"
    )
    _add_accept(p)
    p.set_defaults(func=_cmd_play)


def _add_accept(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--accept-degraded",
        action="store_true",
        help="exit 0 although deadline misses, stale periods or saturated rows pass their limits (1 %% each, "
        "docs/running.md §4); the verdict says so",
    )


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add ``hil serve`` and ``hil play`` to the ``stage6dof`` command line."""
    hil = subparsers.add_parser(
        "hil",
        help="hardware in the loop: one FMU in real time over UDP",
        description="Run the DMPC/PID or the StagePlant FMU in real time against a remote "
        "peer over UDP (docs/interfaces.md §7).",
    )
    sub = hil.add_subparsers(dest="hil_command", required=True)
    p = sub.add_parser(
        "serve",
        help="run one bridge",
        description="Run one FMU paced at its communication step, "
        "exchanging §7 datagrams with a peer (another bridge or a real-time target).",
    )
    p.add_argument("--fmu", required=True, help="build/fmus/DMPC.fmu, PID.fmu or StagePlant.fmu (side detected)")
    p.add_argument("--bind", help="HOST:PORT to listen on (default 127.0.0.1:50001 controller, :50002 plant)")
    p.add_argument("--peer", help="HOST:PORT to send to (default 127.0.0.1: the other side's port)")
    p.add_argument("--signals", help="TOML signal lists: receive = [...], send = [...] (default: the side's)")
    p.add_argument(
        "--duration", type=float, help="run time, s (controller default: the reference's; plant: until the peer stops)"
    )
    p.add_argument("--stats", help="write the statistics JSON here when the run ends")
    p.add_argument("--scenario", help="controller side: e1 … e10 or an alias (the reference, taken locally)")
    p.add_argument("--reference", help="controller side: CSV reference (time, x, y, alpha, theta_x, theta_y, z)")
    p.add_argument("--preview", type=int, default=0, help="controller side: DMPC preview L (default 0)")
    p.add_argument(
        "--inject",
        help="faults on our sending side, e.g. drop=0.1,reorder=0.02,duplicate=0.02,"
        "spike=2x0.01 (spike=NxRATE: N-period delay spikes)",
    )
    p.add_argument("--seed", type=int, default=0, help="fault-injection seed (default 0)")
    p.add_argument(
        "--watchdog-periods",
        type=int,
        default=100,
        help="periods without a valid datagram before the safe state (default 100 = 10 ms)",
    )
    p.add_argument(
        "--hold-periods",
        type=int,
        default=None,
        help="periods of hold before the ramp (controller; default = watchdog) or the stop (plant; default 10000)",
    )
    p.add_argument("--step", type=float, default=None, help="communication step = period, s (default 1e-4)")
    p.add_argument(
        "--align",
        choices=("auto", "peer", "none"),
        default="auto",
        help="align our periods to the peer's (auto: the plant side aligns, the controller leads; "
        "use 'peer' facing a real-time target)",
    )
    p.add_argument("--record", help="CSV trace: per period the status, the values applied and sent")
    p.add_argument("--connect-timeout", type=float, default=30.0, help="wait this long for the peer, s")
    p.add_argument(
        "--start-after",
        type=int,
        default=200,
        help="leading side: start after this many datagrams from the peer (default 200)",
    )
    p.add_argument("--set", action="append", metavar="NAME=VALUE", help="set an FMU parameter (repeatable)")
    p.add_argument("--cpu", type=int, default=None, help="pin the bridge to this CPU")
    _add_accept(p)
    from .runner_cli import add_runner_options

    add_runner_options(p)
    p.set_defaults(func=_cmd_serve)
    _add_play(sub)
    from .dcp_cli import add_dcp_parsers

    add_dcp_parsers(sub)
