"""``stage6dof model excite | fit | linearise``: your own stage's parameter file and linear model.

Picked up by :mod:`harness.cli` through :func:`add_parser`. Nothing numerical is imported
until a command runs (``stage6dof --help`` stays light).

- ``excite``: leg-voltage sequences for identification (:mod:`plant_model.excitation`);
- ``fit``: a parameter file fitted to recorded ``time, V_1 … V_6, x_meas … z_meas`` CSV files
  (:mod:`plant_model.identification`), and ``fit-report.md`` with its plots
  (:mod:`harness.fit_report`);
- ``linearise``: the plant's state-space matrices (:mod:`plant_model.linear_model`).

A user error (a bad option, a bad file, data that cannot identify what is asked) is one
line naming the file, the item and the problem, exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import HarnessError
from .userfiles import output_file

__all__ = ["add_parser"]


def _names(text: str | None) -> list[str]:
    return [n.strip() for n in (text or "").split(",") if n.strip()]


def _legs(text: str) -> tuple[int, ...]:
    """``--legs 1,4``: leg numbers separated by commas; an empty item (``1,,2``) is refused."""
    items = [x.strip() for x in text.split(",")]
    if not all(x.isascii() and x.isdigit() and len(x) == 1 for x in items):
        raise HarnessError(f"--legs {text!r}: give leg numbers 1 … 6 separated by commas (e.g. 1,4)")
    return tuple(int(x) for x in items)


def _user_errors():
    from ..plant_model.identification import FitError
    from ..plant_model.recordfile import DataFileError

    return FitError, DataFileError


def _cmd_excite(args: argparse.Namespace) -> int:
    from ..plant_model.excitation import design_excitation
    from ..plant_model.parameters import load_parameters

    out = output_file(args.out)
    params = load_parameters(args.params)
    try:
        exc = design_excitation(
            params, args.kind, _legs(args.legs), args.amplitude, args.duration, args.sample_time, args.seed
        )
    except _user_errors() as err:
        raise HarnessError(str(err)) from err
    exc.write_csv(out)
    print(
        f"{exc.kind}: legs {','.join(map(str, exc.legs))}, {len(exc.volts)} samples of {exc.sample_time:g} s "
        f"({exc.duration_s:.4g} s), peak ±{exc.amplitude:.3g} V about the bias → {out}"
    )
    for note in exc.notes:
        print(f"  note: {note}")
    return 0


def _refuse_or_force(problems: list[str], force: bool, what: str) -> None:
    """Refuse (one line naming every reason) unless ``--force``, which says what it overrides."""
    if not problems:
        return
    if not force:
        raise HarnessError(f"{what}: {'; '.join(problems)} (docs/running.md §5; --force to write it anyway)")
    for problem in problems:
        print(f"stage6dof model fit: warning (--force): {problem}", file=sys.stderr)


def _cmd_fit(args: argparse.Namespace) -> int:
    from ..plant_model.identification import fit_stage, load_record
    from ..plant_model.identification.verdict import fit_problems, record_problems
    from ..plant_model.parameters import load_parameters, write_parameter_file
    from .fit_report import write_fit_report

    out = output_file(args.out)
    report = output_file(args.report or out.with_name("fit-report.md"), "--report")
    if args.max_delay < 0:
        raise HarnessError(f"--max-delay {args.max_delay} must be >= 0 samples")
    prior_file = Path(args.params) if args.params else None
    prior = load_parameters(prior_file)
    progress = None if args.quiet else (lambda line: print(f"  {line}", file=sys.stderr, flush=True))
    try:
        records = [load_record(p, prior) for p in args.records]
        refused = [problem for r in records for problem in record_problems(r, prior)]
        _refuse_or_force(refused, args.force, "refused the records")
        fit_names = _names(args.fit) if args.fit is not None else None
        result = fit_stage(records, prior, fit_names, _names(args.fix), args.max_delay, progress=progress)
    except _user_errors() as err:
        raise HarnessError(str(err)) from err
    distrusted = fit_problems(result.noise_ratio_time, result.at_bound)
    if distrusted and not args.force:
        write_fit_report(result, report, None, prior_file)
    _refuse_or_force(distrusted, args.force, f"refused the fit (the report is in {report}; no parameter file written)")
    forced = refused + distrusted
    params = _forced(result.params, forced) if forced else result.params
    header = [
        f"fitted to {', '.join(Path(p).name for p in args.records)} (stage6dof model fit); prior: "
        f"{prior_file or 'the shipped parameter file'}",
        f"input delay: {result.delay} sample(s) = {result.delay_s:.4g} s (not a plant entry: the controllers' "
        "loop_delay_samples)",
        *(f"FORCED (--force) despite: {problem}" for problem in forced),
    ]
    write_parameter_file(params, out, header=header)
    write_fit_report(result, report, out, prior_file)
    fitted = ", ".join(result.selection.names)
    print(f"fitted {fitted}; input delay {result.delay} sample(s) → {out}, {report}{' (FORCED)' if forced else ''}")
    if result.selection.kept:
        print(f"kept at their prior values: {', '.join(result.selection.kept)} (see {report.name})")
    return 0


def _forced(params, problems: list[str]):
    """The fitted entries' notes prefixed with what ``--force`` overrode."""
    from ..plant_model.parameters import with_metadata

    mark = f"FORCED (--force) despite {len(problems)} refusal(s), see the file's header; "
    notes = {name: mark + params.notes[name] for name, src in params.sources.items() if src == "measured"}
    return with_metadata(params, notes=notes)


def _cmd_linearise(args: argparse.Namespace) -> int:
    from ..plant_model.linear_model import linear_model

    out = output_file(args.out)
    if args.step is not None and not (args.step > 0 and args.step < float("inf")):
        raise HarnessError(f"--step {args.step!r} must be a positive number of seconds")
    if out.suffix not in (".npz", ".mat"):
        raise HarnessError(f"--out {str(out)!r}: the model is written as .npz or .mat")
    model = linear_model(args.params, step_s=args.step, with_amplifier=args.with_amplifier, with_creep=args.with_creep)
    model.save(out)
    modes = ", ".join(f"{f:.1f}" for f in model.eigenfrequencies_hz())
    print(
        f"{len(model.state_names)} states, 6 inputs (V_i − V_bias), {len(model.output_names)} outputs; "
        f"continuous and discrete (step {model.step_s:g} s, {model.substeps} sub-step(s)); modes {modes} Hz → {out}"
    )
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Add ``model excite | fit | linearise`` to the ``stage6dof`` command line."""
    model = subparsers.add_parser(
        "model",
        help="your own stage: excitation, fit of the parameter file, linear model",
        description="Identify your own stage: design an excitation, fit the parameter file to recorded "
        "volts and poses, export the plant's linear model.",
    )
    sub = model.add_subparsers(dest="model_command", required=True)
    p = sub.add_parser(
        "excite",
        help="leg-voltage sequences for identification",
        description="Write leg voltages (time, V_1 … V_6; SI) that start and end at the bias, inside the "
        "amplifier's range and slew limit: steps (gains, hysteresis, creep), chirp and multisine (the modes), prbs.",
    )
    p.add_argument("--kind", required=True, choices=("steps", "chirp", "prbs", "multisine"))
    p.add_argument("--legs", default="1,2,3,4,5,6", help="legs to drive, e.g. 1,4 (default all)")
    p.add_argument("--amplitude", type=float, default=None, help="peak deviation from the bias, V (default per kind)")
    p.add_argument("--duration", type=float, default=None, help="length of the excitation, s (default per kind)")
    p.add_argument("--sample-time", type=float, default=None, help="s (default: the parameter file's sample_time)")
    p.add_argument("--params", default=None, help="parameter file with the limits (default: the shipped one)")
    p.add_argument("--seed", type=int, default=0, help="seed of the prbs shifts and the multisine phases")
    p.add_argument("--out", required=True, help="CSV file to write")
    p.set_defaults(func=_cmd_excite)

    p = sub.add_parser(
        "fit",
        help="fit the parameter file to recorded data",
        description="Fit the stiffness entries, zeta, the gains k_amp, the Bouc-Wen entries, the creep weights "
        "and an input delay to recorded time, V_1 … V_6, x_meas … z_meas (SI) CSV files; masses, inertias and "
        "geometry are taken from the prior parameter file. Writes the new file (fitted entries' source: "
        "measured) and fit-report.md.",
    )
    p.add_argument("records", nargs="+", help="recorded CSV files (e.g. from stage6dof hil play)")
    p.add_argument("--out", required=True, help="parameter file to write (e.g. my-stage.toml)")
    p.add_argument("--params", default=None, help="prior parameter file (default: the shipped one)")
    p.add_argument("--fit", default=None, help="fit exactly these entries (comma-separated; refused if not identified)")
    p.add_argument("--fix", default=None, help="keep these entries at their prior values (e.g. k_amp_4,creep_weight)")
    p.add_argument("--max-delay", type=int, default=10, help="largest input delay tried, samples (default 10)")
    p.add_argument("--report", default=None, help="report path (default: fit-report.md beside --out)")
    p.add_argument(
        "--force",
        action="store_true",
        help="write the file although the records or the fit are refused (stale, saturated, residual far above "
        "the noise, entries on their bounds); the file says so",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_fit)

    p = sub.add_parser(
        "linearise",
        help="the plant's linear model as state-space matrices",
        description="Continuous and discrete (A, B, C, D) from leg volts (about the bias) to pose and leg "
        "displacements, with state, input and output names and units (.npz or .mat).",
    )
    p.add_argument("--params", default=None, help="parameter file (default: the shipped one)")
    p.add_argument("--step", type=float, default=None, help="discrete model's step, s (default: sample_time)")
    p.add_argument("--with-amplifier", action="store_true", help="include the amplifiers' low-pass")
    p.add_argument("--with-creep", action="store_true", help="include the creep lags")
    p.add_argument("--out", required=True, help="plant.npz or plant.mat")
    p.set_defaults(func=_cmd_linearise)
