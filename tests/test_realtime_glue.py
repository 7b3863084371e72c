"""The native FMUs as a real-time target takes them (docs/realtime.md).

- No file system at instantiation (§2): each native FMU of both kinds runs in fmpy with
  its resources/ folder removed from the archive, and the C host's loop runs with a NULL
  fmuResourceLocation — the same rows as with them; a NULL, empty, other-scheme or missing
  location instantiates, a folder whose fmu_guid.txt names another FMU is still refused.
- The host's memory (§3): with counting allocateMemory/freeMemory callbacks, every block
  an FMU takes (instances, models, strings, FMU states and their bytes) comes from them
  and goes back, and no FMU code calls malloc, calloc or realloc itself; a static-memory
  build (-DS6D_STATIC_MEMORY) takes nothing from either, refuses a second instance and
  gives the same rows.
- sources/ is a plain set (§4): ``cc -shared sources/*.c`` builds each FMU of both kinds
  (c99 and c11), and the binary gives the shipped binary's rows.
- The same bits (§5): an x87 build is refused at compile time.
- A restored state's mode fits the instance (§6): a state taken while Instantiated, its
  mode patched to step mode and its CRC recomputed, is refused naming the record — and
  the reverse.
"""

from __future__ import annotations

import ctypes
import shutil
import struct
import subprocess
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from tests import fmi3_driver as f3
from tests import native_host as nh
from tests import realtime_glue as rg
from tests.fmi2_driver import ERROR, OK, Binary, Instance, unpack

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")

N_STEPS = 3000
FMUS = ("StagePlant", "DMPC", "PID", "Trajectory")


@pytest.fixture(scope="module")
def work(native_fmu_dir, tmp_path_factory) -> dict:
    tmp = tmp_path_factory.mktemp("realtime")
    fmus = rg.unpack_all(native_fmu_dir, tmp / "fmus")
    return {
        "tmp": tmp,
        "fmus": fmus,
        "host": rg.compile_host(tmp / "fmi_host_count", count_malloc=True),
        "plans": {c: rg.loop_plans(fmus, tmp / f"plans_{c}", N_STEPS, c) for c in ("DMPC", "PID")},
    }


def _run(work: dict, plans: list[Path], name: str, *flags: str) -> tuple[np.ndarray, str]:
    record = work["tmp"] / f"{name}.bin"
    proc = nh.run_host(work["host"], plans, "-q", *flags, record=record)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return np.fromfile(record, dtype=np.float64), proc.stderr


@pytest.fixture(scope="module")
def reference_rows(work) -> dict[str, np.ndarray]:
    """The loop's rows with the shipped binaries, resources given, the C library's memory."""
    return {c: _run(work, work["plans"][c], f"reference_{c}")[0] for c in work["plans"]}


# --------------------------------------------------------------------------------------
# §2 no file system


def _without_resources(fmu: Path, out: Path) -> Path:
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if not item.filename.startswith("resources/"):
                dst.writestr(item, src.read(item))
    return out


@pytest.mark.parametrize("kind", ["native", "fmi3"])
@pytest.mark.parametrize("name", FMUS)
def test_fmpy_runs_each_native_fmu_without_its_resources(native_fmu_dirs, tmp_path, kind, name):
    fmu = native_fmu_dirs[kind] / f"{name}.fmu"
    bare = _without_resources(fmu, tmp_path / f"{name}.fmu")
    with zipfile.ZipFile(bare) as z:
        assert not [n for n in z.namelist() if n.startswith("resources/")]
    outputs = [v.name for v in read_model_description(str(fmu)).modelVariables if v.causality == "output"]
    runs = [
        simulate_fmu(str(f), stop_time=0.02, step_size=1e-4, output_interval=1e-4, output=outputs, validate=False)
        for f in (fmu, bare)
    ]
    assert len(runs[0]) == len(runs[1]) > 100
    for column in runs[0].dtype.names:
        np.testing.assert_array_equal(runs[1][column], runs[0][column], err_msg=f"{kind}/{name}.{column}")


LOCATIONS = {"NULL": None, "empty": "", "another scheme": "http://example.org/resources", "missing": "MISSING"}


def _location(folder: Path, kind: str, which: str) -> bytes | None:
    """A resource location of ``which`` sort: FMI 2.0 a URI, FMI 3.0 a path (no scheme to vary)."""
    loc = LOCATIONS[which]
    if loc == "MISSING":
        missing = folder / "no_such_folder"
        return (missing.as_uri() if kind == "native" else f"{missing}/").encode()
    return None if loc is None else loc.encode()


@pytest.mark.parametrize(
    ("kind", "which"),
    # FMI 3.0's resourcePath is a path, not a URI: no other scheme to give
    [(k, w) for k in ("native", "fmi3") for w in LOCATIONS if not (k == "fmi3" and w == "another scheme")],
)
def test_any_resource_location_the_standard_allows_instantiates_and_steps(native_fmu_dirs, tmp_path, kind, which):
    folder = unpack(native_fmu_dirs[kind] / "StagePlant.fmu", tmp_path / "StagePlant")
    token = plant_guid(folder)
    if kind == "native":
        inst = Instance(Binary(folder / "binaries" / "linux64" / "StagePlant.so"), token, folder)
        inst.free()
        inst.c = inst.binary.lib.fmi2Instantiate(
            b"inst", 1, token.encode(), _location(folder, kind, which), ctypes.byref(inst._cb), 0, 0
        )
    else:
        inst = f3.Instance(f3.Binary(folder / "binaries" / "x86_64-linux" / "StagePlant.so"), token, folder)
        inst.free()
        inst.resource_path = lambda resources=None: _location(folder, kind, which)  # type: ignore[method-assign]
        inst.c = inst.instantiate(token)
    try:
        assert inst.c, f"{kind}, {which} resource location: {inst.messages()}"
        inst.to_step_mode()
        status = inst.do_step(1e-4)
        assert (status if kind == "native" else status[0]) == OK, inst.messages()
    finally:
        inst.free()


def test_a_resources_folder_of_another_fmu_is_still_refused(native_fmu_dir, tmp_path):
    """The one file check left (docs/realtime.md §2): a readable fmu_guid.txt naming another GUID."""
    folder = unpack(native_fmu_dir / "StagePlant.fmu", tmp_path / "StagePlant")
    (folder / "resources").mkdir(exist_ok=True)
    (folder / "resources" / "fmu_guid.txt").write_text("{another-fmus-guid}\n")
    inst = Instance(Binary(folder / "binaries" / "linux64" / "StagePlant.so"), plant_guid(folder), folder)
    try:
        assert not inst.c and "another-fmus-guid" in inst.messages(), inst.messages()
    finally:
        inst.free()


@pytest.mark.parametrize("controller", ["DMPC", "PID"])
def test_c_host_loop_with_a_null_resource_location_gives_the_same_rows(work, reference_rows, controller):
    rows, _ = _run(work, work["plans"][controller], f"null_{controller}", "-n")
    assert rows.size == reference_rows[controller].size > N_STEPS
    np.testing.assert_array_equal(rows, reference_rows[controller])


# --------------------------------------------------------------------------------------
# §3 the host's memory


@pytest.mark.parametrize("controller", ["DMPC", "PID"])
def test_every_allocation_goes_through_the_hosts_callbacks_and_back(work, reference_rows, controller):
    plans = work["plans"][controller]
    rows, stderr = _run(work, plans, f"memory_{controller}", "-a", "-g", str(rg.STATE_CALLS_EVERY))
    np.testing.assert_array_equal(rows, reference_rows[controller])  # the state round trips change nothing
    mem = rg.memory_line(stderr)
    round_trips = 3 * N_STEPS // rg.STATE_CALLS_EVERY
    assert mem["allocs"] >= 4 * round_trips, mem  # the states and their bytes came from the callbacks
    assert mem["frees"] == mem["allocs"] and mem["live_bytes"] == 0, mem
    assert mem["stray"] == 0, f"FMU code called the C library's allocator {mem['stray']} times: {mem}"
    assert mem["peak_bytes"] > 100_000, mem  # the DMPC's model block is among them


def test_stepping_allocates_nothing(work, tmp_path):
    counts = []
    for n in (N_STEPS // 10, N_STEPS):
        plans = rg.loop_plans(work["fmus"], tmp_path / f"plans_{n}", n)
        counts.append(rg.memory_line(_run(work, plans, f"steps_{n}", "-a")[1]))
    assert counts[0]["allocs"] == counts[1]["allocs"] > 0, counts
    assert counts[0]["peak_bytes"] == counts[1]["peak_bytes"], counts


def test_the_counting_host_sees_an_allocation_that_bypasses_the_callbacks(work, tmp_path):
    """The stray count can fail: the plant built with s6d_mem.h's redirect undone (its value
    table then calls the C library's allocator) is caught."""
    plant = work["fmus"]["plant"]
    sources = tmp_path / "sources"
    shutil.copytree(plant.folder / "sources", sources)
    unity = sources / "StagePlant.c"
    undo = '#include "s6d_mem.h"\n#undef malloc\n#undef calloc\n#undef realloc\n#undef free\n'
    unity.write_text(unity.read_text().replace('#include "s6d_stageplant.c"', undo + '#include "s6d_stageplant.c"'))
    out = rg.compile_sources(tmp_path, tmp_path / "StagePlant.so")
    fmus = dict(work["fmus"], plant=rg.with_binary(plant, out, tmp_path / "plant"))
    _, stderr = _run(work, rg.loop_plans(fmus, tmp_path / "plans", 100), "stray", "-a")
    assert rg.memory_line(stderr)["stray"] > 0


def _static_loop(work: dict, tmp: Path, controller: str) -> dict[str, nh.Unpacked]:
    """The loop's FMUs (and the PID) with binaries built from sources/ with -DS6D_STATIC_MEMORY."""
    fmus = dict(work["fmus"])
    for key in ("controller" if controller == "DMPC" else "pid", "plant", "trajectory"):
        u = fmus[key]
        so = rg.compile_sources(u.folder, tmp / f"{u.model_id}.so", flags=("-DS6D_STATIC_MEMORY",))
        undefined = subprocess.run(["nm", "-D", "--undefined-only", str(so)], capture_output=True, text=True).stdout
        libc = {w for w in undefined.split() if w.split("@")[0] in ("malloc", "calloc", "realloc", "free")}
        assert not libc, f"the static build of {u.model_id} still imports {sorted(libc)}"
        fmus[key] = rg.with_binary(u, so, tmp / u.model_id)
    return fmus


@pytest.mark.parametrize("controller", ["DMPC", "PID"])
def test_a_static_memory_build_takes_nothing_from_the_host_or_the_c_library(work, reference_rows, tmp_path, controller):
    fmus = _static_loop(work, tmp_path, controller)
    plans = rg.loop_plans(fmus, tmp_path / "plans", N_STEPS, controller)
    rows, stderr = _run(work, plans, f"static_{controller}", "-a", "-g", str(rg.STATE_CALLS_EVERY))
    np.testing.assert_array_equal(rows, reference_rows[controller])
    mem = rg.memory_line(stderr)
    assert mem["allocs"] == 0 and mem["stray"] == 0, mem


def test_a_static_memory_build_refuses_a_second_instance(work, tmp_path):
    plant = work["fmus"]["plant"]
    so = rg.compile_sources(plant.folder, tmp_path / "StagePlant.so", flags=("-DS6D_STATIC_MEMORY",))
    folder = rg.with_binary(plant, so, tmp_path / "StagePlant").folder
    binary, guid = Binary(folder / "binaries" / "linux64" / "StagePlant.so"), plant_guid(folder)
    first = Instance(binary, guid, folder, name="first")
    second = Instance(binary, guid, folder, name="second")
    try:
        assert first.c and not second.c
        assert "one instance at a time" in second.messages() and "S6D_STATIC_MEMORY" in second.messages()
        first.to_step_mode()
        assert first.do_step(1e-4) == OK, first.messages()
        first.free()
        third = Instance(binary, guid, folder, name="third")  # the one instance freed: another may live
        assert third.c, third.messages()
        third.free()
    finally:
        first.free()


def plant_guid(folder: Path) -> str:
    return read_model_description(str(folder / "modelDescription.xml")).guid


# --------------------------------------------------------------------------------------
# §4 a plain set of sources, §5 no x87


@pytest.mark.parametrize("kind", ["native", "fmi3"])
@pytest.mark.parametrize("std", ["c99", "c11"])
def test_sources_compile_as_a_plain_set(native_fmu_dirs, tmp_path, kind, std):
    for name in FMUS:
        folder = unpack(native_fmu_dirs[kind] / f"{name}.fmu", tmp_path / name)
        so = rg.compile_sources(folder, tmp_path / f"{name}.so", flags=(f"-std={std}",))
        lib = ctypes.CDLL(str(so))
        entry = "fmi2Instantiate" if kind == "native" else "fmi3InstantiateCoSimulation"
        assert hasattr(lib, entry), f"{kind}/{name}: no {entry}"


def test_sources_as_a_plain_set_give_the_shipped_rows(work, reference_rows, tmp_path):
    fmus = dict(work["fmus"])
    for key in ("controller", "plant", "trajectory"):
        u = fmus[key]
        fmus[key] = rg.with_binary(u, rg.compile_sources(u.folder, tmp_path / f"{u.model_id}.so"), tmp_path / key)
    rows, _ = _run(work, rg.loop_plans(fmus, tmp_path / "plans", N_STEPS), "plain")
    np.testing.assert_array_equal(rows, reference_rows["DMPC"])


@pytest.mark.parametrize("name", FMUS)
def test_an_x87_build_is_refused_at_compile_time(work, tmp_path, name):
    u = work["fmus"][{"StagePlant": "plant", "DMPC": "controller", "PID": "pid", "Trajectory": "trajectory"}[name]]
    unity = u.folder / "sources" / f"{name}.c"
    cmd = ["gcc", "-mfpmath=387", "-fsyntax-only", f"-I{u.folder / 'sources'}", str(unity)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode != 0 and "without excess precision" in proc.stderr, proc.stderr[-2000:]


# --------------------------------------------------------------------------------------
# §6 a restored state's mode


def _patched_mode(state: bytes, mode: int) -> bytes:
    """The state with its header's mode replaced and the CRC recomputed (s6d_state.h's layout)."""
    (guid_len,) = struct.unpack_from("<I", state, 12)
    at = 16 + guid_len + 8
    body = state[:at] + struct.pack("<I", mode) + state[at + 4 : -4]
    return body + struct.pack("<I", zlib.crc32(body))


@pytest.mark.parametrize("name", FMUS)
def test_a_state_whose_mode_does_not_fit_its_records_is_refused(native_fmu_dir, tmp_path, name):
    folder = unpack(native_fmu_dir / f"{name}.fmu", tmp_path / name)
    binary, guid = Binary(folder / "binaries" / "linux64" / f"{name}.so"), plant_guid(folder)
    inst = Instance(binary, guid, folder)
    try:
        instantiated = inst.get_state_bytes()
        assert inst.set_state_bytes(_patched_mode(instantiated, 1)) == OK, inst.messages()  # the patch is sound
        inst.log.clear()
        assert inst.set_state_bytes(_patched_mode(instantiated, 3)) == ERROR
        assert "fmu.has_model = 0" in inst.messages() and "mode 3" in inst.messages(), inst.messages()
        assert inst.f("DoStep", 0.0, 1e-4, 1) == ERROR  # refused by the state machine, no model dereferenced
        assert inst.f("Reset") == OK
        inst.to_step_mode()
        stepping = inst.get_state_bytes()
        inst.log.clear()
        assert inst.set_state_bytes(_patched_mode(stepping, 1)) == ERROR
        assert "fmu.has_model = 1" in inst.messages() and "mode 1" in inst.messages(), inst.messages()
    finally:
        inst.free()
