"""Fitting a parameter file to a stage's recorded volts and poses (``stage6dof model fit``).

The steps (docs/model.md §2-§4; the entries and their identifiability: :mod:`.selection`):

1. the records are checked (:mod:`.records`) and the request against them: a leg that is
   never driven, no voltage reversal for the Bouc-Wen entries — refused naming it;
2. the input delay: the whole number of samples of least time-domain cost at the prior
   (:func:`.time_fit.scan_delay`);
3. identifiability at the prior: a stiffness entry or ζ is fitted only where a mode below
   the data's Nyquist frequency depends on it and the frequency-domain Jacobian fixes it;
   gains, Bouc-Wen entries and creep weights by the time-domain Jacobian; a creep lag only
   when the longest record lasts :data:`CREEP_RECORD_FACTOR` × its time constant;
4. ``rounds`` times: the structure in the frequency domain (:mod:`.linear_fit`), then
   hysteresis, creep and the gains in the time domain (:mod:`.time_fit`), each with the
   other's latest values; then the delay again (one more round if it moved);
5. the fitted file: the prior with the fitted entries replaced, each marked ``measured``
   with a note giving its 1σ.

Masses, inertias, geometry, k_jz, the PEAs' k_pzt, d_e, the amplifier and the sensors are
taken as given (the prior file). The input delay is not a plant entry: the report gives it
(the controllers take it as ``loop_delay_samples``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..dynamics import StageDynamics
from ..parameters import StageParameters, with_metadata
from .blas import single_threaded
from .forward import PeaPath, hysteretic_drive
from .linear_fit import (
    BAND_LOW_HZ,
    MIN_BAND_FRACTION,
    StructureProblem,
    band_fraction,
    fit_structure,
    relative_std,
    scan_delay_frequency,
)
from .records import Record
from .selection import (
    MAX_CREEP_REL_STD,
    MAX_REL_STD,
    MIN_MODE_SENSITIVITY,
    NYQUIST_FRACTION,
    FitError,
    Selection,
    check_excitation,
    mode_sensitivity,
    select,
)
from .time_fit import TimeProblem, fit_time, scan_delay, std_names, uncertainty

__all__ = ["FitResult", "fit_stage", "CREEP_RECORD_FACTOR"]

CREEP_RECORD_FACTOR = 2.0
ROUGH_TOLERANCE = 1e-4  # the rounds before the last: their values are starting points
NOISE_VARIANCE_FD = 0.5  # a DFT bin of weighted noise: variance 1/2 in each of Re, Im


@dataclass
class FitResult:
    """The fit: the new parameter set, what was fitted and kept (and why), 1σ, delay, residual levels."""

    prior: StageParameters
    params: StageParameters
    records: list[Record]
    selection: Selection
    band_records: list[int]
    delay: int
    delay_costs: np.ndarray
    rel_std: dict[str, float] = field(default_factory=dict)
    noise_ratio_frequency: float | None = None
    noise_ratio_time: float | None = None
    evaluations: int = 0
    log: list[str] = field(default_factory=list)
    at_bound: list[str] = field(default_factory=list)  # entries on a bound of the search in the last round

    @property
    def step_s(self) -> float:
        return self.records[0].step_s

    @property
    def nyquist_hz(self) -> float:
        return 0.5 / self.step_s

    @property
    def delay_s(self) -> float:
        return self.delay * self.step_s


def _bw(p: StageParameters) -> tuple[float, float, float] | None:
    v = p.value_dict()
    return (v["bw_alpha"], v["bw_beta"], v["bw_gamma"]) if v["hysteresis"] else None


def _check_rates(records: Sequence[Record]) -> None:
    steps = {r.step_s for r in records}
    if max(steps) - min(steps) > 1e-9 * max(steps):
        listing = ", ".join(f"{r.name} ({r.step_s:g} s)" for r in records)
        raise FitError(f"the records are sampled at different rates ({listing}): fit them separately")


def _structure_problem(records, paths, params, names, delay, sel, band_high_hz=None) -> StructureProblem:
    drives = [hysteretic_drive(path, params, _bw(params)) for path in paths]
    return StructureProblem(records, paths, drives, params, names, delay, sel.gains(), band_high_hz)


def _check_structure(sel: Selection, records, paths, prior: StageParameters, delay: int) -> None:
    """Keep (or refuse) the structure entries no mode below Nyquist fixes, or the Jacobian cannot.

    ``records``/``paths``: those that excite the frequency-domain fit's band.
    """
    names = sel.structure()
    if not names:
        return
    if not records:
        for name in names:
            sel.drop(
                name,
                f"no record carries {MIN_BAND_FRACTION:.0%} of its voltage variance above {BAND_LOW_HZ:g} Hz "
                "(record a multisine, chirp or prbs excitation)",
            )
        return
    nyquist = 0.5 / records[0].step_s
    modes = StageDynamics(prior).mode_frequencies_hz
    below = modes < NYQUIST_FRACTION * nyquist
    sens = mode_sensitivity(prior, names)
    for name in names:
        if name == "zeta" and not below.any():
            sel.drop(name, f"no mode lies below the data's Nyquist frequency {nyquist:g} Hz")
        elif name != "zeta" and not (np.abs(sens[name][below]) >= MIN_MODE_SENSITIVITY).any():
            above = modes[np.abs(sens[name]) >= MIN_MODE_SENSITIVITY]
            listing = ", ".join(f"{f:.0f}" for f in above)
            where = f"; the modes it moves ({listing} Hz) lie above it" if above.size else ""
            sel.drop(
                name,
                f"no mode below the data's Nyquist frequency {nyquist:g} Hz moves by {MIN_MODE_SENSITIVITY:.0%} "
                f"per 100 % of it{where}",
            )
    names = sel.structure()
    if names:
        problem = _structure_problem(records, paths, prior, names, delay, sel)
        std = relative_std(problem.jacobian(np.zeros(len(names))), NOISE_VARIANCE_FD)
        for name, s in zip(names, std, strict=True):
            if not s <= MAX_REL_STD:
                sel.drop(name, f"the data fix it only to ±{s:.1%} (1σ; {MAX_REL_STD:.0%} needed)")


def _check_time(sel: Selection, records, paths, prior: StageParameters, delay: int) -> None:
    """Creep lags longer than the records, and any gain or weight the Jacobian cannot fix (given the
    prior's Bouc-Wen coefficients; those are checked by the reversals, :func:`.selection.check_excitation`)."""
    v = prior.value_dict()
    longest = max(r.duration_s for r in records)
    for lag in sel.creep():
        tau = v["creep_tau"][lag]
        if longest < CREEP_RECORD_FACTOR * tau:
            sel.drop(
                f"creep_weight_{lag + 1}",
                f"its time constant {tau:g} s needs records of {CREEP_RECORD_FACTOR * tau:g} s; the longest lasts "
                f"{longest:.3g} s",
            )
    problem = TimeProblem(records, paths, prior, delay, sel.gains(), sel.creep(), sel.bouc_wen())
    x = np.zeros(3)
    k, w = problem.inner(problem.basis_matrix(x))
    std, _ = uncertainty(problem, x, k, w, s2=1.0, bw=False)  # the Bouc-Wen entries: by the reversals
    for name, s in std_names(problem, std, k, w, bw=False).items():
        limit = MAX_CREEP_REL_STD if name.startswith("creep") else MAX_REL_STD
        if not s <= limit:
            sel.drop(name, f"the data fix it only to ±{s:.1%} (1σ; {limit:.0%} needed)")


def _apply_time(params: StageParameters, fit) -> StageParameters:
    values = {"k_amp": tuple(float(k) for k in fit.k_amp)}
    if fit.bw is not None:
        values.update(bw_alpha=fit.bw[0], bw_beta=fit.bw[1], bw_gamma=fit.bw[2])
    if fit.weights.size:
        values["creep_weight"] = tuple(float(x) for x in fit.weights)
    return params.with_values(**values)


def _round(result: FitResult, paths, say: Callable[[str], None], final: bool) -> None:
    """One structure fit, then one time-domain fit; a round before the last stops early (ftol 1e-4)."""
    tol = 1e-8 if final else ROUGH_TOLERANCE
    sel, params = result.selection, result.params
    result.at_bound = []
    if sel.structure():
        band = result.band_records
        recs, bpaths = [result.records[i] for i in band], [paths[i] for i in band]
        problem = _structure_problem(recs, bpaths, params, sel.structure(), result.delay, sel)
        sfit = fit_structure(problem, tol)
        params = params.with_values(**sfit.values)
        result.rel_std.update(sfit.rel_std)
        result.noise_ratio_frequency, result.evaluations = sfit.noise_ratio, result.evaluations + sfit.nfev
        say(f"structure: {', '.join(f'{n} = {v:.6g}' for n, v in sfit.values.items())} ({sfit.nfev} evaluations)")
        result.at_bound += list(sfit.at_bound)
        for name in sfit.at_bound:
            say(f"warning: {name} ended on a bound of the search: the model may not describe these data")
    tp = TimeProblem(result.records, paths, params, result.delay, sel.gains(), sel.creep(), sel.bouc_wen())
    tfit = fit_time(tp, tol, with_std=final)
    result.params = _apply_time(params, tfit)
    result.rel_std.update(tfit.rel_std)
    result.noise_ratio_time, result.evaluations = tfit.noise_ratio, result.evaluations + tfit.nfev
    say(f"hysteresis, creep, gains: RMS residual {tfit.noise_ratio:.3g} × noise ({tfit.nfev} evaluations)")
    result.at_bound += list(tfit.at_bound)
    for name in tfit.at_bound:
        say(f"warning: {name} ended on a bound of the search: the model may not describe these data")


def fit_stage(
    records: Sequence[Record],
    prior: StageParameters,
    fit: Iterable[str] | None = None,
    fix: Iterable[str] = (),
    max_delay: int = 10,
    rounds: int = 2,
    progress: Callable[[str], None] | None = None,
) -> FitResult:
    """Fit ``prior``'s identifiable entries to ``records`` (module docstring); the result's ``params``."""
    if not records:
        raise FitError("no record to fit")
    with single_threaded():
        return _fit(list(records), prior, fit, fix, max_delay, rounds, progress)


def _fit(records, prior, fit, fix, max_delay, rounds, progress) -> FitResult:
    if not records:
        raise FitError("no record to fit")
    _check_rates(records)
    log: list[str] = []

    def say(text: str) -> None:
        log.append(text)
        if progress is not None:
            progress(text)

    sel = select(prior, fit, fix)
    check_excitation(records, sel)
    paths = [PeaPath.of(r, prior) for r in records]
    band = [i for i, r in enumerate(records) if band_fraction(r) >= MIN_BAND_FRACTION]
    result = FitResult(prior, prior, records, sel, band, 0, np.zeros(0), log=log)
    result.delay, result.delay_costs = _scan_delay(result, paths, sel, max_delay, quasi_static=True)
    say(f"input delay: {result.delay} sample(s) ({result.delay_s:.3g} s)")
    _check_structure(sel, [records[i] for i in band], [paths[i] for i in band], prior, result.delay)
    _check_time(sel, records, paths, prior, result.delay)
    for name, why in sel.kept.items():
        say(f"kept {name}: {why}")
    for k in range(rounds + 1):
        if k == rounds:
            new_delay, costs = _scan_delay(result, paths, sel, max_delay)
            if new_delay == result.delay:
                result.delay_costs = costs
                break
            say(f"input delay moved to {new_delay} sample(s): one more round")
            result.delay, result.delay_costs = new_delay, costs
        _round(result, paths, say, final=k >= rounds - 1)
    result.params = _mark_measured(result)
    return result


def _scan_delay(
    result: FitResult, paths, sel: Selection, max_delay: int, quasi_static: bool = False
) -> tuple[int, np.ndarray]:
    """The delay at the current values: in the frequency domain where a record excites the band
    (``quasi_static``: below half the first mode, before the structure is fitted)."""
    if result.band_records:
        recs = [result.records[i] for i in result.band_records]
        high = 0.5 * StageDynamics(result.params).mode_frequencies_hz[0] if quasi_static else None
        bpaths = [paths[i] for i in result.band_records]
        problem = _structure_problem(recs, bpaths, result.params, [], 0, sel, high)
        return scan_delay_frequency(problem, max_delay)
    tp = TimeProblem(result.records, paths, result.params, 0, sel.gains(), [], False)
    return scan_delay(tp, max_delay)


def _mark_measured(result: FitResult) -> StageParameters:
    """The fitted entries' source ``measured``, their note the 1σ and the prior value."""
    sel, prior = result.selection, result.prior.value_dict()
    names = [r.name for r in result.records]
    origin = f"stage6dof model fit, {len(names)} record(s)"
    sources, notes = {}, {}
    for name in sel.structure() + [n for n in ("bw_alpha", "bw_beta", "bw_gamma") if n in sel.names]:
        sources[name] = "measured"
        notes[name] = f"{origin}: ±{result.rel_std.get(name, float('nan')):.2%} (1σ); prior {prior[name]:.6g}"
    for vector, prefix, picks in (("k_amp", "k_amp_", sel.gains()), ("creep_weight", "creep_weight_", sel.creep())):
        if picks:
            sources[vector] = "measured"
            parts = [f"{i + 1}: ±{result.rel_std.get(f'{prefix}{i + 1}', float('nan')):.2%}" for i in picks]
            kept = [str(i + 1) for i in range(len(prior[vector])) if i not in picks]
            rest = f"; kept from the prior: {', '.join(kept)}" if kept else ""
            notes[vector] = f"{origin}: 1σ {', '.join(parts)}{rest}"
    return with_metadata(result.params, sources=sources, notes=notes)
