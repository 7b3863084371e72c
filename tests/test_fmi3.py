"""The native FMUs as FMI 3.0 co-simulation FMUs with array variables (docs/interfaces.md §5; FMI 3.0 §2.4, §2.6, §4).

Each FMU of fmus.interfaces, built by fmus.native's FMI 3.0 profile (fmus.fmi3) from the sources of its native FMI 2.0
twin: validates in fmpy, and its buildDescription.xml and modelDescription.xml against the
standard's schemas; its variables are the FMI 2.0 ones with every axis group as one array of
dimension 6, and the compiled-in map names exactly the FMI 2.0 value references of the same
axes; units carry the display units µm and µrad. The FMI 3.0 StagePlant equals the native
FMI 2.0 one bit for bit through fmpy (noise on, same seed, same inputs, variable steps). The
sources build in an empty folder from buildDescription.xml alone — by fmpy's cmake build and
by a driver compiling what it lists with -Wall -Wextra -Werror — and the result
steps like the shipped binary, bit for bit. Two builds are byte-identical; the binaries export
the FMI 3.0 functions and nothing else (the cmake one too, built without -fvisibility=hidden:
every other symbol of the unity build is static). The model description of each of the four
FMUs, generated from its adapter, validates even where its native model is not on this branch.
The C host tests/c_host/fmi3_host.c runs the plant (with an FMU state serialised into a fresh
instance) as fmpy does, valgrind-clean (slow).
"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from stage6dof.fmus import archive, binary, fmi3, native
from stage6dof.fmus.build import main as build_main
from stage6dof.fmus.interfaces import interfaces
from stage6dof.fmus.kinds import kind
from stage6dof.plant_model.conventions import (
    DELTAS,
    FMI3_TYPES,
    FMU_NAMES,
    POSE_MEAS,
    POSE_REF,
    POSE_TRUE,
    VOLTAGES,
)
from stage6dof.plant_model.parameters import DEFAULT_PARAMETER_FILE, load_parameters
from tests.fmi2_driver import unpack
from tests.fmi3_driver import OK, Binary, Instance, variables_of

ROOT = Path(__file__).resolve().parents[1]
NAMES = FMU_NAMES
# The FMI 3.0 arrays of docs/interfaces.md §5: name and its FMI 2.0 scalars in order.
ARRAYS = (("V", VOLTAGES), ("pose", POSE_TRUE), ("pose_meas", POSE_MEAS), ("pose_ref", POSE_REF), ("delta", DELTAS))
SCHEMAS = Path(__import__("fmpy").__file__).parent / "schema" / "fmi3"
HOST_SRC = ROOT / "tests" / "c_host" / "fmi3_host.c"
SEED = 5
STEPS = (1e-4, 2.5e-4, 5e-5)  # the plant takes any step (canHandleVariableCommunicationStepSize)
FMI2_OUTPUTS = [f"{a}_meas" for a in POSE_TRUE] + list(POSE_TRUE) + list(DELTAS)


def _inputs(n: int, seed: int = 11) -> np.ndarray:
    return 50.0 + 30.0 * np.random.default_rng(seed).standard_normal((n, 6))


@pytest.fixture(scope="module")
def unpacked(native_fmu_dirs, tmp_path_factory) -> dict[str, Path]:
    """{"<kind>/<name>": folder} of every native FMU, unpacked."""
    tmp = tmp_path_factory.mktemp("fmi3_unpacked")
    return {
        f"{kind}/{name}": unpack(native_fmu_dirs[kind] / f"{name}.fmu", tmp / kind / name)
        for kind in ("native", "fmi3")
        for name in NAMES
    }


# --------------------------------------------------------------------------------------
# running the plant through fmpy


def run_plant3(folder: Path, u: np.ndarray, steps: list[float], seed: int = SEED) -> np.ndarray:
    """The FMI 3.0 StagePlant through fmpy's FMU3Slave: one row (pose_meas, pose, delta) per step."""
    md = read_model_description(str(folder / "modelDescription.xml"))
    v = {x.name: x.valueReference for x in md.modelVariables}
    s = FMU3Slave(guid=md.guid, unzipDirectory=str(folder), modelIdentifier="StagePlant", instanceName="plant3")
    s.instantiate(logMessage=lambda env, status, category, message: None)
    s.setInt32([v["seed"]], [seed])
    s.enterInitializationMode(startTime=0.0)
    s.exitInitializationMode()
    rows, t = [], 0.0
    for uk, h in zip(u, steps, strict=True):
        s.setFloat64([v["V"]], list(uk))
        assert s.doStep(t, h) == (False, False, False, t + h)  # no event, no stop, no early return; t + h
        t += h
        rows.append(s.getFloat64([v["pose_meas"], v["pose"], v["delta"]], nValues=18))
    assert s.getFloat64([v["time"]]) == [t]
    s.terminate()
    s.freeInstance()
    return np.array(rows)


def run_plant2(folder: Path, u: np.ndarray, steps: list[float], seed: int = SEED) -> np.ndarray:
    """The native FMI 2.0 StagePlant through fmpy's FMU2Slave: the same 18 outputs per step."""
    md = read_model_description(str(folder / "modelDescription.xml"))
    v = {x.name: x.valueReference for x in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=str(folder), modelIdentifier="StagePlant", instanceName="plant2")
    s.instantiate()
    s.setInteger([v["seed"]], [seed])
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    s.exitInitializationMode()
    rows, t = [], 0.0
    for uk, h in zip(u, steps, strict=True):
        s.setReal([v[f"V_{i}"] for i in range(1, 7)], list(uk))
        s.doStep(t, h)
        t += h
        rows.append(s.getReal([v[n] for n in FMI2_OUTPUTS]))
    s.terminate()
    s.freeInstance()
    return np.array(rows)


def _steps(n: int) -> list[float]:
    return [STEPS[k % len(STEPS)] for k in range(n)]


# --------------------------------------------------------------------------------------
# the model description


@pytest.mark.parametrize("name", NAMES)
def test_each_fmu_validates_in_fmpy_with_both_platforms_binaries(native_fmu_dirs, name):
    path = native_fmu_dirs["fmi3"] / f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    root = ET.fromstring(archive.read_members(path)["modelDescription.xml"])
    assert root.get("fmiVersion") == "3.0" and root.find("ModelExchange") is None
    cs = root.find("CoSimulation")
    cs2 = ET.fromstring(archive.read_members(native_fmu_dirs["native"] / f"{name}.fmu")["modelDescription.xml"])
    assert cs.get("modelIdentifier") == name
    assert {
        k: cs.get(k)
        for k in (
            "canGetAndSetFMUState",
            "canSerializeFMUState",
            "providesIntermediateUpdate",
            "hasEventMode",
            "mightReturnEarlyFromDoStep",
        )
    } == {
        "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true",
        "providesIntermediateUpdate": "false",
        "hasEventMode": "false",
        "mightReturnEarlyFromDoStep": "false",
    }
    variable_step = cs2.find("CoSimulation").get("canHandleVariableCommunicationStepSize")
    assert cs.get("canHandleVariableCommunicationStepSize") == variable_step  # as the FMI 2.0 kind
    members = zipfile.ZipFile(path).namelist()
    binaries = sorted(m for m in members if m.startswith("binaries/"))
    want = [f"binaries/{fmi3.LINUX}/{name}.so"] + ([f"binaries/{fmi3.WINDOWS}/{name}.dll"] if native.mingw() else [])
    assert binaries == sorted(want)


@pytest.mark.parametrize("name", NAMES)
def test_variables_are_the_fmi2_ones_with_each_axis_group_as_an_array(unpacked, name):
    md2 = read_model_description(str(unpacked[f"native/{name}"] / "modelDescription.xml"))
    md3 = read_model_description(str(unpacked[f"fmi3/{name}"] / "modelDescription.xml"))
    v2, v3 = {v.name: v for v in md2.modelVariables}, {v.name: v for v in md3.modelVariables}
    expected = {a: list(m) for a, m in ARRAYS if all(x in v2 for x in m)}
    grouped = {x for m in expected.values() for x in m}
    expected.update({n: [n] for n in v2 if n not in grouped})
    assert set(v3) == set(expected) | {"time"} and v3["time"].causality == "independent"
    for n, members in expected.items():
        a, first = v3[n], v2[members[0]]
        assert (a.type, a.causality, a.variability) == (FMI3_TYPES[first.type], first.causality, first.variability), n
        assert [int(d.start) for d in a.dimensions] == ([6] if len(members) > 1 else []), n
        if first.start is not None and a.type == "Float64":
            assert [float(s) for s in str(a.start).split()] == [float(v2[m].start) for m in members], n
        units = {v2[m].unit for m in members}
        assert a.unit == (units.pop() if len(units) == 1 else None), n
    assert [u.dependencies for u in md3.outputs] == [[]] * len(md3.outputs)  # dependencies="" (docs/interfaces.md §5)
    assert len(md3.outputs) == sum(v.causality == "output" for v in v3.values())
    _assert_map_header(unpacked[f"fmi3/{name}"], md3, v2, expected)


def _assert_map_header(folder: Path, md3, v2: dict, expected: dict[str, list[str]]) -> None:
    """The compiled-in map: per FMI 3.0 value reference, the FMI 2.0 ones of the same names, in axis order."""
    text = (folder / "sources" / f"{md3.coSimulation.modelIdentifier}_fmi3_map.h").read_text()
    rows = re.findall(r'\{"(\w+)", S6D_FMI3_\w+, (\d+)u, (\d+)u\}, /\* (\d+) \*/', text)
    flat = [int(x) for x in re.search(r"S6D_FMI3_FMI2_VRS\[\d+\] = \{([^}]*)\}", text).group(1).split(",")]
    by_vr = {v.valueReference: v.name for v in md3.modelVariables}
    assert [int(r[3]) for r in rows] == sorted(by_vr) == list(range(len(by_vr)))
    for name, size, first, vr in rows:
        assert by_vr[int(vr)] == name
        if name != "time":
            assert flat[int(first) : int(first) + int(size)] == [v2[m].valueReference for m in expected[name]], name


# the arrays of each FMU (docs/interfaces.md §5)
ARRAYS_OF = {
    "StagePlant": {"V", "pose_meas", "pose", "delta"},
    "DMPC": {"pose_ref", "pose_meas", "V"},
    "PID": {"pose_ref", "pose_meas", "V"},
    "Trajectory": {"pose_ref"},
}


@pytest.mark.parametrize("fmu", interfaces(), ids=FMU_NAMES)
def test_the_fmi3_description_of_each_interface_validates_whether_or_not_its_native_model_is_here(fmu, tmp_path):
    """The model description and the map come from the interface alone (no adapter instantiated)."""
    inputs = native.Inputs(DEFAULT_PARAMETER_FILE, load_parameters(), native.Generation())
    (tmp_path / "resources").mkdir()
    shutil.copyfile(DEFAULT_PARAMETER_FILE, tmp_path / "resources" / "stage6dof.toml")
    native.hooks(fmu).resources(tmp_path / "resources", DEFAULT_PARAMETER_FILE)
    inputs = inputs.with_resources(tmp_path / "resources")
    spec = native.generated_interface(fmu, inputs, kind("fmi3"))
    md, variables = native.model_description(spec, kind("fmi3"), inputs, spec.starts(inputs.context), ())
    (tmp_path / "modelDescription.xml").write_bytes(archive.set_guid(md, "{token}", "instantiationToken"))
    assert validate_fmu(str(tmp_path)) == []
    assert {v.name for v in variables if v.is_array} == ARRAYS_OF[fmu.name]
    header = fmi3.map_header(spec, variables)
    assert header.count("S6D_FMI3_") > len(variables) and f"S6D_FMI3_NVARS {len(variables)}u" in header


def test_units_carry_the_display_units(unpacked):
    md = read_model_description(str(unpacked[f"fmi3/{NAMES[0]}"] / "modelDescription.xml"))
    units = {u.name: {d.name: d.factor for d in u.displayUnits} for u in md.unitDefinitions}
    assert units["m"] == {"µm": 1e6} and units["rad"] == {"µrad": 1e6} and units["V"] == {} and "s" in units
    for v in md.modelVariables:
        assert v.displayUnit == {"m": "µm", "rad": "µrad"}.get(v.unit), v.name


@pytest.mark.parametrize("name", NAMES)
def test_build_and_model_description_validate_against_the_standards_schemas(unpacked, name):
    from lxml import etree

    folder = unpacked[f"fmi3/{name}"]
    build = etree.XMLSchema(file=str(SCHEMAS / "fmi3BuildDescription.xsd"))
    doc = etree.parse(str(folder / "sources" / "buildDescription.xml"))
    assert build.validate(doc), build.error_log
    model = etree.XMLSchema(file=str(SCHEMAS / "fmi3ModelDescription.xsd"))
    assert model.validate(etree.parse(str(folder / "modelDescription.xml"))), model.error_log
    for f in doc.iter("SourceFile"):
        assert (folder / "sources" / f.get("name")).is_file()
    f.attrib.pop("name")  # the schema is live: a SourceFile without its name is refused
    assert not build.validate(doc)


# --------------------------------------------------------------------------------------
# the same model behind both glues


def test_the_fmi3_plant_equals_the_native_fmi2_plant_bit_for_bit(unpacked):
    u, steps = _inputs(1500), _steps(1500)
    three = run_plant3(unpacked["fmi3/StagePlant"], u, steps)
    two = run_plant2(unpacked["native/StagePlant"], u, steps)
    assert three.shape == (1500, 18) and np.ptp(three[:, :6], axis=0).min() > 0  # noise on: every axis moves
    assert np.array_equal(three, two)


# --------------------------------------------------------------------------------------
# the sources build from buildDescription.xml alone


def _sources_only(fmu: Path, dest: Path) -> Path:
    """An empty folder with the FMU minus its binaries."""
    with zipfile.ZipFile(fmu) as z:
        for m in z.namelist():
            if not m.startswith("binaries/"):
                z.extract(m, dest)
    return dest


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is not installed")
def test_sources_build_in_an_empty_folder_with_fmpys_cmake_build(native_fmu_dirs, unpacked, tmp_path):
    from fmpy.build import build_platform_binary

    folder = _sources_only(native_fmu_dirs["fmi3"] / "StagePlant.fmu", tmp_path / "fmu")
    assert not (folder / "binaries").exists()
    (tmp_path / "build").mkdir()
    build_platform_binary(folder, tmp_path / "build")
    so = folder / "binaries" / fmi3.LINUX / "StagePlant.so"
    if shutil.which("nm"):  # built without -fvisibility=hidden: every other symbol is static (S6D_UNITY)
        assert _exported(so) == _fmi3_function_names()
    u, steps = _inputs(300), _steps(300)
    assert np.array_equal(run_plant3(folder, u, steps), run_plant3(unpacked["fmi3/StagePlant"], u, steps))


def compile_from_build_description(folder: Path) -> list[str]:
    """What a small importer does: compile every SourceFileSet's files as listed (language,
    compilerOptions, libraries) with all warnings as errors; returns the gcc command."""
    root = ET.parse(folder / "sources" / "buildDescription.xml").getroot()
    config = root.find("BuildConfiguration")
    model = config.get("modelIdentifier")
    cmd = ["gcc", "-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared", "-fvisibility=hidden"]
    for files in config.iter("SourceFileSet"):
        cmd += [f"-std={files.get('language').lower()}", *shlex.split(files.get("compilerOptions") or "")]
        cmd += [f"-I{folder / 'sources' / d.get('name')}" for d in files.iter("IncludeDirectory")]
        cmd += [str(folder / "sources" / f.get("name")) for f in files.iter("SourceFile")]
    out = folder / "binaries" / fmi3.LINUX / f"{model}.so"
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd += ["-o", str(out), *(f"-l{lib.get('name')}" for lib in config.iter("Library"))]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stderr[-4000:]}"
    return cmd


@pytest.mark.parametrize("name", NAMES)
def test_sources_build_by_a_driver_compiling_what_the_build_description_lists(
    native_fmu_dirs, unpacked, name, tmp_path
):
    folder = _sources_only(native_fmu_dirs["fmi3"] / f"{name}.fmu", tmp_path / name)
    cmd = compile_from_build_description(folder)
    assert "-Werror" in cmd and "-ffp-contract=off" in cmd and "-lm" in cmd
    md = read_model_description(str(folder / "modelDescription.xml"))
    inst = Instance(Binary(folder / "binaries" / fmi3.LINUX / f"{name}.so"), md.guid, folder)
    try:
        assert inst.c, inst.messages()
        inst.to_step_mode()
        assert inst.do_step(variables_of(folder).step_s) == (OK, (False, False, False, variables_of(folder).step_s))
    finally:
        inst.free()
    if name == "StagePlant":
        u, steps = _inputs(300), _steps(300)
        assert np.array_equal(run_plant3(folder, u, steps), run_plant3(unpacked["fmi3/StagePlant"], u, steps))


# --------------------------------------------------------------------------------------
# the build


def test_two_builds_are_byte_identical(native_fmu_dirs, tmp_path):
    assert build_main(["--kind", "fmi3", "--out", str(tmp_path)]) == 0
    for name in NAMES:
        again, first = tmp_path / "fmi3" / f"{name}.fmu", native_fmu_dirs["fmi3"] / f"{name}.fmu"
        assert again.read_bytes() == first.read_bytes(), name
        members = archive.read_members(first)
        token = read_model_description(str(first)).guid
        assert members["resources/fmu_guid.txt"].decode().strip() == token
        assert token.encode() in members[f"binaries/{fmi3.LINUX}/{name}.so"]  # compiled in
        assert token != read_model_description(str(native_fmu_dirs["native"] / f"{name}.fmu")).guid


def _fmi3_function_names() -> set[str]:
    text = (binary.fmi_header_dir() / "fmi3Functions.h").read_text()
    return set(re.findall(r"^#define (fmi3\w+)\s+fmi3FullName\(", text, re.M))


@pytest.mark.skipif(shutil.which("nm") is None, reason="binutils' nm is not installed")
@pytest.mark.parametrize("name", NAMES)
def test_the_binary_exports_the_fmi3_functions_and_nothing_else(unpacked, name):
    exported = _exported(unpacked[f"fmi3/{name}"] / "binaries" / fmi3.LINUX / f"{name}.so")
    assert exported == _fmi3_function_names() and len(exported) == 75


def _exported(so: Path) -> set[str]:
    out = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    return {line.split()[-1] for line in out.splitlines() if line.strip()}


# --------------------------------------------------------------------------------------
# the C host


@pytest.fixture(scope="module")
def host(tmp_path_factory) -> Path:
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    exe = tmp_path_factory.mktemp("fmi3_host") / "fmi3_host"
    cmd = [
        "gcc",
        "-std=c99",
        "-O1",
        "-g",
        "-Wall",
        "-Wextra",
        "-Werror",
        *binary.include_flags(),
        str(HOST_SRC),
        "-o",
        str(exe),
        "-ldl",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    return exe


def run_host(host: Path, folder: Path, u: np.ndarray, save_at: int, prefix: tuple[str, ...] = ()) -> tuple:
    """The host's rows: (first run, rerun from the state saved before step save_at), and the process."""
    v = {x.name: x.valueReference for x in read_model_description(str(folder / "modelDescription.xml")).modelVariables}
    args = [
        *prefix,
        str(host),
        "-s",
        str(save_at),
        "-i",
        f"{v['seed']}={SEED}",
        str(folder),
        "StagePlant",
        "1e-4",
        f"{v['V']}:6",
        f"{v['pose_meas']}:6",
        f"{v['pose']}:6",
        f"{v['delta']}:6",
    ]
    text = "\n".join(" ".join(repr(float(x)) for x in row) for row in u) + "\n"
    proc = subprocess.run(args, input=text, capture_output=True, text=True, timeout=1800, check=False)
    first = [ln.split() for ln in proc.stdout.splitlines() if ln and not ln.startswith("R ")]
    again = [ln.split()[1:] for ln in proc.stdout.splitlines() if ln.startswith("R ")]
    rows = np.array([[float(x) for x in r[1:]] for r in first]), np.array([[float(x) for x in r[1:]] for r in again])
    assert [int(r[0]) for r in first] == list(range(len(first)))
    assert [int(r[0]) for r in again] == list(range(save_at, save_at + len(again)))
    return rows, proc


def test_the_c_host_runs_the_plant_as_fmpy_does(host, unpacked):
    folder, u = unpacked["fmi3/StagePlant"], _inputs(400, seed=3)
    (first, again), proc = run_host(host, folder, u, 150)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert np.array_equal(first, run_plant3(folder, u, [1e-4] * len(u)))  # %.17g text: exact
    assert np.array_equal(again, first[150:])  # the state, serialised, in a fresh instance


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_the_c_host_loop_under_valgrind(host, unpacked):
    folder, u = unpacked["fmi3/StagePlant"], _inputs(3000, seed=4)
    supp = Path(__file__).resolve().parent / "c_host" / "glibc_tls.supp"  # glibc's TLS bookkeeping only
    valgrind = ("valgrind", "-q", "--error-exitcode=9", "--leak-check=full", "--errors-for-leak-kinds=all")
    valgrind += (f"--suppressions={supp}",)
    (first, again), proc = run_host(host, folder, u, 1000, valgrind)
    assert proc.returncode == 0, proc.stderr[-5000:]
    assert "==" not in proc.stderr, proc.stderr[-5000:]  # valgrind -q says nothing when nothing is wrong
    assert np.array_equal(first, run_plant3(folder, u, [1e-4] * len(u))) and np.array_equal(again, first[1000:])
