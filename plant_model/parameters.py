"""The stage's parameter set: one TOML file, read and validated here, held as section records.

Spec docs/model.md §3 (values and sources), §4 (realism), §5 (controller defaults), §6
(experiment references); docs/interfaces.md §5 (``parameter_overrides``).

Every entry of the file is an inline table ``{value, unit, source, note}``. Names are
unique across the file's sections, so an override addresses an entry by its name alone
(``k_t = 3.5e6``). This module holds the file format in one place — :data:`SCHEMA`, every
entry's section, kind, length and check, and :data:`SOURCES` — and reads the file into a
:class:`StageParameters`:

- one frozen record per plant section (:data:`PLANT_SECTIONS`): ``p.geometry.R``,
  ``p.stiffness.k_t``, ``p.realism.noise`` …, with the derived plant quantities on them
  (``p.stiffness.k_s``, ``p.amplifier.slew_rates``);
- :attr:`StageParameters.entries`: every entry of the file by name (value, unit, source,
  note, section). The sections the plant does not use are read by the package that owns
  them, through its own :class:`SectionRecord` (``controller.defaults``,
  ``controller.catalogue``, ``harness.policy``): ``Record.of(params)``.

Flat names keep working wherever a user gives them: :func:`load_parameters` overrides,
:func:`parse_overrides`, :meth:`StageParameters.with_values`, :meth:`StageParameters.value`.
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any, ClassVar, Self

from .inputfiles import loads_toml, read_regular

__all__ = [
    "ParameterError",
    "StageParameters",
    "SectionRecord",
    "Entry",
    "Spec",
    "SCHEMA",
    "SOURCES",
    "PLANT_SECTIONS",
    "GeometrySection",
    "InertiaSection",
    "StiffnessSection",
    "ActuatorSection",
    "HysteresisSection",
    "CreepSection",
    "AmplifierSection",
    "SensorSection",
    "RealismSection",
    "DEFAULT_PARAMETER_FILE",
    "MIN_SUBSTEP_S",
    "load_parameters",
    "parse_parameters",
    "parse_overrides",
    "file_sha256",
    "write_parameter_file",
    "with_metadata",
    "toml_value",
    "SOURCES",
]

# ``measured``: fitted to the user's own stage's recorded volts and poses (``stage6dof model fit``).
SOURCES = ("paper", "datasheet", "assumed", "fitted", "compromise", "measured")


class ParameterError(ValueError):
    """A parameter file or override is malformed; the message names the field and value."""


# --- the checks of single values (their names are the C rules, plant_model.codegen) ----
def _positive(name: str, v: Any) -> None:
    values = v if isinstance(v, tuple) else (v,)
    for x in values:
        if not x > 0:
            raise ParameterError(f"parameter {name!r} must be > 0, got {v!r}")


def _nonneg(name: str, v: Any) -> None:
    values = v if isinstance(v, tuple) else (v,)
    for x in values:
        if not x >= 0:
            raise ParameterError(f"parameter {name!r} must be >= 0, got {v!r}")


def _open_unit(name: str, v: Any) -> None:
    if not 0 < v < 1:
        raise ParameterError(f"parameter {name!r} must lie in (0, 1), got {v!r}")


# The shortest internal sub-step of the plant's nonlinear parts (docs/interfaces.md §1): a
# shorter one asks for millions of sub-steps per 10 kHz step.
MIN_SUBSTEP_S = 1e-7
# The largest magnitude of a float entry (docs/limits.md §3): far above any stage's (the
# stiffest entry is ~1e8 N/m), far below what overflows the model's matrices (k_t = 1e308
# made the eigenvalue solver fail); the C plant's parser holds the same bound.
MAX_MAGNITUDE = 1e15


def _substep(name: str, v: Any) -> None:
    if not v >= MIN_SUBSTEP_S:
        raise ParameterError(f"parameter {name!r} must be >= {MIN_SUBSTEP_S} s, got {v!r}")


def _any(name: str, v: Any) -> None:  # uniform checker signature
    return None


@dataclass(frozen=True)
class Spec:
    """What one entry's value must be: ``kind`` float | floats | int | bool, ``length`` of a
    ``floats`` vector, and the ``check`` of its value."""

    kind: str
    check: Callable[[str, Any], None] = _any
    length: int | None = None


def _f(check: Callable[[str, Any], None] = _any) -> Spec:
    return Spec("float", check)


def _v(length: int, check: Callable[[str, Any], None]) -> Spec:
    return Spec("floats", check, length)


def _i(check: Callable[[str, Any], None]) -> Spec:
    return Spec("int", check)


_BOOL = Spec("bool")

#: The file format: section → entry → :class:`Spec`, in file order. Vectors are in leg
#: order (d1 … d6) or pose order (x, y, α, θx, θy, z).
SCHEMA: Mapping[str, Mapping[str, Spec]] = MappingProxyType(
    {
        "geometry": {"R": _f(_positive), "r": _f(_positive), "Tz": _f(_positive)},
        "inertia": {n: _f(_positive) for n in ("m_p", "I_zp", "m_z", "I_x", "I_y")},
        "stiffness": {
            "k_jz": _f(_positive),
            "k_ja": _f(_positive),
            "k_t": _f(_nonneg),
            "k_pzt_in": _f(_positive),
            "k_c_in": _f(_positive),
            "k_pzt_out": _f(_positive),
            "k_c_out": _f(_positive),
            "zeta": _f(_open_unit),
        },
        "actuator": {"d_e": _f(_positive), "k_amp": _v(6, _positive), "V_min": _f(), "V_max": _f(), "V_bias": _f()},
        "hysteresis": {n: _f(_nonneg) for n in ("bw_alpha", "bw_beta", "bw_gamma")},
        "creep": {"creep_tau": _v(4, _positive), "creep_weight": _v(4, _nonneg)},
        "amplifier": {n: _f(_positive) for n in ("amp_cutoff_hz", "slew_rate_in", "slew_rate_out")},
        "sensor": {
            "noise_sigma": _v(6, _nonneg),
            "noise_sample_s": _f(_positive),
            "quant_bits": _i(_positive),
            "quant_half_range": _v(6, _positive),
            "misalignment_max": _f(_nonneg),
            "misalignment_seed": _i(_nonneg),
        },
        "realism": {
            **{n: _BOOL for n in ("hysteresis", "creep", "amplifier", "noise", "quantisation", "misalignment")},
            "max_substep_s": _f(_substep),
        },
        "dmpc": {
            "sample_time": _f(_positive),
            "Np": _i(_positive),
            "Nc": _i(_positive),
            "r_w": _f(_nonneg),
            "du_max_in": _f(_positive),
            "du_max_out": _f(_positive),
            "output_scale": _f(_positive),
            "harness_preview_samples": _i(_nonneg),
            "kf_process_std": _f(_positive),
            "kf_measurement_std": _f(_positive),
            "kf_state_std": _f(_positive),
            "qp_max_iter": _i(_positive),
        },
        "pid": {n: _f(_positive) for n in ("pid_phase_margin_deg", "pid_gain_margin_db", "pid_paper_hz")},
        "tracking": {
            "tracking_feedforward": _BOOL,
            "tracking_weights": _v(6, _nonneg),
            "learning_gain": _f(_positive),
            "learning_q_halfwidth": _i(_nonneg),
            "learning_period_max": _i(_positive),
        },
        "experiments": {
            "e1_step": _f(_positive),
            "e1_step_time_s": _f(_nonneg),
            "e1_axis_s": _f(_positive),
            "e3_steps": _v(6, _positive),
            "e3_hold_s": _f(_positive),
            "e3_count": _i(_positive),
            **{n: _f(_positive) for n in ("sine_freq_hz", "sine_pp_trans", "sine_pp_alpha", "sine_pp_tilt")},
            **{n: _f(_positive) for n in ("e6_axis_s", "circle_radius", "circle_freq_hz")},
            **{n: _f(_positive) for n in ("e8_slow_amp", "e8_fast_amp", "e8_period_s", "e9_circumradius", "e9_lap_s")},
            **{n: _f(_positive) for n in ("e10_radius", "e10_freq_hz", "e10_rise_rate", "e10_duration_s")},
            "tracking_periods": _i(_positive),
            "e1_settle_band": _f(_open_unit),
            "e1_settle_guard_s": _f(_nonneg),
            "e2_hold_s": _f(_positive),
            **{n: _f(_positive) for n in ("raster_freq_hz", "raster_pp", "raster_line_step", "raster_step_s")},
            "raster_periods": _i(_positive),
            "raster_skip_periods": _i(_nonneg),
            "e3_window_s": _f(_positive),
            "e3_sigma_factor": _f(_positive),
        },
    }
)

_SPECS: dict[str, Spec] = {name: spec for entries in SCHEMA.values() for name, spec in entries.items()}
_SECTION_OF: dict[str, str] = {name: section for section, entries in SCHEMA.items() for name in entries}


# --- section records -------------------------------------------------------------------
class SectionRecord:
    """Base of a frozen record whose fields are entries of the parameter file (same names).

    ``Record.of(params)`` reads them from a :class:`StageParameters`; the package that owns
    a section declares its record (the plant's here, the controllers' and the harness's in
    their packages).
    """

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The file entries this record holds."""
        return tuple(f.name for f in fields(cls))  # type: ignore[arg-type]

    @classmethod
    def of(cls, params: StageParameters) -> Self:
        """The record's entries read from ``params``."""
        return cls(**{n: params.value(n) for n in cls.names()})


class _PlantSection(SectionRecord):
    SECTION: ClassVar[str]


@dataclass(frozen=True)
class GeometrySection(_PlantSection):
    """[geometry], docs/model.md §1: out-of-plane pitch radius R, in-plane drive radius r, the
    platform's height Tz above the ring centre, m."""

    SECTION: ClassVar[str] = "geometry"
    R: float
    r: float
    Tz: float


@dataclass(frozen=True)
class InertiaSection(_PlantSection):
    """[inertia], docs/model.md §2: masses (kg) and moments of inertia (kg m²)."""

    SECTION: ClassVar[str] = "inertia"
    m_p: float
    I_zp: float
    m_z: float
    I_x: float
    I_y: float


@dataclass(frozen=True)
class StiffnessSection(_PlantSection):
    """[stiffness], docs/model.md §2: hinge, PEA and contact stiffnesses (N/m), modal damping."""

    SECTION: ClassVar[str] = "stiffness"
    k_jz: float
    k_ja: float
    k_t: float
    k_pzt_in: float
    k_c_in: float
    k_pzt_out: float
    k_c_out: float
    zeta: float

    @property
    def k_s_in(self) -> float:
        """PEA in series with its contact, in-plane: k_pzt k_c/(k_pzt + k_c) (eq 10)."""
        return self.k_pzt_in * self.k_c_in / (self.k_pzt_in + self.k_c_in)

    @property
    def k_s_out(self) -> float:
        """PEA in series with its contact, out-of-plane (eq 10)."""
        return self.k_pzt_out * self.k_c_out / (self.k_pzt_out + self.k_c_out)

    @property
    def k_s(self) -> tuple[float, ...]:
        """Per-leg series PEA stiffness, legs 1-3 in-plane, 4-6 out-of-plane."""
        return (self.k_s_in,) * 3 + (self.k_s_out,) * 3


@dataclass(frozen=True)
class ActuatorSection(_PlantSection):
    """[actuator], docs/model.md §2-§3: PEA gain d_e (m/V), per-channel stroke efficiency k_amp,
    the amplifier's output range V_min … V_max and the home bias V_bias, V."""

    SECTION: ClassVar[str] = "actuator"
    d_e: float
    k_amp: tuple[float, ...]
    V_min: float
    V_max: float
    V_bias: float


@dataclass(frozen=True)
class HysteresisSection(_PlantSection):
    """[hysteresis], docs/model.md §4: the Bouc-Wen coefficients (voltage domain)."""

    SECTION: ClassVar[str] = "hysteresis"
    bw_alpha: float
    bw_beta: float
    bw_gamma: float


@dataclass(frozen=True)
class CreepSection(_PlantSection):
    """[creep], docs/model.md §4: time constants (s) and weights of 1 + Σ w_i/(τ_i s + 1)."""

    SECTION: ClassVar[str] = "creep"
    creep_tau: tuple[float, ...]
    creep_weight: tuple[float, ...]


@dataclass(frozen=True)
class AmplifierSection(_PlantSection):
    """[amplifier], docs/model.md §4: low-pass cut-off (Hz) and slew limits (V/s)."""

    SECTION: ClassVar[str] = "amplifier"
    amp_cutoff_hz: float
    slew_rate_in: float
    slew_rate_out: float

    @property
    def slew_rates(self) -> tuple[float, ...]:
        """Per-leg amplifier slew limit, V/s."""
        return (self.slew_rate_in,) * 3 + (self.slew_rate_out,) * 3


@dataclass(frozen=True)
class SensorSection(_PlantSection):
    """[sensor], docs/model.md §4: white noise, quantiser, fixed misalignment (pose order)."""

    SECTION: ClassVar[str] = "sensor"
    noise_sigma: tuple[float, ...]
    noise_sample_s: float
    quant_bits: int
    quant_half_range: tuple[float, ...]
    misalignment_max: float
    misalignment_seed: int


@dataclass(frozen=True)
class RealismSection(_PlantSection):
    """[realism], docs/model.md §4: one switch per effect, and the longest internal sub-step (s)."""

    SECTION: ClassVar[str] = "realism"
    hysteresis: bool
    creep: bool
    amplifier: bool
    noise: bool
    quantisation: bool
    misalignment: bool
    max_substep_s: float


_PLANT_RECORDS: tuple[type[_PlantSection], ...] = (
    GeometrySection,
    InertiaSection,
    StiffnessSection,
    ActuatorSection,
    HysteresisSection,
    CreepSection,
    AmplifierSection,
    SensorSection,
    RealismSection,
)
#: The file's sections the plant reads (each one record of :class:`StageParameters`).
PLANT_SECTIONS: tuple[str, ...] = tuple(r.SECTION for r in _PLANT_RECORDS)

for _record in _PLANT_RECORDS:  # the records mirror the schema (a schema error, at import)
    if _record.names() != tuple(SCHEMA[_record.SECTION]):
        raise AssertionError(f"{_record.__name__} does not hold the entries of [{_record.SECTION}]")


@dataclass(frozen=True)
class Entry:
    """One entry of the parameter file: its (validated) value and its metadata."""

    value: Any
    unit: str
    source: str
    note: str
    section: str


@dataclass(frozen=True, eq=False)
class StageParameters:
    """Every model constant of the stage, its actuators, sensors and controllers (SI).

    The plant's sections as records (``p.stiffness.k_t``); every entry of the file, with
    its unit, source, note and section, in :attr:`entries` (``p.value("Np")``). Built by
    :func:`load_parameters` / :func:`parse_parameters`; copies by :meth:`with_values`.
    Equal (and hashed) by the values of all entries, metadata aside.
    """

    geometry: GeometrySection
    inertia: InertiaSection
    stiffness: StiffnessSection
    actuator: ActuatorSection
    hysteresis: HysteresisSection
    creep: CreepSection
    amplifier: AmplifierSection
    sensor: SensorSection
    realism: RealismSection
    _entries: dict[str, Entry] = field(repr=False)

    # --- flat access by the file's names ------------------------------------------------
    @property
    def entries(self) -> Mapping[str, Entry]:
        """Every entry of the file by name, in file order (read-only)."""
        return MappingProxyType(self._entries)

    def value(self, name: str) -> Any:
        """The value of entry ``name`` (any section)."""
        try:
            return self._entries[name].value
        except KeyError:
            raise ParameterError(f"unknown parameter {name!r}") from None

    def value_dict(self) -> dict[str, Any]:
        """All values by name, in file order (metadata excluded)."""
        return {n: e.value for n, e in self._entries.items()}

    @property
    def units(self) -> Mapping[str, str]:
        return {n: e.unit for n, e in self._entries.items()}

    @property
    def sources(self) -> Mapping[str, str]:
        return {n: e.source for n, e in self._entries.items()}

    @property
    def notes(self) -> Mapping[str, str]:
        return {n: e.note for n, e in self._entries.items()}

    @property
    def sections(self) -> Mapping[str, str]:
        return {n: e.section for n, e in self._entries.items()}

    # --- copies -------------------------------------------------------------------------
    def with_values(self, **values: Any) -> StageParameters:
        """A copy with some entries (any section, by flat name) replaced, validated like the file."""
        entries = dict(self._entries)
        for name, v in values.items():
            if name not in entries:
                raise ParameterError(f"unknown parameter {name!r}")
            entries[name] = replace(entries[name], value=_coerce(name, v))
        return _assemble(entries)

    def with_metadata(self, names: Iterable[str], *, source: str, note: str) -> StageParameters:
        """A copy whose entries ``names`` carry ``source`` and ``note`` (calibration)."""
        if source not in SOURCES:
            raise ParameterError(f"source {source!r} is not one of {SOURCES}")
        entries = dict(self._entries)
        for name in names:
            if name not in entries:
                raise ParameterError(f"unknown parameter {name!r}")
            entries[name] = replace(entries[name], source=source, note=note)
        return _assemble(entries)

    # --- value semantics ----------------------------------------------------------------
    def _key(self) -> tuple[tuple[str, Any], ...]:
        return tuple((n, e.value) for n, e in self._entries.items())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, StageParameters):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __getattr__(self, name: str) -> Any:
        """A flat name read as an attribute names where it lives (only reached on a miss)."""
        if name.startswith("_") or name not in _SECTION_OF:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        section = _SECTION_OF[name]
        where = f"p.{section}.{name}" if section in PLANT_SECTIONS else f"the [{section}] record's .{name}"
        raise AttributeError(f"StageParameters has no attribute {name!r}: read {where} or p.value({name!r})")


# Relative to this file (not importlib.resources by package name): the FMUs carry the
# library under a prefixed package name (spec docs/interfaces.md §5).
DEFAULT_PARAMETER_FILE: Path = Path(__file__).resolve().parent / "data" / "stage6dof.toml"


def _number(name: str, x: Any) -> float:
    """A finite number within ±:data:`MAX_MAGNITUDE` (docs/limits.md §3), as a float."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise ParameterError(f"parameter {name!r} must be a number, got {_short(x)}")
    try:
        v = float(x)
    except OverflowError:
        v = math.inf
    if not math.isfinite(v):
        raise ParameterError(f"parameter {name!r} must be finite, got {_short(x)}")
    if abs(v) > MAX_MAGNITUDE:
        raise ParameterError(f"parameter {name!r} must lie within ±{MAX_MAGNITUDE:g}, got {v!r}")
    return v


def _short(x: Any, limit: int = 60) -> str:
    """``repr(x)``, cut to ``limit`` characters (a 5000-digit integer is not quoted whole)."""
    text = repr(x) if not isinstance(x, int) or x.bit_length() < 128 else f"an integer of {x.bit_length()} bits"
    return text if len(text) <= limit else text[: limit - 1] + "…"


def _coerce(name: str, value: Any) -> Any:
    """``value`` as entry ``name``'s kind (float, tuple of floats, int, bool), checked."""
    spec = _SPECS[name]
    if spec.kind == "float":
        v: Any = _number(name, value)
    elif spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or not -(2**63) <= value < 2**63:
            raise ParameterError(f"parameter {name!r} must be an integer (of at most 64 bits), got {_short(value)}")
        v = int(value)
    elif spec.kind == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"parameter {name!r} must be true or false, got {value!r}")
        v = value
    elif spec.kind == "floats":
        if not isinstance(value, list | tuple) or len(value) != spec.length:
            raise ParameterError(f"parameter {name!r} must be a list of {spec.length} numbers, got {value!r}")
        v = tuple(_number(name, x) for x in value)
    else:  # pragma: no cover - schema error
        raise AssertionError(spec.kind)
    spec.check(name, v)
    return v


def _check_all(values: Mapping[str, Any]) -> None:
    """Cross-entry checks (voltage range, horizons, quantiser)."""
    v_min, v_max, v_bias = values["V_min"], values["V_max"], values["V_bias"]
    if not v_min < v_max:
        raise ParameterError(f"voltage range V_min={v_min!r} .. V_max={v_max!r} is empty or reversed")
    if not v_min <= v_bias <= v_max:
        raise ParameterError(f"parameter 'V_bias' = {v_bias!r} lies outside V_min..V_max = {v_min}..{v_max}")
    if values["Nc"] > values["Np"]:
        raise ParameterError(f"parameter 'Nc' = {values['Nc']} must not exceed 'Np' = {values['Np']}")
    if values["quant_bits"] > 52:
        raise ParameterError(f"parameter 'quant_bits' = {values['quant_bits']} must be at most 52")


def _assemble(entries: dict[str, Entry]) -> StageParameters:
    """The record of a complete set of validated entries (cross-entry checks first)."""
    values = {n: e.value for n, e in entries.items()}
    _check_all(values)
    ordered = {n: entries[n] for n in _SPECS}
    records = {r.SECTION: r(**{n: values[n] for n in r.names()}) for r in _PLANT_RECORDS}
    return StageParameters(**records, _entries=ordered)


def _entry(origin: str, section: str, name: str, entry: Any, seen: Mapping[str, Entry]) -> Entry:
    if name not in _SPECS:
        raise ParameterError(f"{origin}: unknown parameter {name!r} in section [{section}]")
    if name in seen:
        raise ParameterError(f"{origin}: parameter {name!r} given twice")
    if _SECTION_OF[name] != section:
        raise ParameterError(f"{origin}: parameter {name!r} belongs in section [{_SECTION_OF[name]}], not [{section}]")
    if not isinstance(entry, Mapping) or "value" not in entry:
        raise ParameterError(f"{origin}: parameter {name!r} must be a table with a 'value', got {entry!r}")
    source = entry.get("source", "")
    if source not in SOURCES:
        raise ParameterError(f"{origin}: parameter {name!r} has source {source!r}, expected one of {SOURCES}")
    value = _coerce(name, entry["value"])
    return Entry(value, str(entry.get("unit", "")), source, str(entry.get("note", "")), section)


def parse_parameters(document: Mapping[str, Any], origin: str = "<parameters>") -> StageParameters:
    """Validate a parsed parameter document (sections of ``{value, unit, source, note}``)."""
    entries: dict[str, Entry] = {}
    for section, table in document.items():
        if not isinstance(table, Mapping):
            raise ParameterError(f"{origin}: section {section!r} must be a table, got {table!r}")
        for name, entry in table.items():
            entries[name] = _entry(origin, str(section), name, entry, entries)
    missing = [n for n in _SPECS if n not in entries]
    if missing:
        raise ParameterError(f"{origin}: missing parameter(s) {', '.join(map(repr, missing))}")
    return _assemble(entries)


# The grammar of parameter_overrides text, the C plant's (plant_model/c/s6d_plant_params.c;
# docs/limits.md §4): one `name = value` per line, a bare name, a TOML decimal number (no
# underscores, no hex/octal/binary, no leading zero), true/false, or a one-line list of
# numbers; `#` comments; spaces and tabs only; CRLF or LF line ends. Valid TOML beyond it
# (quoted or dotted names, inline tables, multi-line arrays, 3_500_000.0, 0x1F) is refused.
_OVR_NUM = r"[+-]?(?:inf|nan|(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][+-]?[0-9]+)?)"
_OVR_LIST = rf"\[[ \t]*(?:{_OVR_NUM}[ \t]*(?:,[ \t]*{_OVR_NUM}[ \t]*)*(?:,[ \t]*)?)?\]"
_OVR_ENTRY = rf"[A-Za-z0-9_-]+[ \t]*=[ \t]*(?:true|false|{_OVR_NUM}|{_OVR_LIST})[ \t]*"
_OVR_LINE = re.compile(rf"[ \t]*(?:{_OVR_ENTRY})?(?:#[^\x00-\x08\x0a-\x1f\x7f]*)?", re.ASCII)
_OVR_NUMBER_MAX = 79  # characters of one number (the C parser's buffer)
_OVR_MAX_CHARS = 65536  # of the whole text (docs/limits.md §2)


def check_overrides_text(text: str) -> None:
    """Refuse ``parameter_overrides`` text outside the C plant's grammar (see above), naming the line."""
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > _OVR_MAX_CHARS:
        raise ParameterError(f"parameter_overrides: {size} characters, more than the limit of {_OVR_MAX_CHARS}")
    for n, line in enumerate(text.split("\n"), start=1):
        body = line[:-1] if line.endswith("\r") else line
        if _OVR_LINE.fullmatch(body) is None:
            raise ParameterError(
                f"parameter_overrides line {n}: not valid TOML, or outside the subset the plant accepts (one bare "
                f"`name = value` a line: a plain number, true/false or a one-line list of numbers): {body[:160]!r}"
            )
        value = body.split("#", 1)[0]
        if any(len(m) > _OVR_NUMBER_MAX for m in re.findall(r"[0-9a-z.eE+-]+", value.split("=", 1)[-1])):
            raise ParameterError(f"parameter_overrides line {n}: a number longer than {_OVR_NUMBER_MAX} characters")


def parse_overrides(text: str | Mapping[str, Any] | None) -> dict[str, Any]:
    """Inline TOML (``"k_t = 3.5e6\\nzeta = 0.02"``) or a mapping → validated name → value.

    docs/interfaces.md §5: the plant's ``parameter_overrides``. Values are bare (no table).
    """
    if text is None or text == "":
        return {}
    if isinstance(text, str):
        check_overrides_text(text)
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"parameter_overrides is not valid TOML ({exc}): {text!r}") from exc
    else:
        data = dict(text)
    out: dict[str, Any] = {}
    for name, v in data.items():
        if name not in _SPECS:
            raise ParameterError(f"parameter_overrides: unknown parameter {name!r}")
        if isinstance(v, Mapping):
            v = v.get("value")
        out[name] = _coerce(name, v)
    return out


def load_parameters(
    path: str | Path | None = None, overrides: str | Mapping[str, Any] | None = None
) -> StageParameters:
    """Load and validate the parameter file (default: the shipped one), then apply overrides."""
    file = Path(path) if path is not None else DEFAULT_PARAMETER_FILE
    try:
        data = read_regular(file, "parameter file", "toml", ParameterError)
    except OSError as exc:
        raise ParameterError(f"cannot read parameter file {str(file)!r}: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{file}: not UTF-8 text (byte {exc.start}); save the file as UTF-8") from None
    doc = loads_toml(text, str(file), ParameterError)
    params = parse_parameters(doc, origin=str(file))
    extra = parse_overrides(overrides)
    return params.with_values(**extra) if extra else params


def file_sha256(path: str | Path | None = None) -> str:
    """SHA-256 of a parameter file (provenance, docs/interfaces.md §6)."""
    file = Path(path) if path is not None else DEFAULT_PARAMETER_FILE
    return hashlib.sha256(file.read_bytes()).hexdigest()


def toml_value(v: Any) -> str:
    """A parameter value as TOML text (booleans, numbers, lists of numbers)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, tuple | list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def with_metadata(
    params: StageParameters, sources: Mapping[str, str] | None = None, notes: Mapping[str, str] | None = None
) -> StageParameters:
    """A copy with the ``source`` and/or ``note`` of named entries replaced (values unchanged)."""
    entries = dict(params.entries)
    for name, source in (sources or {}).items():
        if name not in entries:
            raise ParameterError(f"unknown parameter {name!r}")
        if source not in SOURCES:
            raise ParameterError(f"parameter {name!r}: source {source!r} is not one of {SOURCES}")
        entries[name] = replace(entries[name], source=source)
    for name, note in (notes or {}).items():
        if name not in entries:
            raise ParameterError(f"unknown parameter {name!r}")
        entries[name] = replace(entries[name], note=str(note))
    return _assemble(entries)


def write_parameter_file(params: StageParameters, path: str | Path, header: Sequence[str] = ()) -> Path:
    """Write ``params`` as a parameter file with its metadata (calibration, ``model fit``).

    ``header``: comment lines (without ``#``) written under the file's first line.
    """
    out = ["# stage6dof parameter set (written by plant_model.parameters.write_parameter_file)"]
    out += [f"# {line}".rstrip() for line in header]
    out.append("")
    for section, names in SCHEMA.items():
        out.append(f"[{section}]")
        for name in names:
            e = params.entries[name]
            note = e.note.replace('"', "'")
            out.append(
                f'{name} = {{ value = {toml_value(e.value)}, unit = "{e.unit}", '
                f'source = "{e.source}", note = "{note}" }}'
            )
        out.append("")
    p = Path(path)
    p.write_text("\n".join(out), encoding="utf-8")
    return p
