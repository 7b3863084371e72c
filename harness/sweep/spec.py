"""The sweep file: parsing, validation of every run before anything runs, expansion into runs.

A sweep file (TOML)::

    [sweep]
    name = "robustness"          # default: the file's stem
    scenarios = ["e5"]           # or scenario = "e5"; E1, E4 … E10, or "reference" + reference_csv
    duration_s = 2.0             # default: the scenario's own length
    max_steps = 100000000        # a run of more steps is refused (harness.limits)
    window_start_s = 1.0         # default: the scenario's first period (docs/interfaces.md §6)
    ramp_in_s = 0.2              # CSV/tracking references: blend in from home, scored from then on
    coupling = "gauss-seidel"    # or "jacobi"
    seed = 0                     # noise seed when neither [grid] nor [monte_carlo] varies it
    fmu_kind = "python"          # or "native": which FMUs run (stage6dof sweep --fmu-kind overrides)

    [[controllers]]
    label = "dmpc"               # names the rows (default: from type, preview, tuning)
    type = "dmpc"                # dmpc | pid
    preview = 10                 # DMPC preview samples (default: the parameter file's)
    settings = { Nc = 4 }        # fixed FMU parameters of this controller
    grid = { r_w = [0.3, 1.0, 3.0], Np = [20, 40] }     # varied FMU parameters (product)

    [[controllers]]
    type = "pid"
    tuning = "margins"           # margins | paper

    [plant]                      # fixed plant entries for every run (parameter-file names)
    creep = false

    [grid]                       # shared by every controller: plant entries and the noise seed
    plant.zeta = [0.02, 0.03]
    seed = [0, 1]

    [monte_carlo]
    samples = 4
    master_seed = 2024
    plant.k_t = "±10 %"          # see harness.sweep.draws for the distributions
    seed = { dist = "integers", low = 0, high = 1000000 }

Runs: every scenario × draw × plant/seed grid point × controller × controller grid
point. The plant varies through its ``parameter_overrides`` (realism switches through
its Boolean parameters); the controllers keep their nominal design model. Every value
— fixed, grid point and Monte Carlo draw — is validated with
:mod:`plant_model.parameters` (and the controllers' FMU parameters against their model
descriptions) before any run starts; an error names the entry, the draw and the value.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from ...controller.catalogue import scenario_number, scenario_reference
from ...controller.defaults import DMPCDefaults
from ...controller.reference_csv import load_reference_csv
from ...controller.references import ReferenceError
from ...plant_model.conventions import (
    COUPLINGS,
    FMI_VALUE_TYPES,
    FMU_KINDS,
    GAUSS_SEIDEL,
    MASTER_FMU_KINDS,
    PREVIEW_MAX,
)
from ...plant_model.conventions import fmu_dir as default_fmu_dir
from ...plant_model.parameters import PLANT_SECTIONS, ParameterError, StageParameters, load_parameters
from ..errors import HarnessError
from ..limits import DEFAULT_MAX_STEPS, max_steps_value, step_limit_problem
from ..policy import HarnessPolicy
from ..scenarios import PID_TUNINGS
from ..userfiles import check_keys, read_toml, suggestion
from .draws import Distribution, DistributionError, draw_rng, parse_distribution

__all__ = [
    "SweepError",
    "ControllerSpec",
    "RunInputs",
    "SweepSpec",
    "load_sweep",
    "parse_sweep",
    "PLANT_SWITCHES",
]

PLANT_SWITCHES = ("hysteresis", "creep", "amplifier", "noise", "quantisation", "misalignment")
CONTROLLER_FMUS = {"dmpc": "DMPC.fmu", "pid": "PID.fmu"}
RESERVED = {
    "sample_time": "the communication step sets it",
    "preview_samples": "use the controller's 'preview' key",
    "tuning": "use the controller's 'tuning' key",
}
SCORED_SCENARIOS = (1, 4, 5, 6, 7, 8, 9, 10)  # E2 is open loop, E3 a staircase: no max error to sweep
ID_VERSION = 1


class SweepError(HarnessError):
    """A sweep file that cannot run (the message names the entry and the value)."""


@dataclass(frozen=True)
class ControllerSpec:
    """One ``[[controllers]]`` entry."""

    label: str
    type: str
    preview: int
    tuning: str | None
    settings: tuple[tuple[str, Any], ...] = ()
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()


@dataclass(frozen=True)
class RunInputs:
    """Everything that defines one run (picklable: sent to the worker processes)."""

    index: int
    run_id: str
    scenario: str
    reference_csv: str | None
    duration_s: float
    window_start_s: float
    coupling: str
    controller: str
    controller_type: str
    preview: int
    tuning: str | None
    controller_params: tuple[tuple[str, Any], ...]
    plant: tuple[tuple[str, Any], ...]
    seed: int
    draw: int | None
    max_steps: int = DEFAULT_MAX_STEPS  # the run's step limit (not part of its identity)
    ramp_in_s: float = 0.0
    fmu_kind: str = "python"  # which FMUs (part of the identity unless "python")


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: its settings and the expanded list of runs."""

    name: str
    source: str
    fmu_dir: Path
    scenarios: tuple[str, ...]
    controllers: tuple[ControllerSpec, ...]
    plant_grid: tuple[str, ...]
    samples: int
    master_seed: int
    distributions: tuple[Distribution, ...]
    runs: tuple[RunInputs, ...] = field(repr=False)
    controller_columns: tuple[str, ...] = ()
    plant_columns: tuple[str, ...] = ()
    fmu_kind: str = "python"


# --- helpers ---------------------------------------------------------------------------
def _fail(msg: str) -> SweepError:
    return SweepError(msg)


def _check_keys(where: str, table: Mapping[str, Any], allowed: set[str]) -> None:
    check_keys(where, table, allowed, SweepError)


def _int(where: str, v: Any, minimum: int | None = None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise _fail(f"{where} = {v!r} must be an integer")
    if minimum is not None and v < minimum:
        raise _fail(f"{where} = {v!r} must be >= {minimum}")
    return v


def _float(where: str, v: Any) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise _fail(f"{where} = {v!r} must be a finite number")
    return float(v)


def _canonical(v: Any) -> Any:
    if isinstance(v, tuple | list):
        return [_canonical(x) for x in v]
    return v


def run_id_of(identity: Mapping[str, Any]) -> str:
    """A run's id: the first 16 hex digits of the SHA-256 of its inputs as canonical JSON."""
    text = json.dumps({k: _canonical(v) for k, v in identity.items()}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@lru_cache(maxsize=8)
def _fmu_parameters(fmu: str) -> dict[str, tuple[str, float | None, float | None]]:
    """name → (type, min, max) of an FMU's parameters (from its model description)."""
    from fmpy import read_model_description

    md = read_model_description(fmu, validate=False)
    out = {}
    for v in md.modelVariables:
        if v.causality == "parameter":
            lo = float(v.min) if v.min not in (None, "") else None
            hi = float(v.max) if v.max not in (None, "") else None
            out[v.name] = (FMI_VALUE_TYPES.get(v.type, v.type), lo, hi)
    return out


# --- plant entries ---------------------------------------------------------------------
def _plant_name(where: str, name: str, nominal: StageParameters) -> None:
    values = nominal.value_dict()
    if name not in values:
        raise _fail(f"{where}: unknown parameter {name!r}{suggestion(name, values)}")
    section = nominal.sections.get(name, "")
    if section not in PLANT_SECTIONS:
        raise _fail(
            f"{where}: {name!r} (section [{section}]) is not a plant entry; the plant FMU ignores it "
            "(vary a controller through its [[controllers]] settings/grid)"
        )


def _plant_value(where: str, name: str, value: Any, nominal: StageParameters) -> Any:
    """One plant value validated like the parameter file (returns the coerced value)."""
    if isinstance(value, list):
        value = tuple(value)
    try:
        return nominal.with_values(**{name: value}).value(name)
    except ParameterError as exc:
        raise _fail(f"{where}: {exc}") from exc


def _plant_combination(where: str, plant: Mapping[str, Any], nominal: StageParameters) -> None:
    try:
        nominal.with_values(**plant)
    except ParameterError as exc:
        raise _fail(f"{where}: {exc} (with {_fmt(plant)})") from exc


def _fmt(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k} = {v!r}" for k, v in values.items()) or "nominal values"


# --- controller parameters -------------------------------------------------------------
def _controller_value(where: str, name: str, value: Any, meta: dict) -> Any:
    if name in RESERVED:
        raise _fail(f"{where}: {name!r} cannot be set here ({RESERVED[name]})")
    if name not in meta:
        hint = suggestion(name, meta)
        raise _fail(
            f"{where}: the controller has no parameter {name!r}"
            + (hint or f"; its parameters: {', '.join(n for n in meta if n not in RESERVED)}")
        )
    kind, lo, hi = meta[name]
    if kind == "Real":
        value = _float(f"{where} {name}", value)
    elif kind == "Integer":
        value = _int(f"{where} {name}", value)
    elif kind == "Boolean":
        if not isinstance(value, bool):
            raise _fail(f"{where} {name} = {value!r} must be true or false")
    elif kind == "String" and name == "parameter_overrides":  # the controller's design model
        if not isinstance(value, str):
            raise _fail(f"{where} parameter_overrides = {value!r} must be inline TOML text")
        try:
            load_parameters(overrides=value)  # checked as the FMU will check it at initialisation
        except ParameterError as exc:
            raise _fail(f"{where} parameter_overrides: {exc}") from None
    else:
        raise _fail(f"{where}: {name!r} is a {kind} parameter, which a sweep cannot vary")
    if lo is not None and lo == hi and value != lo:  # a native FMU fixes it when it is generated
        raise _fail(f"{where} {name} = {value!r}: this FMU fixes {name} at {lo:g} (a native FMU: generate another)")
    if lo is not None and value < lo:
        raise _fail(f"{where} {name} = {value!r} is below its minimum {lo:g}")
    if hi is not None and value > hi:
        raise _fail(f"{where} {name} = {value!r} is above its maximum {hi:g}")
    return value


def _controller_combination(where: str, params: Mapping[str, Any], nominal: StageParameters) -> None:
    """Cross checks the controller FMU does at initialisation (Nc ≤ Np, u_min < u_max …)."""
    shared = {k: v for k, v in params.items() if k in nominal.value_dict()}
    try:
        nominal.with_values(**shared)
    except ParameterError as exc:
        raise _fail(f"{where}: {exc}") from exc
    lo, hi = params.get("u_min", nominal.actuator.V_min), params.get("u_max", nominal.actuator.V_max)
    if not lo < hi:
        raise _fail(f"{where}: u_min = {lo!r} must be below u_max = {hi!r}")


def _parse_controller(i: int, entry: Any, nominal: StageParameters, fmu_dir: Path) -> tuple[ControllerSpec, dict]:
    where = f"[[controllers]] #{i + 1}"
    if not isinstance(entry, Mapping):
        raise _fail(f"{where} must be a table, got {entry!r}")
    _check_keys(where, entry, {"label", "type", "preview", "tuning", "settings", "grid"})
    kind = entry.get("type")
    if kind not in CONTROLLER_FMUS:
        raise _fail(f"{where}: type = {kind!r} is not one of {', '.join(CONTROLLER_FMUS)}")
    fmu = Path(fmu_dir) / CONTROLLER_FMUS[kind]
    if not fmu.is_file():
        raise _fail(f"{where}: {fmu} does not exist (build the FMUs: python -m stage6dof.fmus.build)")
    meta = _fmu_parameters(str(fmu))
    if kind == "dmpc":
        if "tuning" in entry:
            raise _fail(f"{where}: 'tuning' is a PID key (type = 'dmpc')")
        default = HarnessPolicy.of(nominal).harness_preview_samples
        preview = _int(f"{where} preview", entry.get("preview", default), 0)
        if preview > PREVIEW_MAX:
            raise _fail(f"{where} preview = {preview} is above the DMPC's maximum {PREVIEW_MAX}")
        tuning = None
    else:
        if entry.get("preview", 0) != 0:
            raise _fail(f"{where}: preview = {entry['preview']!r}: only the DMPC takes a preview (PID: 0)")
        preview = 0
        tuning = entry.get("tuning", "margins")
        if tuning not in PID_TUNINGS:
            raise _fail(f"{where}: tuning = {tuning!r} is not one of {', '.join(PID_TUNINGS)}")
    settings = entry.get("settings", {})
    grid = entry.get("grid", {})
    for key, table in (("settings", settings), ("grid", grid)):
        if not isinstance(table, Mapping):
            raise _fail(f"{where}: {key} must be a table, got {table!r}")
    fixed = {k: _controller_value(f"{where} settings", k, v, meta) for k, v in settings.items()}
    axes: list[tuple[str, tuple[Any, ...]]] = []
    for k, values in grid.items():
        if k in fixed:
            raise _fail(f"{where}: {k!r} is both in settings and in grid")
        if not isinstance(values, list) or not values:
            raise _fail(f"{where} grid {k} = {values!r} must be a non-empty list of values")
        axes.append((k, tuple(_controller_value(f"{where} grid", k, v, meta) for v in values)))
    default = f"dmpc-preview{preview}" if kind == "dmpc" else f"pid-{tuning}"
    label = entry.get("label", default)
    if not isinstance(label, str) or not label.strip() or "," in label or "\n" in label:
        raise _fail(f"{where}: label = {label!r} must be a non-empty name without commas")
    spec = ControllerSpec(label, kind, preview, tuning, tuple(fixed.items()), tuple(axes))
    return spec, meta


# --- the whole file --------------------------------------------------------------------
def load_sweep(
    path: str | Path, fmu_dir: str | Path | None = None, max_steps: int | None = None, fmu_kind: str | None = None
) -> SweepSpec:
    """Read and validate a sweep file (see the module docstring); raises :class:`SweepError`.

    ``max_steps`` (``stage6dof sweep --max-steps``) replaces the file's ``[sweep] max_steps``,
    ``fmu_kind`` (``--fmu-kind``) its ``[sweep] fmu_kind``.
    """
    file = Path(path)
    doc = read_toml(file, "sweep file", SweepError)
    return parse_sweep(
        doc,
        origin=str(file),
        base_dir=file.parent,
        default_name=file.stem,
        fmu_dir=fmu_dir,
        max_steps=max_steps,
        fmu_kind=fmu_kind,
    )


def parse_sweep(
    doc: Mapping[str, Any],
    origin: str = "<sweep>",
    base_dir: Path | None = None,
    default_name: str = "sweep",
    fmu_dir: str | Path | None = None,
    nominal: StageParameters | None = None,
    max_steps: int | None = None,
    fmu_kind: str | None = None,
) -> SweepSpec:
    """Validate a parsed sweep document and expand it into runs (``max_steps``, ``fmu_kind``: :func:`load_sweep`)."""
    try:
        fmu = Path(fmu_dir) if fmu_dir is not None else default_fmu_dir()
        given = {k: v for k, v in (("max_steps", max_steps), ("fmu_kind", fmu_kind)) if v is not None}
        if given:
            sweep = doc.get("sweep", {})
            doc = {**doc, "sweep": {**sweep, **given} if isinstance(sweep, Mapping) else sweep}
        return _parse(doc, origin, base_dir or Path.cwd(), default_name, fmu, nominal or load_parameters())
    except SweepError as exc:
        raise SweepError(f"{origin}: {exc}") from None


@dataclass(frozen=True)
class _Header:
    """The ``[sweep]`` table, checked."""

    name: str
    scenarios: tuple[tuple[str, Any], ...]  # (canonical name, reference)
    reference_csv: str | None
    duration_s: float | None
    window_start_s: float | None
    coupling: str
    seed: int
    max_steps: int
    ramp_in_s: float = 0.0
    fmu_kind: str = "python"


HEADER_KEYS = {
    "name",
    "scenario",
    "scenarios",
    "duration_s",
    "window_start_s",
    "coupling",
    "seed",
    "reference_csv",
    "max_steps",
    "ramp_in_s",
    "fmu_kind",
}


def _parse_header(sw: Any, base: Path, default_name: str, nominal: StageParameters) -> _Header:
    if not isinstance(sw, Mapping):
        raise _fail(f"[sweep] must be a table, got {sw!r}")
    _check_keys("[sweep]", sw, HEADER_KEYS)
    name = sw.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise _fail(f"[sweep] name = {name!r} must be a non-empty string")
    max_steps = sw.get("max_steps", DEFAULT_MAX_STEPS)
    if problem := max_steps_value(max_steps):
        raise _fail(f"[sweep] {problem}")
    scenarios, ref_csv = _parse_scenarios(sw, base, nominal, max_steps * DMPCDefaults.of(nominal).sample_time)
    duration = _float("[sweep] duration_s", sw["duration_s"]) if "duration_s" in sw else None
    if duration is not None and duration <= 0:
        raise _fail(f"[sweep] duration_s = {duration!r} must be > 0")
    window = _float("[sweep] window_start_s", sw["window_start_s"]) if "window_start_s" in sw else None
    if window is not None and window < 0:
        raise _fail(f"[sweep] window_start_s = {window!r} must be >= 0")
    coupling = sw.get("coupling", GAUSS_SEIDEL)
    if coupling not in COUPLINGS:
        raise _fail(f"[sweep] coupling = {coupling!r} is not one of {', '.join(COUPLINGS)}")
    seed = _int("[sweep] seed", sw.get("seed", 0), 0)
    ramp = _float("[sweep] ramp_in_s", sw["ramp_in_s"]) if "ramp_in_s" in sw else 0.0
    if ramp < 0:
        raise _fail(f"[sweep] ramp_in_s = {ramp!r} must be >= 0")
    if ramp and (bad := [c for c, ref in scenarios if ref.kind != "tracking"]):
        raise _fail(
            f"[sweep] ramp_in_s = {ramp!r}: only for tracking references (a CSV reference, E4, E5, E7 … E10), "
            f"not {bad[0]}"
        )
    kind = sw.get("fmu_kind", "python")
    if kind not in MASTER_FMU_KINDS:
        raise _fail(f"[sweep] fmu_kind = {kind!r} is not one of {', '.join(MASTER_FMU_KINDS)}")
    return _Header(name, tuple(scenarios), ref_csv, duration, window, coupling, seed, max_steps, ramp, kind)


def _parse_scenarios(
    sw: Mapping[str, Any], base: Path, nominal: StageParameters, max_duration_s: float
) -> tuple[list[tuple[str, Any]], str | None]:
    """``scenario``/``scenarios`` → (canonical name, reference); a CSV's last time bounded (harness.limits)."""
    if "scenario" in sw and "scenarios" in sw:
        raise _fail("[sweep]: give 'scenario' or 'scenarios', not both")
    scen = sw.get("scenarios", [sw["scenario"]] if "scenario" in sw else None)
    if not isinstance(scen, list) or not scen:
        raise _fail("[sweep]: scenarios = [...] (or scenario = 'e5') is required")
    scenarios: list[tuple[str, Any]] = []
    ref_csv = None
    for s in scen:
        if s == "reference":
            if not isinstance(sw.get("reference_csv"), str):
                raise _fail(
                    f"[sweep]: scenario 'reference' needs reference_csv = 'file.csv' (got {sw.get('reference_csv')!r})"
                )
            ref_csv = str((base / sw["reference_csv"]).resolve())
            try:
                scenarios.append(("reference", load_reference_csv(ref_csv, nominal, max_duration_s=max_duration_s)))
            except (ReferenceError, OSError) as exc:
                raise _fail(f"[sweep] reference_csv: {exc}") from exc
            continue
        try:
            n = scenario_number(s)
        except ReferenceError as exc:
            raise _fail(f"[sweep] scenarios: {exc}") from exc
        if n not in SCORED_SCENARIOS:
            raise _fail(f"[sweep] scenarios: {s!r} (E{n}) has no tracking error to sweep; use E1 or E4 … E10")
        scenarios.append((f"e{n}", scenario_reference(n, nominal)))
    if len({c for c, _ in scenarios}) != len(scenarios):
        raise _fail(f"[sweep] scenarios = {scen!r} names a scenario twice")
    if ref_csv is None and "reference_csv" in sw:
        raise _fail("[sweep] reference_csv is given but no scenario is 'reference'")
    return scenarios, ref_csv


def _parse_controllers(entries: Any, nominal: StageParameters, fmu_dir: Path) -> list[ControllerSpec]:
    if not isinstance(entries, list) or not entries:
        raise _fail("at least one [[controllers]] entry is required")
    controllers = [_parse_controller(i, e, nominal, fmu_dir)[0] for i, e in enumerate(entries)]
    labels = [c.label for c in controllers]
    if dup := sorted({x for x in labels if labels.count(x) > 1}):
        raise _fail(f"[[controllers]]: label {dup[0]!r} is used twice (give each a distinct 'label')")
    return controllers


def _parse_plant_grid(doc: Mapping[str, Any], nominal: StageParameters) -> tuple[dict, list, tuple[int, ...] | None]:
    """``[plant]`` (fixed values), ``[grid]`` plant axes and seeds."""
    fixed_raw = doc.get("plant", {})
    if not isinstance(fixed_raw, Mapping):
        raise _fail(f"[plant] must be a table, got {fixed_raw!r}")
    fixed: dict[str, Any] = {}
    for k, v in fixed_raw.items():
        _plant_name("[plant]", k, nominal)
        fixed[k] = _plant_value(f"[plant] {k}", k, v, nominal)
    grid = doc.get("grid", {})
    if not isinstance(grid, Mapping):
        raise _fail(f"[grid] must be a table, got {grid!r}")
    _check_keys("[grid]", grid, {"plant", "seed"})
    axes: list[tuple[str, tuple[Any, ...]]] = []
    grid_plant = grid.get("plant", {})
    if not isinstance(grid_plant, Mapping):
        raise _fail(f"[grid] plant = {grid_plant!r} must be a table of plant entries (plant.NAME = [...])")
    for k, values in grid_plant.items():
        _plant_name("[grid] plant", k, nominal)
        if k in fixed:
            raise _fail(f"[grid] plant.{k}: {k!r} is also fixed in [plant]")
        if not isinstance(values, list) or not values:
            raise _fail(f"[grid] plant.{k} = {values!r} must be a non-empty list of values")
        axes.append((k, tuple(_plant_value(f"[grid] plant.{k}", k, v, nominal) for v in values)))
    seeds: tuple[int, ...] | None = None
    if "seed" in grid:
        if not isinstance(grid["seed"], list) or not grid["seed"]:
            raise _fail(f"[grid] seed = {grid['seed']!r} must be a non-empty list of integers")
        seeds = tuple(_int("[grid] seed", s, 0) for s in grid["seed"])
    return fixed, axes, seeds


def _parse_monte_carlo(
    mc: Any, taken: set[str], seed_grid: bool, nominal: StageParameters
) -> tuple[int, int, list[Distribution]]:
    if not isinstance(mc, Mapping):
        raise _fail(f"[monte_carlo] must be a table, got {mc!r}")
    _check_keys("[monte_carlo]", mc, {"samples", "master_seed", "plant", "seed"})
    samples = _int("[monte_carlo] samples", mc.get("samples", 0), 0)
    master_seed = _int("[monte_carlo] master_seed", mc.get("master_seed", 0), 0)
    dists: list[Distribution] = []
    nominal_values = nominal.value_dict()
    try:
        mc_plant = mc.get("plant", {})
        if not isinstance(mc_plant, Mapping):
            raise _fail(f"[monte_carlo] plant = {mc_plant!r} must be a table of plant entries (plant.NAME = ...)")
        for k, entry in mc_plant.items():
            _plant_name("[monte_carlo] plant", k, nominal)
            if k in taken:
                raise _fail(f"[monte_carlo] plant.{k}: {k!r} is also set in [plant] or [grid]")
            dists.append(parse_distribution(f"plant.{k}", entry, nominal_values[k]))
        if "seed" in mc:
            if seed_grid:
                raise _fail("[monte_carlo] seed: the noise seed is also varied in [grid]")
            dists.append(parse_distribution("seed", mc["seed"], None))
    except DistributionError as exc:
        raise _fail(str(exc)) from exc
    if dists and samples == 0:
        raise _fail("[monte_carlo]: distributions are given but samples = 0")
    if samples and not dists:
        raise _fail(f"[monte_carlo] samples = {samples}: no distribution to draw from (plant.NAME = ... or seed)")
    return samples, master_seed, dists


def _draws(
    samples: int, master_seed: int, dists: list[Distribution], nominal: StageParameters
) -> list[tuple[int | None, dict[str, Any], int | None]]:
    """(draw, plant values, seed) per draw, every value validated with the parameter file."""
    if not samples:
        return [(None, {}, None)]
    out = []
    for d in range(samples):
        plant: dict[str, Any] = {}
        seed = None
        for dist in dists:
            value = dist.sample(draw_rng(master_seed, d, dist.target))
            if dist.target == "seed":
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise _fail(f"[monte_carlo] seed, draw {d}: {value!r} is not a non-negative integer seed")
                seed = value
            else:
                name = dist.target.split(".", 1)[1]
                plant[name] = _plant_value(f"[monte_carlo] {dist.target} ({dist.kind}), draw {d}", name, value, nominal)
        out.append((d, plant, seed))
    return out


def _controller_points(controllers: list[ControllerSpec], nominal: StageParameters) -> list[tuple[Any, dict]]:
    points = []
    for ctrl in controllers:
        names = [k for k, _ in ctrl.grid]
        for values in itertools.product(*[v for _, v in ctrl.grid]):
            params = {**dict(ctrl.settings), **dict(zip(names, values, strict=True))}
            _controller_combination(f"[[controllers]] {ctrl.label!r} ({_fmt(params)})", params, nominal)
            points.append((ctrl, params))
    return points


def _parse(
    doc: Mapping[str, Any], origin: str, base: Path, default_name: str, fmu_dir: Path, nominal: StageParameters
) -> SweepSpec:
    _check_keys("", doc, {"sweep", "controllers", "plant", "grid", "monte_carlo"})
    head = _parse_header(doc.get("sweep", {}), base, default_name, nominal)
    controllers = _parse_controllers(doc.get("controllers"), nominal, fmu_dir / FMU_KINDS[head.fmu_kind])
    plant_fixed, plant_axes, seed_grid = _parse_plant_grid(doc, nominal)
    samples, master_seed, dists = _parse_monte_carlo(
        doc.get("monte_carlo", {}), set(plant_fixed) | {k for k, _ in plant_axes}, seed_grid is not None, nominal
    )
    plant_points = [
        dict(zip([k for k, _ in plant_axes], p, strict=True)) for p in itertools.product(*[v for _, v in plant_axes])
    ]
    runs = _RunList(head, _file_hash(head.reference_csv))
    runs.expand(
        _draws(samples, master_seed, dists, nominal),
        plant_fixed,
        plant_points,
        list(seed_grid) if seed_grid is not None else [None],
        _controller_points(controllers, nominal),
        nominal,
    )
    ctrl_cols: list[str] = []
    for ctrl in controllers:
        for k in [k for k, _ in ctrl.settings] + [k for k, _ in ctrl.grid]:
            if k not in ctrl_cols:
                ctrl_cols.append(k)
    plant_cols = [*plant_fixed, *(k for k, _ in plant_axes), *(d.target[6:] for d in dists if d.target != "seed")]
    return SweepSpec(
        head.name,
        origin,
        fmu_dir,
        tuple(c for c, _ in head.scenarios),
        tuple(controllers),
        tuple(k for k, _ in plant_axes),
        samples,
        master_seed,
        tuple(dists),
        tuple(runs.runs),
        tuple(ctrl_cols),
        tuple(plant_cols),
        head.fmu_kind,
    )


def _identity_extras(head: _Header) -> dict[str, Any]:
    """A run's identity items that are set only when not their default: the runs without keep their ids."""
    extras = {"ramp_in_s": head.ramp_in_s, "fmu_kind": head.fmu_kind if head.fmu_kind != "python" else None}
    return {k: v for k, v in extras.items() if v}


def _scenario_times(head: _Header, scen_name: str, reference: Any, nominal: StageParameters) -> tuple[float, float]:
    """A scenario's run duration and error-window start, checked against the step limit and the ramp-in."""
    dur = head.duration_s if head.duration_s is not None else float(reference.duration_s)
    what = "[sweep] duration_s =" if head.duration_s is not None else f"the duration of {scen_name}:"
    if problem := step_limit_problem(dur, DMPCDefaults.of(nominal).sample_time, head.max_steps, what):
        raise _fail(problem)
    win = head.window_start_s if head.window_start_s is not None else float(reference.period_s or 0.0)
    if win >= dur:
        raise _fail(f"[sweep] window_start_s = {win:g} s leaves no error window in a {dur:g} s run of {scen_name}")
    if head.ramp_in_s >= dur:
        raise _fail(
            f"[sweep] ramp_in_s = {head.ramp_in_s:g} s leaves no error window in a {dur:g} s run of {scen_name}"
        )
    return dur, win


@dataclass
class _RunList:
    """The runs of a sweep in order (scenario, draw, plant grid point, seed, controller point), each distinct."""

    head: _Header
    ref_hash: str | None
    runs: list[RunInputs] = field(default_factory=list)
    seen: dict[str, int] = field(default_factory=dict)

    def expand(
        self,
        draws: list[tuple[int | None, dict[str, Any], int | None]],
        plant_fixed: dict[str, Any],
        plant_points: list[dict[str, Any]],
        seeds: list[int | None],
        ctrl_points: list[tuple[Any, dict]],
        nominal: StageParameters,
    ) -> None:
        head, checked = self.head, set()
        for scen_name, reference in head.scenarios:
            dur, win = _scenario_times(head, scen_name, reference, nominal)
            csv = head.reference_csv if scen_name == "reference" else None
            for d, plant_d, seed_d in draws:
                for point in plant_points:
                    plant = {**plant_fixed, **point, **plant_d}
                    key = json.dumps({k: _canonical(v) for k, v in plant.items()}, sort_keys=True)
                    if key not in checked:
                        where = "plant" + (f", draw {d}" if d is not None else "")
                        where += f", grid {_fmt(point)}" if point else ""
                        _plant_combination(where, plant, nominal)
                        checked.add(key)
                    for s in seeds:
                        seed = seed_d if seed_d is not None else (s if s is not None else head.seed)
                        for ctrl, params in ctrl_points:
                            self.add(scen_name, csv, dur, win, ctrl, params, plant, int(seed), d)

    def add(
        self,
        scen_name: str,
        csv: str | None,
        dur: float,
        win: float,
        ctrl: ControllerSpec,
        params: dict[str, Any],
        plant: dict[str, Any],
        seed: int,
        draw: int | None,
    ) -> None:
        head = self.head
        identity = {
            "v": ID_VERSION,
            "scenario": scen_name,
            "reference_csv": self.ref_hash if csv else None,
            "duration_s": dur,
            "window_start_s": win,
            "coupling": head.coupling,
            "controller": ctrl.type,
            "preview": ctrl.preview,
            "tuning": ctrl.tuning,
            "controller_params": dict(sorted(params.items())),
            "plant": dict(sorted(plant.items())),
            "seed": seed,
        }
        identity.update(_identity_extras(head))
        rid = run_id_of(identity)
        if rid in self.seen:
            raise _fail(
                f"run {len(self.runs)} ({ctrl.label}, {_fmt(plant)}, seed {seed}) is the same run as "
                f"run {self.seen[rid]}: every run must differ (vary the seed or the draws)"
            )
        self.seen[rid] = len(self.runs)
        self.runs.append(
            RunInputs(
                len(self.runs),
                rid,
                scen_name,
                csv,
                dur,
                win,
                head.coupling,
                ctrl.label,
                ctrl.type,
                ctrl.preview,
                ctrl.tuning,
                tuple(sorted(params.items())),
                tuple(sorted(plant.items())),
                seed,
                draw,
                head.max_steps,
                head.ramp_in_s,
                head.fmu_kind,
            )
        )


def _file_hash(path: str | None) -> str | None:
    return None if path is None else hashlib.sha256(Path(path).read_bytes()).hexdigest()
