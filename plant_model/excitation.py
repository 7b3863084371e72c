"""Excitation sequences for identifying a stage: leg voltages from the bias and back (docs/model.md §4).

``design_excitation(params, kind, …)`` returns an :class:`Excitation`: the six leg voltages
on a uniform grid (row k applied over [t_k, t_k+1), a zero-order hold, as the plant and a
real-time target's DAC apply them), which

- start and end at the bias (a lead-in of ``lead_s`` and a tail of ``tail_s`` at V_bias: the
  stage starts at rest at home, and the fit reads the sensors' offset and noise from the
  lead-in);
- stay inside the amplifier's range V_min … V_max and move by at most ``SLEW_MARGIN`` of its
  slew limit per sample (a rate limiter runs over every sequence; it also makes the steps'
  ramps);
- keep the pose the linear model predicts inside 90 % of the sensors' range (otherwise
  refused: lower the amplitude).

Kinds (``legs``: the legs driven; the others stay at the bias):

- ``steps``: one leg after the other, the levels ``STEP_LEVELS`` × amplitude (a major loop,
  then nested minor loops, back to the bias), each held equally long: gains, hysteresis
  and creep (the longer the holds, the better the slow creep lags are seen);
- ``chirp``: one leg after the other, a logarithmic sweep from ``f_min`` to ``f_max`` with
  the amplitude lowered where the slew limit needs it (``A(f) = min(A, margin·slew/2πf)``),
  tapered at both ends: the modes;
- ``prbs``: every leg at once, each a differently shifted maximum-length binary sequence of
  ±amplitude (clock ``clock_samples`` samples): broadband, uncorrelated legs;
- ``multisine``: every leg at once, a periodic sum of sines on a zippered grid (leg j of n
  gets the lines m·f_0 with m ≡ j mod n, so no two legs share a frequency), amplitudes flat
  to ``f_corner`` and ∝ 1/f above it, Schroeder phases, repeated for whole periods and
  tapered over the first and last one.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .conventions import POSE_AXES, VOLTAGES
from .parameters import StageParameters
from .recordfile import MAX_ROWS, DataFileError, check_volts, read_numeric_csv, uniform_step

__all__ = [
    "KINDS",
    "SLEW_MARGIN",
    "STEP_LEVELS",
    "Excitation",
    "ExcitationError",
    "design_excitation",
    "load_excitation_csv",
]

KINDS = ("steps", "chirp", "prbs", "multisine")
SLEW_MARGIN = 0.8  # of the amplifier's slew limit per sample
STEP_LEVELS = (1.0, -1.0, 0.5, -0.25, 0.0)
SENSOR_MARGIN = 0.9  # of the sensors' range about home
# per kind: default peak deviation from the bias (V) and default duration of the excitation (s)
DEFAULT_AMPLITUDE_V = {"steps": 40.0, "chirp": 5.0, "prbs": 2.0, "multisine": 10.0}
DEFAULT_DURATION_S = {"steps": 15.0, "chirp": 12.0, "prbs": 2.0, "multisine": 1.0}
HEADER = ("time", *VOLTAGES)
# Bounds of a designed excitation (docs/limits.md §2): the samples fit in a record that
# read_numeric_csv reads back (recordfile.MAX_ROWS), the sample time is one a target can run.
MAX_SAMPLES = MAX_ROWS
MIN_SAMPLE_TIME_S = 1e-6
MAX_SAMPLE_TIME_S = 1.0
MULTISINE_BLOCK = 64  # frequency lines summed at a time (memory: block × period samples)
MULTISINE_MAX_TERMS = 2e8  # lines × samples of a period (about a second of numpy)


class ExcitationError(DataFileError):
    """An excitation that cannot be designed or read; the message names the item and the value."""


@dataclass(frozen=True)
class Excitation:
    """Leg voltages ``volts`` (N × 6, V) at ``t_k = k · sample_time``."""

    kind: str
    sample_time: float
    volts: np.ndarray
    legs: tuple[int, ...]
    amplitude: float
    notes: tuple[str, ...] = field(default=())

    @property
    def time(self) -> np.ndarray:
        return np.arange(len(self.volts)) * self.sample_time

    @property
    def duration_s(self) -> float:
        return len(self.volts) * self.sample_time

    def write_csv(self, path: str | Path) -> Path:
        """``time, V_1 … V_6`` (SI, header row); numbers written so that they read back exactly."""
        p = Path(path)
        with p.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh)
            w.writerow(HEADER)
            for t, row in zip(self.time.tolist(), self.volts.tolist(), strict=True):
                w.writerow([repr(t), *map(repr, row)])
        return p


# --------------------------------------------------------------------------------------
# the kinds: a deviation from the bias (n × 6) for the driven legs


def _steps(n: int, legs: Sequence[int], amplitude: float) -> np.ndarray:
    out = np.zeros((n, 6))
    per_leg = n // len(legs)
    hold = per_leg // len(STEP_LEVELS)
    for j, leg in enumerate(legs):
        for i, level in enumerate(STEP_LEVELS):
            start = j * per_leg + i * hold
            out[start : start + hold, leg - 1] = level * amplitude
    return out


def _chirp(n: int, legs: Sequence[int], amplitude: float, h: float, band: tuple[float, float], dmax: np.ndarray):
    out = np.zeros((n, 6))
    per_leg = n // len(legs)
    f0, f1 = band
    t = np.arange(per_leg) * h
    span = per_leg * h
    freq = f0 * (f1 / f0) ** (t / span)
    phase = 2 * math.pi * f0 * span / math.log(f1 / f0) * ((f1 / f0) ** (t / span) - 1.0)
    taper = _taper(per_leg, max(1, per_leg // 20))
    for j, leg in enumerate(legs):
        rate = dmax[leg - 1] / h  # V/s the leg may move
        env = np.minimum(amplitude, rate / (2 * math.pi * freq))
        out[j * per_leg : (j + 1) * per_leg, leg - 1] = env * np.sin(phase) * taper
    return out


def _mls(order: int) -> np.ndarray:
    """A maximum-length sequence of ±1 (period 2^order − 1) from a Fibonacci LFSR."""
    taps = {7: (7, 6), 9: (9, 5), 10: (10, 7), 11: (11, 9), 13: (13, 12, 10, 9), 15: (15, 14), 17: (17, 14)}[order]
    state = [1] * order
    out = np.empty(2**order - 1)
    for i in range(out.size):
        bit = 0
        for tap in taps:
            bit ^= state[tap - 1]
        out[i] = 1.0 if state[-1] else -1.0
        state = [bit, *state[:-1]]
    return out


def _prbs(n: int, legs: Sequence[int], amplitude: float, clock: int, seed: int) -> np.ndarray:
    chips = math.ceil(n / clock)
    order = next(o for o in (7, 9, 10, 11, 13, 15, 17) if 2**o - 1 >= chips or o == 17)
    seq = _mls(order)
    period = seq.size
    offset = int(np.random.default_rng(seed).integers(period))
    out = np.zeros((n, 6))
    for j, leg in enumerate(legs):
        shift = offset + j * period // len(legs)
        chip = np.roll(seq, -shift)[np.arange(chips) % period]
        out[:, leg - 1] = amplitude * np.repeat(chip, clock)[:n]
    return out


def _multisine(n, legs, amplitude, h, period_s, band, f_corner, dmax, seed) -> np.ndarray:
    per = max(2, round(period_s / h))
    f0 = 1.0 / (per * h)
    lines = np.arange(max(1, math.ceil(band[0] / f0)), math.floor(band[1] / f0) + 1)
    if per * lines.size > MULTISINE_MAX_TERMS:
        raise ExcitationError(
            f"multisine: {lines.size} frequency lines over {per} samples a period is more than "
            f"{MULTISINE_MAX_TERMS:.3g} terms to sum: narrow the band or raise --sample-time"
        )
    t = np.arange(per) * h
    rng = np.random.default_rng(seed)
    one = np.zeros((per, 6))
    for j, leg in enumerate(legs):
        mine = lines[lines % len(legs) == j]
        if mine.size == 0:
            raise ExcitationError(f"multisine: no frequency line for leg {leg} in {band[0]:g} … {band[1]:g} Hz")
        k = np.arange(1, mine.size + 1)
        phase = -math.pi * k * (k - 1) / mine.size + rng.uniform(0, 2 * math.pi)  # Schroeder
        amp = np.minimum(1.0, f_corner / (mine * f0))
        sig = np.zeros(per)
        for b in range(0, mine.size, MULTISINE_BLOCK):  # a block of lines at a time: memory block × per
            m, a, ph = mine[b : b + MULTISINE_BLOCK], amp[b : b + MULTISINE_BLOCK], phase[b : b + MULTISINE_BLOCK]
            sig += (a[:, None] * np.cos(2 * math.pi * f0 * m[:, None] * t[None, :] + ph[:, None])).sum(axis=0)
        full = np.concatenate([sig, sig[:1]])
        scale = min(amplitude / np.abs(sig).max(), 0.9 * dmax[leg - 1] / np.abs(np.diff(full)).max())
        one[:, leg - 1] = scale * sig
    reps = max(1, n // per)
    out = np.tile(one, (reps, 1))
    ramp = _taper(out.shape[0], per if reps >= 3 else max(1, out.shape[0] // 10))
    return out * ramp[:, None]


def _taper(n: int, m: int) -> np.ndarray:
    """1 with half-cosine rises over the first and the last ``m`` samples."""
    w = np.ones(n)
    m = min(m, n // 2)
    if m > 0:
        rise = 0.5 - 0.5 * np.cos(math.pi * (np.arange(m) + 0.5) / m)
        w[:m], w[n - m :] = rise, rise[::-1]
    return w


# --------------------------------------------------------------------------------------
# the common frame: lead-in, rate limit, tail, checks


def _rate_limit(dev: np.ndarray, dmax: np.ndarray) -> np.ndarray:
    """Each leg follows ``dev`` moving by at most ``dmax`` per sample, from 0."""
    out = np.empty_like(dev)
    for leg in range(dev.shape[1]):
        d, v = float(dmax[leg]), 0.0
        col = out[:, leg]
        path = dev[:, leg]
        if np.all(np.abs(np.diff(np.concatenate([[0.0], path]))) <= d):
            col[:] = path  # nothing to limit (the smooth kinds)
            continue
        values = []
        for target in path.tolist():
            step = target - v
            v = v + (d if step > d else (-d if step < -d else step))
            values.append(v)
        col[:] = values
    return out


def _limits(params: StageParameters, h: float) -> tuple[np.ndarray, float]:
    v = params.value_dict()
    dmax = SLEW_MARGIN * np.array([v["slew_rate_in"]] * 3 + [v["slew_rate_out"]] * 3) * h
    room = min(v["V_bias"] - v["V_min"], v["V_max"] - v["V_bias"])
    return dmax, float(room)


def _check_legs(legs: Sequence[int]) -> tuple[int, ...]:
    out = tuple(int(x) for x in legs)
    if not out or len(set(out)) != len(out) or not all(1 <= x <= 6 for x in out):
        raise ExcitationError(f"--legs {','.join(map(str, legs))}: give distinct leg numbers 1 … 6")
    return tuple(sorted(out))


def _peak_pose(params: StageParameters, volts: np.ndarray, h: float) -> np.ndarray:
    """The largest |pose| per axis of the linear model (every mode, no amplifier) for ``volts``.

    In the modes of the discrete model (one first-order recursion each, ``scipy.signal.lfilter``);
    the state by state loop where the modes are ill-conditioned.
    """
    import scipy.signal

    from .linear_model import linear_model

    d = linear_model(params, step_s=h).discrete
    u = volts - params.value_dict()["V_bias"]
    lam, vec = np.linalg.eig(d.A)
    if np.linalg.cond(vec) < 1e8:
        drive = u @ np.linalg.solve(vec, d.B).T  # samples × modes
        z = np.column_stack([scipy.signal.lfilter([0.0, 1.0], [1.0, -lam[m]], drive[:, m]) for m in range(lam.size)])
        return np.abs((z @ vec[:6].T).real).max(axis=0)
    x, peak = np.zeros(d.A.shape[0]), np.zeros(6)
    for row in u:
        x = d.A @ x + d.B @ row
        np.maximum(peak, np.abs(x[:6]), out=peak)
    return peak


def _check_sensor_range(params: StageParameters, volts: np.ndarray, h: float) -> None:
    """The linear model's pose stays inside SENSOR_MARGIN of the sensors' range (else refused)."""
    peak = _peak_pose(params, volts, h)
    limit = SENSOR_MARGIN * np.asarray(params.value_dict()["quant_half_range"], dtype=float)
    for axis, p, lim in zip(POSE_AXES, peak, limit, strict=True):
        if p > lim:
            raise ExcitationError(
                f"the excitation drives {axis} to {p:.3g} (SI), beyond {SENSOR_MARGIN:.0%} of the sensors' range "
                f"±{lim / SENSOR_MARGIN:.3g}: lower --amplitude"
            )


def _sample_time(params: StageParameters, sample_time: float | None) -> float:
    """The sample time, inside MIN_SAMPLE_TIME_S … MAX_SAMPLE_TIME_S (docs/limits.md §2)."""
    h = float(params.value_dict()["sample_time"] if sample_time is None else sample_time)
    if not (math.isfinite(h) and MIN_SAMPLE_TIME_S <= h <= MAX_SAMPLE_TIME_S):
        raise ExcitationError(f"--sample-time {h!r} s must lie in {MIN_SAMPLE_TIME_S:g} … {MAX_SAMPLE_TIME_S:g} s")
    return h


def _check_seed(seed: int) -> None:
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ExcitationError(f"--seed {seed!r} must be an integer in 0 … 2**63 - 1")


def _samples(dur: float, h: float, n_legs: int, frame_s: float) -> int:
    """The samples of a duration, checked against MAX_SAMPLES before anything is allocated."""
    if not (math.isfinite(dur) and dur > 0):
        raise ExcitationError(f"--duration {dur!r} s must be a finite number of seconds > 0")
    n = dur / h
    total = n + frame_s / h
    if total > MAX_SAMPLES:
        raise ExcitationError(
            f"--duration {dur!r} s at {h:g} s per sample is {total:.4g} samples with the lead-in and tail, more "
            f"than the limit of {MAX_SAMPLES} (a record stage6dof model fit reads back)"
        )
    if round(n) < 10 * n_legs:
        raise ExcitationError(f"--duration {dur!r} s is too short for {n_legs} leg(s) at {h:g} s per sample")
    return round(n)


def design_excitation(
    params: StageParameters,
    kind: str,
    legs: Sequence[int] = (1, 2, 3, 4, 5, 6),
    amplitude: float | None = None,
    duration: float | None = None,
    sample_time: float | None = None,
    seed: int = 0,
    lead_s: float = 0.05,
    tail_s: float = 0.1,
    band: tuple[float, float] | None = None,
    period_s: float = 0.2,
    f_corner: float = 200.0,
    clock_samples: int | None = None,
) -> Excitation:
    """The sequence of ``kind`` (module docstring); ``amplitude``: peak deviation from the bias (V)."""
    if kind not in KINDS:
        raise ExcitationError(f"--kind {kind!r} is not one of {', '.join(KINDS)}")
    legs = _check_legs(legs)
    h = _sample_time(params, sample_time)
    _check_seed(seed)
    dmax, room = _limits(params, h)
    amp = float(DEFAULT_AMPLITUDE_V[kind] if amplitude is None else amplitude)
    if not 0 < amp <= room:
        raise ExcitationError(f"--amplitude {amp!r} V must lie in (0, {room:g}] V (the bias to the range's end)")
    dur = float(DEFAULT_DURATION_S[kind] if duration is None else duration)
    n = _samples(dur, h, len(legs), lead_s + tail_s)
    f_band = band if band is not None else (max(1.0 / dur, 5.0), 0.45 / h)
    if not 0 < f_band[0] < f_band[1] <= 0.5 / h:
        raise ExcitationError(f"band {f_band[0]:g} … {f_band[1]:g} Hz must lie inside 0 … {0.5 / h:g} Hz (Nyquist)")
    if kind == "steps":
        dev = _steps(n, legs, amp)
    elif kind == "chirp":
        dev = _chirp(n, legs, amp, h, f_band, dmax)
    elif kind == "prbs":
        clock = clock_samples or max(1, math.ceil(2 * amp / dmax[[leg - 1 for leg in legs]].min()))
        dev = _prbs(n, legs, amp, clock, seed)
    else:
        dev = _multisine(n, legs, amp, h, period_s, f_band, f_corner, dmax, seed)
    return _frame(params, kind, legs, dev, h, dmax, lead_s, tail_s)


def _frame(params, kind, legs, dev, h, dmax, lead_s, tail_s) -> Excitation:
    lead = max(1, round(lead_s / h))
    back = math.ceil(np.abs(dev[-1]).max() / dmax.min()) if dev.size else 0
    tail = max(1, round(tail_s / h)) + back
    full = np.vstack([np.zeros((lead, 6)), dev, np.zeros((tail, 6))])
    limited = _rate_limit(full, dmax)
    notes = []
    if np.abs(limited[lead:-tail] - dev).max() > 1e-9 * max(1.0, np.abs(dev).max()) and kind != "steps":
        notes.append("the rate limit shaped the sequence (the slew limit bound it)")
    bias = params.value_dict()["V_bias"]
    volts = bias + limited
    volts[0] = volts[-1] = bias
    _check_sensor_range(params, volts, h)
    return Excitation(kind, h, volts, legs, float(np.abs(limited).max()), tuple(notes))


# --------------------------------------------------------------------------------------
# reading an excitation back (``stage6dof hil play``)


def _check_slew(path: Path, volts: np.ndarray, h: float, params: StageParameters) -> None:
    """Each leg moves by at most its amplifier's slew limit per sample (docs/limits.md §3): a file's
    0 → 100 V jump in one sample would be sent to a real stage's amplifier unchecked."""
    v = params.value_dict()
    dmax = np.array([v["slew_rate_in"]] * 3 + [v["slew_rate_out"]] * 3) * h * (1 + 1e-9)
    jumps = np.abs(np.diff(volts, axis=0))
    bad = np.argwhere(jumps > dmax)
    if bad.size:
        r, c = (int(x) for x in bad[0])
        raise ExcitationError(
            f"{path}: row {r + 3}, {VOLTAGES[c]}: a step of {float(jumps[r, c]):.6g} V in one sample of {h:g} s, "
            f"faster than the amplifier's slew limit ({dmax[c] / h / (1 + 1e-9):g} V/s: at most "
            f"{dmax[c] / (1 + 1e-9):.6g} V a sample)"
        )


def load_excitation_csv(path: str | Path, params: StageParameters) -> Excitation:
    """``time, V_1 … V_6`` (SI, header row, uniform time) inside the amplifier's range; refused naming the row."""
    p = Path(path)
    v = params.value_dict()
    columns, data = read_numeric_csv(p, required=HEADER, optional=())
    h = uniform_step(p, data[:, columns.index("time")])
    volts = data[:, [columns.index(v) for v in VOLTAGES]]
    try:
        check_volts(p, VOLTAGES, volts, v["V_min"], v["V_max"])
    except DataFileError as exc:
        raise ExcitationError(str(exc)) from None
    _check_slew(p, volts, h, params)
    driven = tuple(i + 1 for i in range(6) if np.ptp(volts[:, i]) > 0)
    dev = float(np.abs(volts - v["V_bias"]).max())
    return Excitation("file", h, volts, driven, dev)
