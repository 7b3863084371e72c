"""The stage's parameter set: one TOML file, loaded into a typed, immutable record.

Spec MODEL.md §3 (values and sources), §4 (realism), §5 (controller defaults), §6
(experiment references); INTERFACES.md §5 (``parameter_overrides``).

Every entry of the file is an inline table ``{value, unit, source, note}``. Names are
unique across the file's sections, so an override addresses an entry by its name alone.
"""

from __future__ import annotations

import hashlib
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

__all__ = [
    "ParameterError",
    "StageParameters",
    "DEFAULT_PARAMETER_FILE",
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


# The shortest internal sub-step of the plant's nonlinear parts (INTERFACES.md §1): a
# shorter one asks for millions of sub-steps per 10 kHz step.
MIN_SUBSTEP_S = 1e-7


def _substep(name: str, v: Any) -> None:
    if not v >= MIN_SUBSTEP_S:
        raise ParameterError(f"parameter {name!r} must be >= {MIN_SUBSTEP_S} s, got {v!r}")


def _any(name: str, v: Any) -> None:  # uniform checker signature
    return None


def _spec(kind: str, check=_any, length: int | None = None) -> Any:
    return field(metadata={"kind": kind, "check": check, "length": length})


@dataclass(frozen=True)
class StageParameters:
    """Every model constant of the stage, its actuators, sensors and controllers (SI).

    Vectors are tuples in leg order (d1 … d6) or pose order (x, y, α, θx, θy, z).
    ``units``/``sources``/``notes`` keep the file's metadata per entry.
    """

    # geometry (§1)
    R: float = _spec("float", _positive)
    r: float = _spec("float", _positive)
    Tz: float = _spec("float", _positive)
    # inertia (§2)
    m_p: float = _spec("float", _positive)
    I_zp: float = _spec("float", _positive)
    m_z: float = _spec("float", _positive)
    I_x: float = _spec("float", _positive)
    I_y: float = _spec("float", _positive)
    # stiffness (§2)
    k_jz: float = _spec("float", _positive)
    k_ja: float = _spec("float", _positive)
    k_t: float = _spec("float", _nonneg)
    k_pzt_in: float = _spec("float", _positive)
    k_c_in: float = _spec("float", _positive)
    k_pzt_out: float = _spec("float", _positive)
    k_c_out: float = _spec("float", _positive)
    zeta: float = _spec("float", _open_unit)
    # actuator (§2, §3)
    d_e: float = _spec("float", _positive)
    k_amp: tuple[float, ...] = _spec("floats", _positive, 6)
    V_min: float = _spec("float")
    V_max: float = _spec("float")
    V_bias: float = _spec("float")
    # hysteresis (§4)
    bw_alpha: float = _spec("float", _nonneg)
    bw_beta: float = _spec("float", _nonneg)
    bw_gamma: float = _spec("float", _nonneg)
    # creep (§4)
    creep_tau: tuple[float, ...] = _spec("floats", _positive, 4)
    creep_weight: tuple[float, ...] = _spec("floats", _nonneg, 4)
    # amplifier (§4)
    amp_cutoff_hz: float = _spec("float", _positive)
    slew_rate_in: float = _spec("float", _positive)
    slew_rate_out: float = _spec("float", _positive)
    # sensor (§4)
    noise_sigma: tuple[float, ...] = _spec("floats", _nonneg, 6)
    noise_sample_s: float = _spec("float", _positive)
    quant_bits: int = _spec("int", _positive)
    quant_half_range: tuple[float, ...] = _spec("floats", _positive, 6)
    misalignment_max: float = _spec("float", _nonneg)
    misalignment_seed: int = _spec("int", _nonneg)
    # realism switches (§4)
    hysteresis: bool = _spec("bool")
    creep: bool = _spec("bool")
    amplifier: bool = _spec("bool")
    noise: bool = _spec("bool")
    quantisation: bool = _spec("bool")
    misalignment: bool = _spec("bool")
    max_substep_s: float = _spec("float", _substep)
    # DMPC (§5)
    sample_time: float = _spec("float", _positive)
    Np: int = _spec("int", _positive)
    Nc: int = _spec("int", _positive)
    r_w: float = _spec("float", _nonneg)
    du_max_in: float = _spec("float", _positive)
    du_max_out: float = _spec("float", _positive)
    output_scale: float = _spec("float", _positive)
    harness_preview_samples: int = _spec("int", _nonneg)
    kf_process_std: float = _spec("float", _positive)
    kf_measurement_std: float = _spec("float", _positive)
    kf_state_std: float = _spec("float", _positive)
    # PID (§5)
    pid_phase_margin_deg: float = _spec("float", _positive)
    pid_gain_margin_db: float = _spec("float", _positive)
    pid_paper_hz: float = _spec("float", _positive)
    # experiments (§6)
    e1_step: float = _spec("float", _positive)
    e1_step_time_s: float = _spec("float", _nonneg)
    e1_axis_s: float = _spec("float", _positive)
    e3_steps: tuple[float, ...] = _spec("floats", _positive, 6)
    e3_hold_s: float = _spec("float", _positive)
    e3_count: int = _spec("int", _positive)
    sine_freq_hz: float = _spec("float", _positive)
    sine_pp_trans: float = _spec("float", _positive)
    sine_pp_alpha: float = _spec("float", _positive)
    sine_pp_tilt: float = _spec("float", _positive)
    e6_axis_s: float = _spec("float", _positive)
    circle_radius: float = _spec("float", _positive)
    circle_freq_hz: float = _spec("float", _positive)
    e8_slow_amp: float = _spec("float", _positive)
    e8_fast_amp: float = _spec("float", _positive)
    e8_period_s: float = _spec("float", _positive)
    e9_circumradius: float = _spec("float", _positive)
    e9_lap_s: float = _spec("float", _positive)
    e10_radius: float = _spec("float", _positive)
    e10_freq_hz: float = _spec("float", _positive)
    e10_rise_rate: float = _spec("float", _positive)
    e10_duration_s: float = _spec("float", _positive)
    tracking_periods: int = _spec("int", _positive)
    e1_settle_band: float = _spec("float", _open_unit)
    e1_settle_guard_s: float = _spec("float", _nonneg)
    e2_hold_s: float = _spec("float", _positive)
    e3_window_s: float = _spec("float", _positive)
    e3_sigma_factor: float = _spec("float", _positive)
    # metadata, not model values
    units: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)
    sources: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)
    notes: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)
    sections: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)

    # derived quantities (spec §2, §3) ---------------------------------------------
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

    @property
    def slew_rates(self) -> tuple[float, ...]:
        """Per-leg amplifier slew limit, V/s."""
        return (self.slew_rate_in,) * 3 + (self.slew_rate_out,) * 3

    @property
    def du_max(self) -> tuple[float, ...]:
        """Per-leg DMPC move bound |Δu|, V per sample."""
        return (self.du_max_in,) * 3 + (self.du_max_out,) * 3

    def with_values(self, **values: Any) -> StageParameters:
        """A copy with some entries replaced, validated like the file."""
        data = {f.name: getattr(self, f.name) for f in _value_fields()}
        for name, v in values.items():
            if name not in data:
                raise ParameterError(f"unknown parameter {name!r}")
            data[name] = _coerce(name, v)
        out = replace(self, **{k: data[k] for k in values})
        _check_all(out)
        return out

    def value_dict(self) -> dict[str, Any]:
        """All model values by name (metadata excluded)."""
        return {f.name: getattr(self, f.name) for f in _value_fields()}


def _value_fields() -> list:
    return [f for f in fields(StageParameters) if "kind" in f.metadata]


_FIELDS = {f.name: f for f in _value_fields()}

# Relative to this file (not importlib.resources by package name): the FMUs carry the
# library under a prefixed package name (spec INTERFACES.md §5).
DEFAULT_PARAMETER_FILE: Path = Path(__file__).resolve().parent / "data" / "stage6dof.toml"


def _coerce(name: str, value: Any) -> Any:
    meta = _FIELDS[name].metadata
    kind, length = meta["kind"], meta["length"]

    def number(x: Any) -> float:
        if isinstance(x, bool) or not isinstance(x, int | float):
            raise ParameterError(f"parameter {name!r} must be a number, got {x!r}")
        if not math.isfinite(x):
            raise ParameterError(f"parameter {name!r} must be finite, got {x!r}")
        return float(x)

    if kind == "float":
        v: Any = number(value)
    elif kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f"parameter {name!r} must be an integer, got {value!r}")
        v = int(value)
    elif kind == "bool":
        if not isinstance(value, bool):
            raise ParameterError(f"parameter {name!r} must be true or false, got {value!r}")
        v = value
    elif kind == "floats":
        if not isinstance(value, list | tuple) or len(value) != length:
            raise ParameterError(f"parameter {name!r} must be a list of {length} numbers, got {value!r}")
        v = tuple(number(x) for x in value)
    else:  # pragma: no cover - schema error
        raise AssertionError(kind)
    meta["check"](name, v)
    return v


def _check_all(p: StageParameters) -> None:
    """Cross-field checks (voltage range, horizons)."""
    if not p.V_min < p.V_max:
        raise ParameterError(f"voltage range V_min={p.V_min!r} .. V_max={p.V_max!r} is empty or reversed")
    if not p.V_min <= p.V_bias <= p.V_max:
        raise ParameterError(f"parameter 'V_bias' = {p.V_bias!r} lies outside V_min..V_max = {p.V_min}..{p.V_max}")
    if p.Nc > p.Np:
        raise ParameterError(f"parameter 'Nc' = {p.Nc} must not exceed 'Np' = {p.Np}")
    if p.quant_bits > 52:
        raise ParameterError(f"parameter 'quant_bits' = {p.quant_bits} must be at most 52")


def parse_parameters(document: Mapping[str, Any], origin: str = "<parameters>") -> StageParameters:
    """Validate a parsed parameter document (sections of ``{value, unit, source, note}``)."""
    values: dict[str, Any] = {}
    units: dict[str, str] = {}
    sources: dict[str, str] = {}
    notes: dict[str, str] = {}
    sections: dict[str, str] = {}
    for section, entries in document.items():
        if not isinstance(entries, Mapping):
            raise ParameterError(f"{origin}: section {section!r} must be a table, got {entries!r}")
        for name, entry in entries.items():
            if name not in _FIELDS:
                raise ParameterError(f"{origin}: unknown parameter {name!r} in section [{section}]")
            if name in values:
                raise ParameterError(f"{origin}: parameter {name!r} given twice")
            if not isinstance(entry, Mapping) or "value" not in entry:
                raise ParameterError(f"{origin}: parameter {name!r} must be a table with a 'value', got {entry!r}")
            source = entry.get("source", "")
            if source not in SOURCES:
                raise ParameterError(f"{origin}: parameter {name!r} has source {source!r}, expected one of {SOURCES}")
            values[name] = _coerce(name, entry["value"])
            units[name] = str(entry.get("unit", ""))
            sources[name] = source
            notes[name] = str(entry.get("note", ""))
            sections[name] = str(section)
    missing = [n for n in _FIELDS if n not in values]
    if missing:
        raise ParameterError(f"{origin}: missing parameter(s) {', '.join(map(repr, missing))}")
    params = StageParameters(**values, units=units, sources=sources, notes=notes, sections=sections)
    _check_all(params)
    return params


def parse_overrides(text: str | Mapping[str, Any] | None) -> dict[str, Any]:
    """Inline TOML (``"k_t = 3.5e6\\nzeta = 0.02"``) or a mapping → validated name → value.

    INTERFACES.md §5: the plant's ``parameter_overrides``. Values are bare (no table).
    """
    if text is None or text == "":
        return {}
    if isinstance(text, str):
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"parameter_overrides is not valid TOML ({exc}): {text!r}") from exc
    else:
        data = dict(text)
    out: dict[str, Any] = {}
    for name, v in data.items():
        if name not in _FIELDS:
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
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError(f"cannot read parameter file {str(file)!r}: {exc.strerror}") from exc
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{file}: not valid TOML: {exc}") from exc
    params = parse_parameters(doc, origin=str(file))
    extra = parse_overrides(overrides)
    return params.with_values(**extra) if extra else params


def file_sha256(path: str | Path | None = None) -> str:
    """SHA-256 of a parameter file (provenance, INTERFACES.md §6)."""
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
    new_sources, new_notes = dict(params.sources), dict(params.notes)
    for name, source in (sources or {}).items():
        if name not in _FIELDS:
            raise ParameterError(f"unknown parameter {name!r}")
        if source not in SOURCES:
            raise ParameterError(f"parameter {name!r}: source {source!r} is not one of {SOURCES}")
        new_sources[name] = source
    for name, note in (notes or {}).items():
        if name not in _FIELDS:
            raise ParameterError(f"unknown parameter {name!r}")
        new_notes[name] = str(note)
    return replace(params, sources=new_sources, notes=new_notes)


def write_parameter_file(params: StageParameters, path: str | Path, header: Sequence[str] = ()) -> Path:
    """Write ``params`` as a parameter file with its metadata (calibration, ``model fit``).

    ``header``: comment lines (without ``#``) written under the file's first line.
    """
    by_section: dict[str, list[str]] = {}
    for f in _value_fields():
        name = f.name
        section = params.sections.get(name, "misc")
        note = params.notes.get(name, "").replace('"', "'")
        line = (
            f'{name} = {{ value = {toml_value(getattr(params, name))}, unit = "{params.units.get(name, "")}", '
            f'source = "{params.sources.get(name, "assumed")}", note = "{note}" }}'
        )
        by_section.setdefault(section, []).append(line)
    out = ["# stage6dof parameter set (written by plant_model.parameters.write_parameter_file)"]
    out += [f"# {line}".rstrip() for line in header]
    out.append("")
    for section, lines in by_section.items():
        out.append(f"[{section}]")
        out.extend(lines)
        out.append("")
    p = Path(path)
    p.write_text("\n".join(out), encoding="utf-8")
    return p
