"""The parameter file as section records (docs/model.md §3-§6; docs/interfaces.md §5).

- Each plant section record holds exactly its file section's entries, in file order,
  with the file's values; the controllers' and the harness's records hold the other
  entries; together the records read every entry of the file exactly once.
- Flat names keep working wherever users give them: ``parameter_overrides`` (the
  StagePlant FMU's string and :func:`load_parameters`), a sweep's ``[plant]``,
  ``[grid] plant.NAME`` and Monte Carlo ``plant.NAME``, and ``with_values``.
- The plant's C header is the one the file alone defines (members, initialiser, name
  table), and :func:`write_parameter_file` reproduces every entry of the loaded file.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
import tomllib

import pytest

from stage6dof.controller.catalogue import Experiments, scenario_reference
from stage6dof.controller.defaults import DMPCDefaults, PIDDefaults, TrackingDefaults
from stage6dof.fmus.adapters.stage_plant import StagePlant as PlantAdapter
from stage6dof.harness.policy import HarnessPolicy
from stage6dof.harness.sweep.runner import overrides_toml
from stage6dof.harness.sweep.spec import SweepError, parse_sweep
from stage6dof.plant_model.codegen import plant_header
from stage6dof.plant_model.parameters import (
    DEFAULT_PARAMETER_FILE,
    PLANT_SECTIONS,
    ParameterError,
    load_parameters,
    parse_overrides,
    write_parameter_file,
)

DOC = tomllib.loads(DEFAULT_PARAMETER_FILE.read_text(encoding="utf-8"))
DOC_SECTION = {n: s for s, table in DOC.items() for n in table}
P = load_parameters()
OTHER_RECORDS = (DMPCDefaults, PIDDefaults, TrackingDefaults, Experiments, HarnessPolicy)


def _file_value(name: str) -> object:
    """The entry's value as the file writes it (a list as a tuple)."""
    for table in DOC.values():
        if name in table:
            v = table[name]["value"]
            return tuple(v) if isinstance(v, list) else v
    raise KeyError(name)


@pytest.mark.parametrize("section", PLANT_SECTIONS)
def test_each_plant_record_holds_exactly_its_file_section(section):
    record = getattr(P, section)
    names = [f.name for f in dataclasses.fields(record)]
    assert names == list(DOC[section]), section  # the same entries, in file order
    for name in names:
        value = getattr(record, name)
        assert value == _file_value(name) and type(value) is type(P.value(name)), name


def test_every_entry_is_read_by_exactly_one_record():
    readers: dict[str, list[str]] = {}
    for section in PLANT_SECTIONS:
        for name in getattr(P, section).names():
            readers.setdefault(name, []).append(f"plant [{section}]")
    for record in OTHER_RECORDS:
        for name, value in dataclasses.asdict(record.of(P)).items():
            readers.setdefault(name, []).append(record.__name__)
            assert value == _file_value(name), (record.__name__, name)
    in_file = [n for table in DOC.values() for n in table]
    assert sorted(readers) == sorted(in_file)
    assert {n: r for n, r in readers.items() if len(r) != 1} == {}
    # the records that are not the plant's take from the sections the plant does not read
    others = {DOC_SECTION[n] for n in readers if "plant" not in readers[n][0]}
    assert others == {"dmpc", "pid", "tracking", "experiments"}


def test_flat_names_in_load_parameters_overrides_reach_every_record():
    p = load_parameters(
        overrides="k_t = 3.5e6\nnoise = false\nNp = 30\npid_paper_hz = 20.0\ne1_step = 2e-6\ne3_window_s = 0.02"
    )
    assert p.stiffness.k_t == 3.5e6 and p.realism.noise is False
    assert DMPCDefaults.of(p).Np == 30 and PIDDefaults.of(p).pid_paper_hz == 20.0
    assert Experiments.of(p).e1_step == 2e-6 and HarnessPolicy.of(p).e3_window_s == 0.02
    assert scenario_reference(1, p).steps[0].size == 2e-6  # the catalogue builds from its record
    assert {n for n, v in p.value_dict().items() if v != P.value(n)} == {
        "k_t",
        "noise",
        "Np",
        "pid_paper_hz",
        "e1_step",
        "e3_window_s",
    }


def test_flat_names_in_with_values_and_value():
    q = P.with_values(R=0.05, slew_rate_in=4e4, kf_state_std=2e-6, tracking_periods=3, harness_preview_samples=5)
    assert q.geometry.R == 0.05 and q.value("R") == 0.05
    assert q.amplifier.slew_rates == (4e4,) * 3 + (P.amplifier.slew_rate_out,) * 3  # derived on the record
    assert DMPCDefaults.of(q).kf_state_std == 2e-6 and Experiments.of(q).tracking_periods == 3
    assert HarnessPolicy.of(q).harness_preview_samples == 5
    assert q != P and P.with_values() == P and hash(P.with_values()) == hash(P)
    with pytest.raises(ParameterError, match="unknown parameter 'k_tt'"):
        P.with_values(k_tt=1.0)
    with pytest.raises(ParameterError, match=r"'R' must be > 0, got -1\.0"):
        P.with_values(R=-1.0)


def test_a_flat_attribute_read_names_where_the_entry_lives():
    with pytest.raises(AttributeError, match=r"read p\.stiffness\.k_t or p\.value\('k_t'\)"):
        _ = P.k_t
    with pytest.raises(AttributeError, match=r"\[dmpc\] record's \.Np"):
        _ = P.Np


def test_an_entry_in_another_section_is_refused(tmp_path):
    text = DEFAULT_PARAMETER_FILE.read_text(encoding="utf-8")
    line = next(ln for ln in text.splitlines() if ln.startswith("k_t "))
    moved = text.replace(line + "\n", "").replace("[dmpc]\n", "[dmpc]\n" + line + "\n")
    f = tmp_path / "moved.toml"
    f.write_text(moved, encoding="utf-8")
    with pytest.raises(
        ParameterError, match=r"moved\.toml: parameter 'k_t' belongs in section \[stiffness\], not \[dmpc\]"
    ):
        load_parameters(f)


def test_the_plant_fmu_takes_flat_names_in_parameter_overrides(tmp_path):
    shutil.copy2(DEFAULT_PARAMETER_FILE, tmp_path / "stage6dof.toml")
    a = PlantAdapter(instance_name="plant", resources=str(tmp_path))
    a.set_string([a.vr_overrides], ["k_t = 2.5e6\nquant_bits = 12\nzeta = 0.02"])
    params = a.model().params
    assert params.stiffness.k_t == 2.5e6 and params.stiffness.zeta == 0.02 and params.sensor.quant_bits == 12
    assert params.realism == P.realism  # the switches: the FMU's Boolean parameters, at their defaults


SWEEP = """
[sweep]
scenario = "e5"
duration_s = 0.4
window_start_s = 0.2

[[controllers]]
type = "dmpc"
preview = 0

[plant]
k_t = 3.0e6

[grid]
plant.zeta = [0.02, 0.04]

[monte_carlo]
samples = 2
master_seed = 3
plant.m_p = "±1 %"
"""


def test_a_sweep_takes_flat_plant_names_and_they_reach_the_plant_record(fmu_dir):
    spec = parse_sweep(tomllib.loads(SWEEP), fmu_dir=fmu_dir)
    assert len(spec.runs) == 4  # 2 draws × 2 grid points
    zetas, masses = set(), set()
    for run in spec.runs:
        p = load_parameters(overrides=overrides_toml(dict(run.plant)))  # what the plant FMU gets
        assert p.stiffness.k_t == 3.0e6
        zetas.add(p.stiffness.zeta)
        masses.add(p.inertia.m_p)
        assert abs(p.inertia.m_p / P.inertia.m_p - 1) <= 0.01
    assert zetas == {0.02, 0.04} and len(masses) == 2


def test_a_sweep_refuses_a_flat_name_the_plant_does_not_read(fmu_dir):
    with pytest.raises(SweepError, match=r"'Np' \(section \[dmpc\]\) is not a plant entry"):
        parse_sweep(tomllib.loads(SWEEP.replace("k_t = 3.0e6", "Np = 30")), fmu_dir=fmu_dir)


def test_parse_overrides_takes_flat_names_of_any_section():
    assert parse_overrides("k_t = 3e6\nNp = 20\ne3_count = 4") == {"k_t": 3e6, "Np": 20, "e3_count": 4}
    refused = "dotted names are not accepted|unknown parameter 'stiffness'|outside the subset"
    with pytest.raises(ParameterError, match=refused):
        parse_overrides("stiffness.k_t = 3e6")


def test_write_parameter_file_reproduces_every_entry(tmp_path):
    out = write_parameter_file(P, tmp_path / "copy.toml")
    q = load_parameters(out)
    assert q.value_dict() == P.value_dict()
    assert q.entries == P.entries  # value, unit, source, note and section of each
    written = tomllib.loads(out.read_text(encoding="utf-8"))
    assert {s: list(t) for s, t in written.items()} == {s: list(t) for s, t in DOC.items()}


def _c_value(v: object) -> str:
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, list):
        return "{" + ", ".join(_c_value(float(x)) for x in v) + "}"
    if isinstance(v, int):
        return f"INT64_C({v})"
    return repr(float(v))


def test_the_plant_header_is_the_one_the_file_defines():
    """Members, initialiser and name table follow the file alone: its sections, order and values."""
    text = plant_header(P)
    plant = [(n, e["value"]) for s in PLANT_SECTIONS for n, e in DOC[s].items()]
    members = re.search(r"typedef struct \{\n(.*?)\n    unsigned char overridden", text, re.S).group(1).splitlines()
    expected = []
    for name, v in plant:
        kind = f"double {name}[{len(v)}]" if isinstance(v, list) else "int" if isinstance(v, bool) else None
        kind = kind or ("int64_t" if isinstance(v, int) else "double")
        expected.append(f"    {kind};" if "[" in kind else f"    {kind} {name};")
    assert members == expected
    init = re.search(r"#define S6D_PLANT_PARAMS_DEFAULT \\\n    \{ \\\n(.*?)\n    \}", text, re.S).group(1)
    assert init.splitlines() == [f"        .{n} = {_c_value(v)}, \\" for n, v in plant]
    table = re.search(r"#define S6D_PLANT_PARAM_TABLE \\\n    \{ \\\n(.*?)\n    \}", text, re.S).group(1)
    rows = [re.match(r'    \{"(\w+)", \w+, \w+, (\d+), (.*)\}, \\$', r).groups() for r in table.splitlines()]
    everything = [(n, e["value"]) for t in DOC.values() for n, e in t.items()]
    assert [r[0] for r in rows] == [n for n, _ in everything]
    for (name, length, offset), (_, v) in zip(rows, everything, strict=True):
        assert int(length) == (len(v) if isinstance(v, list) else 1), name
        assert (offset != "-1L") == (DOC_SECTION[name] in PLANT_SECTIONS), name
    assert f"#define S6D_PLANT_PARAM_COUNT {len(everything)}" in text
