"""``stage6dof sweep SWEEP.toml [--engine local|dask] [--address tcp://HOST:PORT] [--workers N] [--out DIR]
[--fmu-kind python|native|fmi3]``.

The FMU kind: ``--fmu-kind``, else the file's ``[sweep] fmu_kind``, else the native FMUs where
they are built (python otherwise; docs/running.md §3); the summary names the kind used.

Picked up by :mod:`harness.cli` (``add_parser``). A bad sweep file is refused before
anything runs with one line naming the entry (exit 2); Ctrl-C or SIGTERM stops the
sweep, keeps every finished row and exits 130; re-running the same command resumes.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tomllib
from pathlib import Path

from ...plant_model.conventions import MASTER_FMU_KINDS
from ..limits import MAX_STEPS_HELP, max_steps_option

__all__ = ["add_parser"]


def _sigterm(signum: int, frame: object) -> None:  # signal handler signature
    raise KeyboardInterrupt


def _fmu_kind(args: argparse.Namespace) -> str | None:
    """``--fmu-kind``; None where the file names its kind (or cannot be read: load_sweep says why); else the
    default kind of the FMU folder."""
    if args.fmu_kind is not None:
        return args.fmu_kind
    try:
        head = tomllib.loads(Path(args.sweep).read_text(encoding="utf-8")).get("sweep")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return None
    if isinstance(head, dict) and "fmu_kind" in head:
        return None
    from ..inventory import default_fmu_kind

    return default_fmu_kind(Path(args.fmu_dir) if args.fmu_dir else None)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from ..userfiles import output_folder
    from .driver import run_sweep
    from .spec import SweepError, load_sweep

    if args.workers is not None and args.workers < 1:
        raise SweepError(f"--workers {args.workers} must be >= 1")
    spec = load_sweep(
        args.sweep,
        fmu_dir=Path(args.fmu_dir) if args.fmu_dir else None,
        max_steps=args.max_steps,
        fmu_kind=_fmu_kind(args),
    )
    out = Path(args.out) if args.out else Path("results") / "sweeps" / spec.name
    if out.exists() and not out.is_dir():
        output_folder(out)  # refuses it, naming --out
    if args.dry_run:
        print(
            f"{spec.source}: {len(spec.runs)} runs valid "
            f"({len(spec.scenarios)} scenario(s), {len(spec.controllers)} controller(s), {spec.fmu_kind} FMUs); "
            "nothing run"
        )
        return 0
    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        summary = run_sweep(
            spec,
            out,
            engine=args.engine,
            workers=args.workers,
            address=args.address,
            progress=not args.quiet,
            retry_failed=args.retry_failed,
            report=not args.no_report,
        )
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(f"{summary.line()} ({spec.fmu_kind} FMUs)", file=sys.stderr if summary.interrupted else sys.stdout)
    if summary.interrupted:
        print("stage6dof sweep: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``sweep`` on the ``stage6dof`` command line."""

    p = subparsers.add_parser(
        "sweep",
        help="many co-simulations: grids and Monte Carlo draws (local pool or Dask)",
        description="Run a sweep file: every run a full co-simulation through the FMUs, one row per run in "
        "DIR/runs.csv and DIR/runs.parquet, a report in DIR/report.md. Re-run to resume.",
    )
    p.add_argument("sweep", help='sweep file (TOML, see README "Sweeps")')
    p.add_argument(
        "--engine", choices=("local", "dask"), default="local", help="local process pool (default) or a Dask cluster"
    )
    p.add_argument("--address", default=None, help="Dask scheduler, tcp://HOST:PORT (default: start a LocalCluster)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: the CPU count)")
    p.add_argument("--out", default=None, help="output folder (default results/sweeps/<name>)")
    p.add_argument(
        "--fmu-dir", default=None, help="where the FMUs are (same path on Dask workers; default: see stage6dof where)"
    )
    p.add_argument(
        "--fmu-kind",
        choices=MASTER_FMU_KINDS,
        default=None,
        help="which FMUs: native (C), python (pythonfmu, the reference) or fmi3 (FMI 3.0, C) (default: [sweep] "
        "fmu_kind, else native where built, else python)",
    )
    p.add_argument("--retry-failed", action="store_true", help="run the failed runs of a previous attempt again")
    p.add_argument("--dry-run", action="store_true", help="validate and count the runs, run nothing")
    p.add_argument(
        "--max-steps", type=max_steps_option, default=None, help=MAX_STEPS_HELP + "; overrides [sweep] max_steps"
    )
    p.add_argument("--no-report", action="store_true", help="skip report.md and the PNGs")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_sweep)
    return p
