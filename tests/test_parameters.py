"""Parameter file: loading, validation, overrides (docs/model.md §3; docs/interfaces.md §5)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from stage6dof.plant_model.parameters import (
    DEFAULT_PARAMETER_FILE,
    ParameterError,
    StageParameters,
    load_parameters,
    parse_overrides,
)

SHIPPED = DEFAULT_PARAMETER_FILE.read_text(encoding="utf-8")


def _with_value(name: str, value: str, text: str = SHIPPED) -> str:
    """The shipped file with entry ``name``'s value replaced by the TOML text ``value``."""
    pattern = re.compile(rf"^(\s*{re.escape(name)}\s*=\s*\{{\s*value\s*=\s*)(\[[^\]]*\]|[^,]+)(,)", re.M)
    new, n = pattern.subn(lambda m: m.group(1) + value + m.group(3), text)
    assert n == 1, f"entry {name} not found exactly once"
    return new


def _load_text(tmp_path: Path, text: str) -> StageParameters:
    f = tmp_path / "bad.toml"
    f.write_text(text, encoding="utf-8")
    return load_parameters(f)


def test_shipped_file_loads() -> None:
    p = load_parameters()
    assert isinstance(p, StageParameters)
    assert p.actuator.V_bias == 50.0 and p.actuator.d_e == pytest.approx(0.15e-6)
    assert len(p.actuator.k_amp) == 6 and len(p.sensor.noise_sigma) == 6
    assert p.sources["m_z"] == "fitted" and p.units["R"] == "m"
    assert p.stiffness.k_s_in == pytest.approx(
        p.stiffness.k_pzt_in * p.stiffness.k_c_in / (p.stiffness.k_pzt_in + p.stiffness.k_c_in)
    )


@pytest.mark.parametrize(
    ("name", "value", "must_mention"),
    [
        ("m_p", "-0.15", "-0.15"),
        ("I_zp", "0.0", "0.0"),
        ("k_ja", "-2.5e5", "-250000.0"),
        ("k_t", "-1.0", "-1.0"),
        ("zeta", "1.5", "1.5"),
        ("zeta", "0.0", "0.0"),
        ("k_ja", '"stiff"', "stiff"),
        ("k_amp", "[1.0, 1.0]", "[1.0, 1.0]"),
        ("Np", "4.5", "4.5"),
        ("hysteresis", "1", "1"),
    ],
)
def test_bad_value_names_field_and_value(tmp_path: Path, name: str, value: str, must_mention: str) -> None:
    with pytest.raises(ParameterError) as exc:
        _load_text(tmp_path, _with_value(name, value))
    msg = str(exc.value)
    assert repr(name) in msg and must_mention in msg


def test_reversed_and_empty_voltage_range(tmp_path: Path) -> None:
    text = _with_value("V_max", "0.0", _with_value("V_min", "100.0"))
    with pytest.raises(ParameterError, match=r"V_min=100\.0 .. V_max=0\.0"):
        _load_text(tmp_path, text)
    text = _with_value("V_max", "0.0", _with_value("V_bias", "0.0"))
    with pytest.raises(ParameterError, match=r"V_min=0\.0 .. V_max=0\.0"):
        _load_text(tmp_path, text)


def test_missing_key(tmp_path: Path) -> None:
    text = re.sub(r"^k_jz\s*=.*$", "", SHIPPED, flags=re.M)
    with pytest.raises(ParameterError, match="missing parameter.*'k_jz'"):
        _load_text(tmp_path, text)


def test_unknown_key(tmp_path: Path) -> None:
    text = SHIPPED + '\n[extra]\nk_magic = { value = 1.0, unit = "1", source = "assumed", note = "" }\n'
    with pytest.raises(ParameterError, match="unknown parameter 'k_magic'"):
        _load_text(tmp_path, text)


def test_missing_file_is_a_parameter_error(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="cannot read"):
        load_parameters(tmp_path / "nope.toml")


def test_overrides_apply_and_are_validated() -> None:
    p = load_parameters(overrides="k_t = 3.5e6\nzeta = 0.02\nk_amp = [1, 1, 1, 1, 1, 1]\nnoise = false")
    assert (
        p.stiffness.k_t == 3.5e6
        and p.stiffness.zeta == 0.02
        and p.actuator.k_amp == (1.0,) * 6
        and p.realism.noise is False
    )
    base = load_parameters()
    assert p.inertia.m_z == base.inertia.m_z  # untouched entries stay
    with pytest.raises(ParameterError, match=r"'zeta'.*2\.0"):
        load_parameters(overrides="zeta = 2.0")
    with pytest.raises(ParameterError, match="unknown parameter 'k_nope'"):
        load_parameters(overrides="k_nope = 1.0")
    with pytest.raises(ParameterError, match="not valid TOML"):
        parse_overrides("k_t = = 3")
    with pytest.raises(ParameterError, match="voltage range"):
        load_parameters(overrides="V_min = 60.0\nV_max = 40.0")


def test_measured_is_a_source_and_metadata_can_be_set(tmp_path):
    from stage6dof.plant_model.parameters import with_metadata, write_parameter_file

    p = load_parameters()
    q = with_metadata(p.with_values(k_t=3.6e6), sources={"k_t": "measured"}, notes={"k_t": "fitted to my stage"})
    assert q.sources["k_t"] == "measured" and q.notes["k_t"] == "fitted to my stage"
    assert p.sources["k_t"] == "fitted"  # the original is unchanged
    path = write_parameter_file(q, tmp_path / "mine.toml", header=["fitted by a test", "second line"])
    assert path.read_text(encoding="utf-8").splitlines()[1:3] == ["# fitted by a test", "# second line"]
    back = load_parameters(path)
    assert back.sources["k_t"] == "measured" and back.value_dict()["k_t"] == 3.6e6 and back == q
    with pytest.raises(ParameterError, match=r"source 'guessed' is not one of"):
        with_metadata(p, sources={"k_t": "guessed"})
    with pytest.raises(ParameterError, match="unknown parameter 'k_x'"):
        with_metadata(p, notes={"k_x": "?"})
