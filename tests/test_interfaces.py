"""The FMUs' interfaces as data and what is written from them (docs/fmus/README.md §1, §2).

- the committed variable tables in docs/fmus are what the interfaces give;
- pythonfmu's own model description of each registered adapter (its writer, fed by the
  registration) and ours from the interface agree variable by variable;
- every model description of every kind has a DefaultExperiment with the parameter file's
  sample time and the same capability flags as the interface, and fmpy.simulate_fmu with
  no step size runs each compiled FMU at that step;
- the repository holds no FMI header and no file whose header names another author's
  copyright.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from stage6dof.fmus import doc_tables
from stage6dof.fmus.build import python_model_description
from stage6dof.fmus.interfaces import interface, interfaces
from stage6dof.fmus.kinds import KINDS
from stage6dof.fmus.pid_gains import pid_gains_file
from stage6dof.plant_model.conventions import FMU_NAMES
from stage6dof.plant_model.parameters import DEFAULT_PARAMETER_FILE, load_parameters

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_TIME_S = load_parameters().value("sample_time")
# The one exemption: the vendored Ryu, which another change removes (issue 19).
THIRD_PARTY_EXEMPT = ("harness/c/ryu/",)
COPYRIGHT = re.compile(r"copyright\b.*?(\(c\)|\u00a9|\b(19|20)\d\d\b)", re.IGNORECASE)


def test_the_committed_variable_tables_are_the_interfaces():
    assert doc_tables.stale() == [], "run python -m stage6dof.fmus.doc_tables"
    for fmu in interfaces():
        text = doc_tables.doc_path(fmu).read_text(encoding="utf-8")
        assert all(f"`{v.name}`" in text for v in fmu.variables)


def test_a_stale_table_is_named(tmp_path):
    doc_tables.main(["--out", str(tmp_path)])
    page = tmp_path / "DMPC.md"
    page.write_text(page.read_text(encoding="utf-8").replace("prediction horizon", "horizon"), encoding="utf-8")
    assert doc_tables.stale(tmp_path) == [page]
    assert doc_tables.main(["--check", "--out", str(tmp_path)]) == 1


def _adapter(name: str, resources: Path):
    from importlib import import_module

    module, cls = interface(name).adapter
    return getattr(import_module(f"stage6dof.fmus.adapters.{module}"), cls)(instance_name="t", resources=str(resources))


@pytest.fixture(scope="module")
def resources(tmp_path_factory) -> Path:
    res = tmp_path_factory.mktemp("resources")
    shutil.copyfile(DEFAULT_PARAMETER_FILE, res / "stage6dof.toml")
    pid_gains_file(res, DEFAULT_PARAMETER_FILE)
    return res


def _typed(sv: ET.Element) -> tuple:
    t = sv[0]
    start = t.get("start")
    number = t.tag in ("Real", "Integer")
    return (
        sv.get("name"),
        sv.get("valueReference"),
        sv.get("causality"),
        sv.get("variability"),
        sv.get("initial"),
        sv.get("description"),
        t.tag,
        t.get("unit"),
        float(start) if number else start,
        *(float(t.get(k)) if t.get(k) is not None else None for k in ("min", "max")),
    )


@pytest.mark.parametrize("name", FMU_NAMES)
def test_pythonfmus_description_of_the_registration_is_ours_of_the_interface(name, resources):
    """Two writers, one registered from the interface, one reading it: the same variables."""
    slave = _adapter(name, resources)
    theirs = list(slave.to_xml().find("ModelVariables"))
    ours = list(ET.fromstring(python_model_description(interface(name), DEFAULT_PARAMETER_FILE)).find("ModelVariables"))
    assert len(theirs) == len(ours)
    for a, b in zip(map(_typed, theirs), map(_typed, ours), strict=True):
        text_a, text_b = [x for x in a if not isinstance(x, float)], [x for x in b if not isinstance(x, float)]
        assert text_a == text_b
        # pythonfmu writes a Real's start with 16 significant digits, we write it to round-trip
        numbers_a, numbers_b = [x for x in a if isinstance(x, float)], [x for x in b if isinstance(x, float)]
        assert numbers_a == pytest.approx(numbers_b, rel=1e-15)


def _all_built(fmu_dir: Path) -> list[tuple[str, str, Path]]:
    return [(k, n, fmu_dir / p.folder / f"{n}.fmu") for k, p in KINDS.items() for n in FMU_NAMES]


def test_every_description_of_every_kind_says_how_to_run_it(fmu_dir, native_fmu_dirs):
    for kind, name, path in _all_built(fmu_dir):
        md = read_model_description(str(path))
        ex = md.defaultExperiment
        assert ex is not None, (kind, name)
        assert (float(ex.startTime), float(ex.stepSize)) == (0.0, SAMPLE_TIME_S) and float(ex.stopTime) > 0, (
            kind,
            name,
        )
        flag = md.coSimulation.canHandleVariableCommunicationStepSize
        assert flag is interface(name).variable_step, (kind, name)


@pytest.mark.parametrize("kind", [k for k, p in KINDS.items() if p.compiled])
@pytest.mark.parametrize("name", FMU_NAMES)
def test_fmpy_runs_each_compiled_fmu_at_its_sample_time_with_no_step_given(fmu_dir, native_fmu_dirs, kind, name):
    res = simulate_fmu(str(fmu_dir / KINDS[kind].folder / f"{name}.fmu"), stop_time=20 * SAMPLE_TIME_S)
    steps = np.diff(res["time"])
    assert len(steps) == 20 and np.allclose(steps, SAMPLE_TIME_S, rtol=1e-9, atol=0.0)


def _tracked() -> list[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return out.splitlines()


def test_no_fmi_header_is_in_the_repository():
    """The standard's headers come from the pinned fmpy at build time (docs/fmus/README.md §2)."""
    assert [p for p in _tracked() if re.fullmatch(r"fmi[123]\w*\.h", Path(p).name)] == []


def test_no_file_names_another_authors_copyright():
    """The head (first 40 lines) of every tracked file: a copyright line names this project or none."""
    found = []
    for rel in _tracked():
        path = ROOT / rel
        if rel.startswith(THIRD_PARTY_EXEMPT) or not path.is_file():
            continue
        head = path.read_bytes()[:4000].decode("utf-8", "replace").splitlines()[:40]
        found += [f"{rel}: {ln.strip()}" for ln in head if COPYRIGHT.search(ln) and "stage6dof" not in ln.lower()]
    assert found == []
