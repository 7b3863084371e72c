"""FMU state: save, restore, serialise into a fresh process, and hostile bytes (INTERFACES.md §5).

Every FMU (noise on for the plant; OSQP steps for the DMPC): a state saved at step k,
restored after the run went on to N — in the same process and serialised into a fresh
one — reruns bit for bit. Crafted bytes (a pickle that would create a file, random
bytes, truncations, lengths that claim gigabytes, another FMU's state, another layout
version, one flipped bit) give fmi2Error naming why, create no file, allocate nothing
large, leave the instance in the error state, and a good state recovers it.
"""

from __future__ import annotations

import ctypes
import os
import pickle
import resource
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from stage6dof.plant_model.conventions import FMU_NAMES
from tests.fmi2_driver import ERROR, OK, Binary, Instance, unpack
from tests.fmu_state_runner import run_from_state, signals, step_rows

ROOT = Path(__file__).resolve().parents[1]
K, N = 25, 60


def _inputs(name: str, n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    if name == "StagePlant":
        return 50.0 + 30.0 * rng.standard_normal((n, 6))
    if name in ("DMPC", "PID"):  # reference (a 5 µm x step: saturates, OSQP), measured pose (noise)
        ref = np.zeros((n, 6))
        ref[:, 0] = 5e-6
        return np.hstack([ref, 1e-8 * rng.standard_normal((n, 6))])
    return np.zeros((n, 0))


class Case:
    def __init__(self, fmu_dir: Path, name: str, tmp: Path) -> None:
        self.name = name
        self.folder = unpack(fmu_dir / f"{name}.fmu", tmp / name)
        self.guid = read_model_description(str(self.folder / "modelDescription.xml")).guid
        self.binary = Binary(self.folder / "binaries" / "linux64" / f"{name}.so")
        self.inputs = _inputs(name, N)

    def instance(self) -> Instance:
        inst = Instance(self.binary, self.guid, self.folder)
        assert inst.c, inst.messages()
        return inst

    def first_run(self) -> tuple[bytes, np.ndarray, Instance]:
        """Steps 0 … K−1, the state at K, then K … N−1 (returned with the live instance)."""
        inst = self.instance()
        if self.name == "StagePlant":  # noise on with a seed of its own: the state carries the stream
            assert inst.f("SetInteger", (ctypes.c_uint * 1)(0), 1, (ctypes.c_int * 1)(3)) == OK
        inst.to_step_mode()
        step_rows(inst, self.folder, self.inputs[:K], 0)
        state = inst.get_state_bytes()
        return state, step_rows(inst, self.folder, self.inputs, K), inst


@pytest.fixture(scope="module")
def cases(fmu_dir, tmp_path_factory) -> dict[str, Case]:
    tmp = tmp_path_factory.mktemp("state")
    return {n: Case(fmu_dir, n, tmp) for n in FMU_NAMES}


@pytest.mark.parametrize("name", FMU_NAMES)
def test_restore_reruns_bit_for_bit_in_process_and_in_a_fresh_one(cases, name, tmp_path):
    case = cases[name]
    state, first, inst = case.first_run()
    try:
        assert inst.set_state_bytes(state) == OK, inst.messages()  # rollback of the same instance
        again = step_rows(inst, case.folder, case.inputs, K)
    finally:
        inst.free()
    assert np.array_equal(first, again)
    other = run_from_state(case.folder, name, case.guid, state, case.inputs, K)  # a fresh instance
    assert np.array_equal(first, other)
    (tmp_path / "state.bin").write_bytes(state)
    np.save(tmp_path / "inputs.npy", case.inputs)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "tests.fmu_state_runner",
            str(case.folder),
            name,
            case.guid,
            str(tmp_path / "state.bin"),
            str(tmp_path / "inputs.npy"),
            str(K),
            str(tmp_path / "out.npy"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert np.array_equal(first, np.load(tmp_path / "out.npy"))
    if name == "DMPC":  # the stretch after the state holds OSQP steps (solver_status 1 or 2)
        _, outs, _, _ = signals(case.folder)
        assert np.isin(first[:, len(outs)], (1, 2)).any()


# --------------------------------------------------------------------------------------
# hostile bytes


class _CreatesAFile:
    def __reduce__(self):
        return (os.system, (f"touch {MARKER}",))


MARKER = Path("/tmp/stage6dof_pickle_ran")


def _with_crc(body: bytes) -> bytes:
    return body + struct.pack("<I", zlib.crc32(body))


def _crafted(good: bytes, other: bytes) -> dict[str, bytes]:
    body = good[:-4]
    head = 8 + 4 + 4 + struct.unpack_from("<I", good, 12)[0] + 8 + 4  # up to the record count
    first_record = head + 4
    nlen = struct.unpack_from("<H", good, first_record)[0]
    dims_at = first_record + 2 + nlen + 2  # name length, name, type, ndim
    big_dims = bytearray(body)
    struct.pack_into("<Q", big_dims, dims_at, 1 << 40)  # a shape that claims terabytes
    big_len = bytearray(body)
    ndim = good[first_record + 2 + nlen + 1]
    struct.pack_into("<Q", big_len, dims_at + 8 * ndim, 1 << 33)  # a byte length that claims 8 GiB
    many = bytearray(body)
    struct.pack_into("<I", many, head, 1_000_000)  # a record count far above the bound
    version = bytearray(body)
    struct.pack_into("<I", version, 8, 99)
    flipped = bytearray(good)
    flipped[len(good) // 2] ^= 0x10
    rng = np.random.default_rng(0)
    return {
        "pickle": pickle.dumps(_CreatesAFile()),
        "random": rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(),
        "random with our magic": b"S6DSTATE" + rng.integers(0, 256, 200, dtype=np.uint8).tobytes(),
        "empty": b"",
        "truncated": good[: len(good) // 2],
        "one byte short": good[:-1],
        "claims terabytes (shape)": _with_crc(bytes(big_dims)),
        "claims 8 GiB (length)": _with_crc(bytes(big_len)),
        "a million records": _with_crc(bytes(many)),
        "layout version 99": _with_crc(bytes(version)),
        "one bit flipped": bytes(flipped),
        "another FMU's state": other,
    }


def _reasons() -> dict[str, str]:
    return {
        "pickle": "not a stage6dof FMU state",
        "random": "not a stage6dof FMU state",
        "random with our magic": "CRC-32",
        "empty": "not a stage6dof FMU state",
        "truncated": "CRC-32",
        "one byte short": "CRC-32",
        "claims terabytes (shape)": "does not match its shape or the bytes left",
        "claims 8 GiB (length)": "does not match its shape or the bytes left",
        "a million records": "record count",
        "layout version 99": "layout version 99",
        "one bit flipped": "CRC-32",
        "another FMU's state": "a state of another FMU",
    }


@pytest.mark.parametrize("name", FMU_NAMES)
def test_crafted_states_are_refused_and_a_good_one_recovers(cases, name):
    case = cases[name]
    other = cases["PID" if name != "PID" else "DMPC"]
    good, first, inst = case.first_run()
    other_state, _, other_inst = other.first_run()
    other_inst.free()
    MARKER.unlink(missing_ok=True)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    try:
        for label, data in _crafted(good, other_state).items():
            inst.log.clear()
            assert inst.set_state_bytes(data) == ERROR, label
            assert _reasons()[label] in inst.messages(), (label, inst.messages())
            assert inst.do_step(case_step(case)) == ERROR  # the error state…
            assert inst.set_state_bytes(good) == OK, inst.messages()  # …which a good state leaves
        assert np.array_equal(step_rows(inst, case.folder, case.inputs, K), first)  # nothing of it changed
    finally:
        inst.free()
    assert not MARKER.exists(), "a state's bytes ran as code"
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss_before
    assert grown_kib < 200_000, f"refusing the crafted states grew the process by {grown_kib} KiB"


def case_step(case: Case) -> float:
    return signals(case.folder)[3]


def test_records_of_the_right_container_but_the_wrong_shape_are_refused(cases):
    """A state whose container is sound but whose records do not fit the model (the model's check)."""
    case = cases["DMPC"]
    good, _, inst = case.first_run()
    try:
        body = bytearray(good[:-4])
        at = body.find(b"model.xi")
        assert at > 0
        body[at + len("model.")] = ord("z")  # model.zi: a record this FMU does not know, one it lacks
        inst.log.clear()
        assert inst.set_state_bytes(_with_crc(bytes(body))) == ERROR
        assert "state record model.xi is missing" in inst.messages()
        assert inst.set_state_bytes(good) == OK
    finally:
        inst.free()


@pytest.mark.slow
def test_random_mutations_of_a_state_under_valgrind(cases, tmp_path):
    """10 000 mutations of a valid state (flipped bits, cut, spliced, CRC fixed or not) in the C
    fixture model's binary under valgrind: every one refused or restored, no invalid access."""
    import shutil

    if shutil.which("valgrind") is None:
        pytest.skip("valgrind is not installed")
    script = ROOT / "tests" / "c_host" / "state_fuzz.c"
    c_dir = ROOT / "fmus" / "c"
    exe = tmp_path / "state_fuzz"
    proc = subprocess.run(
        [
            "gcc",
            "-std=c99",
            "-O1",
            "-g",
            "-Wall",
            "-Wextra",
            "-Werror",
            f"-I{c_dir}",
            f"-I{ROOT / 'plant_model' / 'c'}",
            '-DS6D_FMU_GUID="{fuzz}"',
            str(script),
            str(c_dir / "s6d_state.c"),
            "-o",
            str(exe),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    good = cases["DMPC"].first_run()
    state = good[0]
    good[2].free()
    (tmp_path / "good.bin").write_bytes(state)
    guid = cases["DMPC"].guid
    run = subprocess.run(
        [
            "valgrind",
            "--error-exitcode=9",
            "--leak-check=full",
            "-q",
            str(exe),
            str(tmp_path / "good.bin"),
            guid,
            "10000",
        ],
        capture_output=True,
        text=True,
        timeout=1200,
        check=False,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-4000:]
    assert "mutations: 10000" in run.stdout


def test_a_non_finite_plant_state_is_named_at_the_next_step(cases):
    """A sound container whose plant state holds a NaN (crafted, CRC recomputed): the next
    step is fmi2Error naming the plant and the first non-finite quantity, not a NaN output."""
    case = cases["StagePlant"]
    good, _, inst = case.first_run()
    try:
        body = bytearray(good[:-4])
        at = body.find(b"model.x") + len("model.x")
        ndim = body[at + 1]
        data = at + 2 + 8 * ndim + 8  # type, ndim, dims, byte length
        struct.pack_into("<d", body, data, float("nan"))
        assert inst.set_state_bytes(_with_crc(bytes(body))) == OK, inst.messages()
        inst.time = K * case_step(case)
        inst.log.clear()
        assert inst.do_step(case_step(case)) == ERROR
        assert "StagePlant: non-finite x (true pose) = nan" in inst.messages(), inst.messages()
    finally:
        inst.free()
