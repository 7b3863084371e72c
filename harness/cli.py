"""The ``stage6dof`` command line (also ``python -m stage6dof.harness``).

Subcommands: build, run, simulate, reproduce, export-ssp, host-env, hil, sweep, model.
A user error — a bad option, a bad input file (system, sweep, CSV, signal list), a path
that cannot be read or written — prints one line naming the file, the item and the
problem, and exits 2; ``stage6dof --debug …`` prints the traceback too. A run that
starts and fails (an FMU error) exits 1 with the FMU, the call, the time and its log.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import traceback
from pathlib import Path
from typing import Any, NoReturn

from ..plant_model.conventions import COUPLINGS, FMU_KINDS, GAUSS_SEIDEL, MASTER_FMU_KINDS
from . import model_cli
from .errors import HarnessError
from .hil import cli as hil_cli
from .limits import MAX_STEPS_HELP, max_steps_option
from .sweep import cli as sweep_cli
from .userfiles import output_file, output_folder

__all__ = ["main", "build_parser"]

# What the user can cause: ours, the reference and parameter files' errors, OSError (paths).
# The last two are looked up only once their modules are loaded (an instance of a class
# whose module was never imported cannot have been raised), so the CLI starts fast.
_USER_ERRORS = (
    ("..controller.references", "ReferenceError"),
    ("..plant_model.parameters", "ParameterError"),
)


def _is_user_error(exc: BaseException) -> bool:
    if isinstance(exc, HarnessError | OSError):
        return True
    base = __package__.rpartition(".")[0]
    for module, name in _USER_ERRORS:
        loaded = sys.modules.get(base + module[1:])
        if loaded is not None and isinstance(exc, getattr(loaded, name)):
            return True
    return False


FMU_KIND_CHOICES = MASTER_FMU_KINDS


class _VersionAction(argparse.Action):
    """``--version``: prints the version, the commit and the FMUs of the folder in use, then exits."""

    def __init__(self, option_strings: list[str], dest: str, **kw) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kw)

    def __call__(self, parser, namespace, values, option_string=None) -> NoReturn:
        from . import inventory

        print(inventory.version_text())
        parser.exit(0)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (the usage is one ``--help`` away)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: {message} (see {self.prog} --help)\n")


FORMAT_CHOICES = ("csv", "arrow", "parquet")  # harness.timeseries.FORMATS
LOOP_CHOICES = ("auto", "python", "c")  # harness.master.LOOPS


def _fmu_dir(args: argparse.Namespace) -> Path | None:
    return Path(args.fmu_dir) if args.fmu_dir else None


KIND_HELP = (
    "which FMUs: native (C, the default where they are built), python (the reference implementation, "
    "pythonfmu) or fmi3 (FMI 3.0, C)"
)


def _fmu_kind(args: argparse.Namespace) -> str:
    """``--fmu-kind``, or the default kind of the FMU folder in use."""
    if args.fmu_kind is None:
        from .inventory import default_fmu_kind

        args.fmu_kind = default_fmu_kind(_fmu_dir(args))
    return args.fmu_kind


def _cmd_build(args: argparse.Namespace) -> int:
    from ..fmus.build import build_kinds

    out = output_folder(args.out) if args.out else None
    paths = build_kinds(out, args.kind, Path(args.params) if args.params else None)
    for path in paths:
        print(path)
    from .cosim_c import build  # the master's C stepping loop, beside the FMUs

    print(build())
    return 0


def _cmd_where(args: argparse.Namespace) -> int:
    from . import inventory

    print(inventory.where_text())
    return 0


def _spec_from(args: argparse.Namespace):
    from .scenarios import RunSpec

    return RunSpec(
        scenario=args.scenario.lower(),
        controller=args.controller,
        preview=args.preview,
        pid_tuning=args.pid_tuning,
        reference_csv=Path(args.reference) if args.reference else None,
        duration_s=args.duration,
        step_s=args.step,
        coupling=args.coupling,
        seed=args.seed,
        window_start_s=args.window_start,
        fmu_kind=_fmu_kind(args),
        record_every=args.record_every,
        max_steps=args.max_steps,
        ramp_in_s=args.ramp_in,
        learning_period_s=args.period,
    )


def _cmd_run(args: argparse.Namespace) -> int:
    from .provenance import parameter_file_warning
    from .run import run_scenario

    spec = _spec_from(args)
    out = output_folder(args.out or Path("results") / "runs" / f"{args.scenario}-{args.controller}")
    params_file = Path(args.params) if args.params else None
    metrics = run_scenario(
        spec,
        out,
        fmu_dir=_fmu_dir(args),
        progress=not args.quiet,
        realtime=args.realtime,
        record_format=args.format,
        parameter_file=params_file,
        loop=args.loop,
        plots=not args.no_plots,
    )
    warning = parameter_file_warning(metrics.get("provenance") or {})
    if warning:
        print(f"stage6dof run: warning: {warning}", file=sys.stderr)
    if metrics["status"] != "ok":
        error = " ".join(str(metrics["error"]).split())
        print(
            f"stage6dof run: {error} (results up to t = {metrics['sim_time_s']:.6g} s in {out})",
            file=sys.stderr,
        )
        return 1
    print(_summary(metrics, out))
    return 0


def _summary(metrics: dict, out: Path) -> str:
    lines = [
        f"{metrics['reference']} / {metrics['controller']} ({metrics.get('fmu_kind')} FMUs): {metrics['steps']} steps, "
        f"{metrics['sim_time_s']:.4g} s simulated in {metrics['wall_s']:.3g} s wall → {out}"
    ]
    if metrics.get("axes") and metrics.get("window_start_s") is not None:
        lines.append(f"  errors scored over t ≥ {metrics['window_start_s']:g} s (docs/running.md §2)")
    for axis, e in metrics.get("axes", {}).items():
        if e.get("max_error_pct") is not None:
            lines.append(
                f"  {axis:8s} max error {e['max_error_pct']:.3f} % (measured), "
                f"{e['max_error_true_pct']:.3f} % (true) of range"
            )
    if metrics.get("settling_time_s"):
        for axis, v in metrics["settling_time_s"].items():
            lines.append(f"  {axis:8s} 2 % settling {'—' if v is None else f'{v * 1e3:.2f} ms'}")
    return "\n".join(lines)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .jsonio import write_json
    from .master import Master
    from .system_io import load_system
    from .timeseries import timeseries_path

    desc = load_system(args.system)
    out = output_folder(args.out)
    master = Master(
        desc,
        record_every=args.record_every,
        out_path=timeseries_path(out, args.format),
        record_format=args.format,
        progress=not args.quiet,
        max_steps=args.max_steps,
    )
    result = master.run()
    write_json(
        out / "metrics.json",
        {
            "system": str(args.system),
            "status": result.status,
            "error": result.error,
            "failed_component": result.failed_component,
            "failed_call": result.failed_call,
            "fmu_log": result.log[-20:],
            "steps": result.steps,
            "sim_time_s": result.sim_time_s,
            "wall_s": result.wall_s,
            "setup_s": result.setup_s,
            "fmu_guids": result.guids,
        },
    )
    if result.status != "ok":
        error = " ".join(str(result.error).split())
        print(
            f"stage6dof simulate: {error} (results up to t = {result.sim_time_s:.6g} s in {out})",
            file=sys.stderr,
        )
        return 1
    print(f"{result.steps} steps, {result.sim_time_s:.6g} s simulated in {result.wall_s:.3g} s → {out}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .report import reproduce

    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise HarnessError(f"--duration {args.duration} must be a positive number of seconds")
    report = reproduce(
        output_folder(args.out),
        duration_s=args.duration,
        fmu_dir=_fmu_dir(args),
        experiments=args.experiments,
        seed=args.seed,
        fmu_kind=_fmu_kind(args),
    )
    print(f"report: {report} ({args.fmu_kind} FMUs)")
    return 0


def _cmd_export_ssp(args: argparse.Namespace) -> int:
    from .scenarios import export_ssp

    path = export_ssp(
        output_file(args.out),
        fmu_dir=_fmu_dir(args),
        controller=args.controller,
        scenario=args.scenario,
        preview=args.preview,
        stop_s=args.duration,
        fmu_kind=_fmu_kind(args),
    )
    print(f"{path} ({args.fmu_kind} FMUs)")
    return 0


def _cmd_host_env(args: argparse.Namespace) -> int:
    from ..fmus.binary import host_env

    env = host_env()
    if args.json:
        print(json.dumps(env, indent=2))
    else:
        for k, v in env.items():
            print(f"export {k}={v}")
    return 0


def _add_build(sub: Any) -> None:
    p = sub.add_parser("build", help="build the FMUs", description="Build StagePlant, DMPC, PID, Trajectory.")
    p.add_argument("--out", default=None, help="output folder (default: the FMU folder, see stage6dof where)")
    p.add_argument("--kind", choices=("all", *FMU_KINDS), default="all", help="which kind of FMU")
    p.add_argument(
        "--params", default=None, help="build from this parameter file (default: the shipped one) → <FMU folder>-<sha8>"
    )
    p.set_defaults(func=_cmd_build)


def _add_where(sub: Any) -> None:
    p = sub.add_parser("where", help="the FMU folder in use, and why", description="Print the FMU folder in use.")
    p.set_defaults(func=_cmd_where)


EXPERIMENTS_HELP = """experiments (docs/model.md §6; aliases such as circle-xy in brackets):
  e1   steps on x, y and z, 2 % settling time (steps)
  e2   open loop: the strokes reached (strokes)
  e3   staircase: the resolution, steps told apart (staircase)
  e4   sine on y (sine-y)
  e5   XY circle (circle-xy)
  e6   single-axis sines, one axis after another (sines)
  e7   YZ circle (circle-yz)
  e8   the Lissajous curve of eq. 21 (lissajous)
  e9   XZ pentagon (pentagon)
  e10  the helix of eq. 22 (helix)
  reference  your own CSV with --reference FILE (scored from t = 0 unless --window-start)"""


def _add_run(sub: Any) -> None:
    p = sub.add_parser(
        "run",
        help="co-simulate one scenario",
        description="Co-simulate one experiment (docs/model.md §6) through the FMUs and score it.",
        epilog=EXPERIMENTS_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", help="e1 … e10 (or an alias such as circle-xy), or 'reference' with --reference")
    p.add_argument(
        "--controller",
        choices=("dmpc", "pid"),
        default="dmpc",
        help="dmpc: the model predictive controller (default); pid: the PID baseline",
    )
    p.add_argument("--preview", type=int, default=None, help="DMPC preview samples (default 10; 0 = paper's form)")
    p.add_argument(
        "--pid-tuning",
        choices=("margins", "paper"),
        default="margins",
        help="with --controller pid: margins (PI tuned for the phase margin, default) or paper (the paper's gains)",
    )
    p.add_argument("--reference", help="CSV reference: time, x, y, alpha, theta_x, theta_y, z (SI, header row)")
    p.add_argument("--duration", type=float, default=None, help="simulated time, s (default: the scenario's)")
    p.add_argument("--step", type=float, default=None, help="communication step, s (default 1e-4)")
    p.add_argument(
        "--coupling",
        choices=COUPLINGS,
        default=GAUSS_SEIDEL,
        help="gauss-seidel (default: controller, plant, trajectory in turn, u(k) applied at once) or jacobi "
        "(all from the step's start outputs: one sample of delay on u)",
    )
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    p.add_argument(
        "--window-start",
        type=float,
        default=None,
        help="error window start, s (default: the reference's first period; 0 for e1 … e3 and CSV references)",
    )
    p.add_argument("--record-every", type=int, default=1, help="record every N-th step")
    p.add_argument(
        "--format",
        choices=FORMAT_CHOICES,
        default="csv",
        help="time-series file: csv (timeseries.csv, default), arrow (timeseries.arrows, IPC stream), parquet",
    )
    p.add_argument(
        "--ramp-in",
        type=float,
        default=0.0,
        metavar="S",
        help="blend the reference in from home over S s (Trajectory's ramp_in_s); the error is scored from S on",
    )
    p.add_argument(
        "--period",
        type=float,
        default=None,
        metavar="S",
        help="the reference repeats every S s: the DMPC learns across periods (docs/tracking.md §3)",
    )
    p.add_argument(
        "--out",
        default=None,
        help="output folder: timeseries.csv, metrics.json, the plots (default results/runs/SCENARIO-CONTROLLER)",
    )
    p.add_argument("--fmu-dir", default=None, help="where the FMUs are (default: see stage6dof where)")
    p.add_argument("--fmu-kind", choices=FMU_KIND_CHOICES, default=None, help=KIND_HELP)
    p.add_argument("--no-plots", action="store_true", help="write no plots (the CSV and metrics.json only)")
    p.add_argument("--realtime", action="store_true", help="pace the loop to wall-clock time")
    p.add_argument(
        "--loop",
        choices=LOOP_CHOICES,
        default="auto",
        help="the master's stepping loop: c (harness/c/s6d_cosim.c), python, or auto (C where it can run, default)",
    )
    p.add_argument("--max-steps", type=max_steps_option, default=None, help=MAX_STEPS_HELP)
    p.add_argument(
        "--params",
        default=None,
        help="parameter file the references and the scoring read (default: the shipped one; give the file "
        "the FMUs were built from)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_run)


def _add_simulate(sub: Any) -> None:
    p = sub.add_parser(
        "simulate",
        help="co-simulate a system description (TOML or SSP)",
        description="Run any system of FMI 2.0 co-simulation FMUs described in a TOML file.",
    )
    p.add_argument("system", help="system description: TOML (see harness/system.py), .ssp or .ssd")
    p.add_argument("--out", default="results/simulate")
    p.add_argument("--record-every", type=int, default=1)
    p.add_argument(
        "--max-steps", type=max_steps_option, default=None, help=MAX_STEPS_HELP + "; overrides [system] max_steps"
    )
    p.add_argument("--format", choices=FORMAT_CHOICES, default="csv", help="time-series file format")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_simulate)


def _add_reproduce(sub: Any) -> None:
    p = sub.add_parser(
        "reproduce",
        help="all experiments, every controller, and the report",
        description="Run E1-E10 with the four controllers of docs/model.md §6 and write the report.",
    )
    p.add_argument("--out", default="results", help="output folder: report.md, report.html, runs/ (default results)")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="scored seconds after the first period for tracking runs (default: the full runs)",
    )
    p.add_argument("--experiments", nargs="*", default=None, help="subset, e.g. e4 e5")
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed of every run (default 0)")
    p.add_argument("--fmu-dir", default=None, help="where the FMUs are (default: see stage6dof where)")
    p.add_argument("--fmu-kind", choices=FMU_KIND_CHOICES, default=None, help=KIND_HELP)
    p.set_defaults(func=_cmd_reproduce)


def _add_export_ssp(sub: Any) -> None:
    p = sub.add_parser(
        "export-ssp",
        help="write the closed loop as an SSP 1.0 file",
        description="Write Trajectory → controller → StagePlant as an .ssp archive.",
    )
    p.add_argument("--out", default="build/stage6dof.ssp")
    p.add_argument("--controller", choices=("dmpc", "pid"), default="dmpc")
    p.add_argument("--scenario", default="e5")
    p.add_argument("--preview", type=int, default=0)
    p.add_argument("--duration", type=float, default=1.0)
    p.add_argument("--fmu-dir", default=None, help="where the FMUs are (default: see stage6dof where)")
    p.add_argument(
        "--fmu-kind",
        choices=("python", "native"),
        default=None,
        help=KIND_HELP.replace(" or fmi3 (FMI 3.0, C)", " (SSP 1.0 holds FMI 2.0 FMUs)"),
    )
    p.set_defaults(func=_cmd_export_ssp)


def _add_host_env(sub: Any) -> None:
    p = sub.add_parser(
        "host-env",
        help="environment a C host needs to load the FMUs",
        description="Print LD_PRELOAD, PYTHONHOME and PYTHONPATH for a non-Python FMI host.",
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_host_env)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="stage6dof", description="6-DOF stage + DMPC FMUs: build, run, reproduce")
    parser.add_argument("--debug", action="store_true", help="on an error, show the traceback too")
    parser.add_argument("--version", action=_VersionAction, help="the version, the commit, the FMUs in use")
    sub = parser.add_subparsers(dest="command", required=True)

    _add_build(sub)
    _add_where(sub)
    _add_run(sub)
    _add_simulate(sub)
    _add_reproduce(sub)
    _add_export_ssp(sub)
    _add_host_env(sub)
    hil_cli.add_parser(sub)
    sweep_cli.add_parser(sub)
    model_cli.add_parser(sub)
    return parser


def _one_line(exc: BaseException) -> str:
    """The error as one line; an OSError names its file and the reason."""
    if isinstance(exc, OSError) and not isinstance(exc, HarnessError) and exc.filename is not None:
        text = f"{exc.filename}: {exc.strerror or exc}"
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(text.split())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except Exception as exc:
        if not _is_user_error(exc):
            raise  # a bug of ours: the traceback is the report
        if args.debug:
            traceback.print_exc()
        print(f"stage6dof {args.command}: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stage6dof {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
