"""FMU state: save, restore, serialise into a fresh process, and hostile bytes (docs/interfaces.md §5).

Every FMU, Python and native FMI 2.0 (noise on for the plant; OSQP steps for the DMPC): a state saved at step k,
restored after the run went on to N — in the same process and serialised into a fresh
one — reruns bit for bit. Crafted bytes (a pickle that would create a file, random
bytes, truncations, lengths that claim gigabytes, another FMU's state, another layout
version, one flipped bit) give fmi2Error naming why, create no file, allocate nothing
large, leave the instance in the error state, and a good state recovers it.
"""

from __future__ import annotations

import ctypes
import math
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

from stage6dof.fmus import binary
from stage6dof.fmus.kinds import FMI2_KINDS
from stage6dof.plant_model.conventions import FMU_NAMES
from stage6dof.plant_model.plant import NOISE_BLOCK
from tests.fmi2_driver import ERROR, OK, Binary, Instance, unpack
from tests.fmu_state_runner import run_from_state, signals, step_rows

ROOT = Path(__file__).resolve().parents[1]
K, N = 25, 60
KINDS = FMI2_KINDS  # FMI 3.0: test_fmi3.py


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
    def __init__(self, fmu_dir: Path, name: str, tmp: Path, kind: str) -> None:
        self.name, self.kind = name, kind
        self.folder = unpack(fmu_dir / f"{name}.fmu", tmp / fmu_dir.name / name)
        self.guid = read_model_description(str(self.folder / "modelDescription.xml")).guid
        self.binary = Binary(self.folder / "binaries" / "linux64" / f"{name}.so")
        self.inputs = _inputs(name, N)

    def vr(self, variable: str) -> int:
        md = read_model_description(str(self.folder / "modelDescription.xml"))
        return next(v.valueReference for v in md.modelVariables if v.name == variable)

    def instance(self) -> Instance:
        inst = Instance(self.binary, self.guid, self.folder)
        assert inst.c, inst.messages()
        return inst

    def first_run(self, overrides: str = "") -> tuple[bytes, np.ndarray, Instance]:
        """Steps 0 … K−1, the state at K, then K … N−1 (returned with the live instance)."""
        inst = self.instance()
        if self.name == "StagePlant":  # noise on with a seed of its own: the state carries the stream
            assert inst.f("SetInteger", (ctypes.c_uint * 1)(0), 1, (ctypes.c_int * 1)(3)) == OK
        if overrides:
            text = (ctypes.c_char_p * 1)(overrides.encode())
            assert inst.f("SetString", (ctypes.c_uint * 1)(self.vr("parameter_overrides")), 1, text) == OK
        inst.to_step_mode()
        step_rows(inst, self.folder, self.inputs[:K], 0)
        state = inst.get_state_bytes()
        return state, step_rows(inst, self.folder, self.inputs, K), inst


@pytest.fixture(scope="module")
def all_cases(fmu_dir, native_fmu_dir, tmp_path_factory) -> dict[str, dict[str, Case]]:
    """kind → name → Case: the Python FMUs and the native FMI 2.0 FMUs (fmus/native.py)."""
    tmp = tmp_path_factory.mktemp("state")
    return {
        kind: {n: Case(d, n, tmp, kind) for n in FMU_NAMES}
        for kind, d in (("python", fmu_dir), ("native", native_fmu_dir))
    }


@pytest.fixture(params=KINDS)
def cases(all_cases, request) -> dict[str, Case]:
    return all_cases[request.param]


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
def test_random_mutations_of_a_state_under_valgrind(all_cases, tmp_path):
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
            *binary.include_flags(),
            '-DS6D_FMU_GUID="{fuzz}"',
            str(script),
            str(c_dir / "s6d_state.c"),
            str(c_dir / "s6d_mem.c"),
            "-o",
            str(exe),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    good = all_cases["python"]["DMPC"].first_run()
    state = good[0]
    good[2].free()
    (tmp_path / "good.bin").write_bytes(state)
    guid = all_cases["python"]["DMPC"].guid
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


NON_FINITE_X = {"python": "StagePlant: non-finite ", "native": "StagePlant: pose "}
OVERRIDES = "zeta = 0.03\nk_t = 3.5e6"
# how each kind names the overridden parameters in the message (the adapter: the text; C: name = value)
OVERRIDES_NAMED = {"python": ("parameter_overrides " + repr(OVERRIDES),), "native": ("k_t = 3.5e+06", "zeta = 0.03")}


def test_a_non_finite_plant_state_is_named_at_the_next_step(cases):
    """A sound container whose plant state holds a finite x of 1.7e308 (crafted, CRC recomputed;
    a NaN is refused at restore: test_hostile_states.py): the next step is fmi2Error naming
    the plant, the first non-finite quantity and the overridden parameters, not a NaN output,
    in both kinds alike."""
    case = cases["StagePlant"]
    good, _, inst = case.first_run(OVERRIDES)
    try:
        head, records = _parse(good)
        records = [_with_value(r, 0, 1.7e308) if r[0] == "model.x" else r for r in records]
        assert inst.set_state_bytes(_build(head, records)) == OK, inst.messages()
        inst.time = K * case_step(case)
        inst.log.clear()
        assert inst.do_step(case_step(case)) == ERROR
        text = inst.messages()
        assert NON_FINITE_X[case.kind] in text, text
        for named in OVERRIDES_NAMED[case.kind]:
            assert named in text, (named, text)
        assert inst.set_state_bytes(good) == OK, inst.messages()  # a good state recovers it
        inst.time = K * case_step(case)
        assert inst.do_step(case_step(case)) == OK, inst.messages()
    finally:
        inst.free()


# --------------------------------------------------------------------------------------
# records in a sound container that do not fit the model's own restore


def _parse(state: bytes) -> tuple[bytes, list[tuple[str, int, tuple[int, ...], bytes]]]:
    """(header up to the record count, [(name, type, dims, data)]) of a serialised state (fmus/c/s6d_state.h)."""
    at = 16 + struct.unpack_from("<I", state, 12)[0] + 8 + 4
    head, count = state[:at], struct.unpack_from("<I", state, at)[0]
    at += 4
    records = []
    for _ in range(count):
        nlen = struct.unpack_from("<H", state, at)[0]
        name = state[at + 2 : at + 2 + nlen].decode()
        at += 2 + nlen
        rtype, ndim = state[at], state[at + 1]
        dims = struct.unpack_from(f"<{ndim}Q", state, at + 2)
        at += 2 + 8 * ndim
        size = struct.unpack_from("<Q", state, at)[0]
        records.append((name, rtype, dims, state[at + 8 : at + 8 + size]))
        at += 8 + size
    assert at == len(state) - 4
    return head, records


def _build(head: bytes, records: list[tuple[str, int, tuple[int, ...], bytes]]) -> bytes:
    """The serialised state of ``records`` (lengths and CRC consistent: the container check passes)."""
    out = bytearray(head) + struct.pack("<I", len(records))
    for name, rtype, dims, data in records:
        out += struct.pack("<H", len(name)) + name.encode() + bytes([rtype, len(dims)])
        out += struct.pack(f"<{len(dims)}Q", *dims) + struct.pack("<Q", len(data)) + data
    return _with_crc(bytes(out))


def _with_value(record, index: int, value: float | int):
    """``record`` with element ``index`` replaced (f64 records a double, i64 an integer)."""
    name, rtype, dims, data = record
    item = struct.pack("<d", value) if rtype == 1 else struct.pack("<q", value)
    return name, rtype, dims, data[: 8 * index] + item + data[8 * index + 8 :]


def _edit(records, name: str, how):
    assert any(r[0] == name for r in records), name
    return [how(r) if r[0] == name else r for r in records]


def _shorter(r):
    return r[0], r[1], (r[2][0] - 1,), r[3][:-8]


def _retyped(r):
    return r[0], 3, r[2], r[3]  # f64 → u64: same bytes, another type


def _two_dims(r):
    return r[0], r[1], (1, r[2][0]), r[3]


# model → the model record whose shape is altered, its element count
SHAPED = {
    "StagePlant": ("model.x", 36),
    "DMPC": ("model.xi", 24),
    "PID": ("model.u", 6),
    "Trajectory": ("model.step_s", 1),
}
# model → (label, record, element, value, why): values the model's own check refuses
VALUES = {
    "StagePlant": [
        ("noise index below 0", "model.noise_index", 0, -(10**12), f"noise_index must lie in 0 … {NOISE_BLOCK}"),
        ("noise index past the block", "model.noise_index", 0, NOISE_BLOCK + 1, "noise_index must lie in 0 …"),
    ],
    "DMPC": [
        ("NaN in xi", "model.xi", 3, math.nan, "DMPC state: xi, u_prev, preview, du and y must be finite"),
        ("inf in y", "model.y", 47, math.inf, "DMPC state: xi, u_prev, preview, du and y must be finite"),
        ("rho < 0", "model.rho", 0, -1.0, "DMPC state: rho must be a finite number > 0"),
        ("preview count 10⁹", "model.preview_count", 0, 10**9, "DMPC state: preview_count must lie in 0 …"),
        ("solver status 7", "model.solver_status", 0, 7, "is not a DMPC status"),
    ],
    "PID": [
        ("NaN in u", "model.u", 2, math.nan, "PID state: u and e must be finite (leg 3)"),
        ("inf in e", "model.e", 5, -math.inf, "PID state: u and e must be finite (leg 6)"),
    ],
    "Trajectory": [
        ("NaN start", "model.start_s", 0, math.nan, "Trajectory state: start_s must be finite"),
        ("negative step", "model.step_s", 0, -1e-4, "step_s finite and >= 0"),
    ],
}


def _native_crafted(name: str, good: bytes) -> list[tuple[str, bytes, str]]:
    """(label, state, what the refusal names) of records whose shape, type or count a native model's restore refuses."""
    head, records = _parse(good)
    rec, count = SHAPED[name]
    expected = f"expected type 1 rank 1 ({count} elements first axis)"
    model = [r for r in records if r[0].startswith("model.")]
    return [
        (
            "one element short",
            _build(head, _edit(records, rec, _shorter)),
            f"record {rec} has type 1 rank 1, {expected}",
        ),
        ("u64 for f64", _build(head, _edit(records, rec, _retyped)), f"record {rec} has type 3 rank 1, {expected}"),
        ("rank 2", _build(head, _edit(records, rec, _two_dims)), f"record {rec} has type 1 rank 2, {expected}"),
        (
            "a model record dropped",
            _build(head, [r for r in records if r[0] != model[-1][0]]),
            f"the state has {len(model) - 1} model records, this FMU's model {len(model)} fields",
        ),
        (
            "a model record added",
            _build(head, [*records, ("model.extra", 1, (1,), struct.pack("<d", 1.0))]),
            f"the state has {len(model) + 1} model records, this FMU's model {len(model)} fields",
        ),
        ("fmu.real one short", _build(head, _edit(records, "fmu.real", _shorter)), "record fmu.real has type 1 rank 1"),
    ]


def _value_crafted(name: str, good: bytes) -> list[tuple[str, bytes, str]]:
    """(label, state, what the refusal names) of record values the model's own check refuses."""
    head, records = _parse(good)
    return [
        (label, _build(head, _edit(records, rec, lambda r, i=index, v=value: _with_value(r, i, v))), why)
        for label, rec, index, value, why in VALUES[name]
    ]


def _refused_then_recovered(case: Case, crafted) -> None:
    """Each crafted state: fmi2Error naming why, the error state, a good state recovers it; then
    the first run's continuation bit for bit (nothing of the instance changed)."""
    good, first, inst = case.first_run()
    try:
        for label, data, why in crafted(case.name, good):
            inst.log.clear()
            assert inst.set_state_bytes(data) == ERROR, label
            text = inst.messages()
            assert "FMU state refused, nothing changed: " in text and why in text, (label, text)
            assert inst.do_step(case_step(case)) == ERROR, label  # the error state …
            assert inst.set_state_bytes(good) == OK, inst.messages()  # … which a good state leaves
        assert np.array_equal(step_rows(inst, case.folder, case.inputs, K), first)
    finally:
        inst.free()


@pytest.mark.parametrize("name", FMU_NAMES)
def test_native_records_that_do_not_fit_the_model_are_refused_and_a_good_state_recovers(all_cases, name):
    """Sound containers (CRC, lengths, GUID right) whose records carry the wrong shape, type or
    count for the native model (its field table, fmus/c/s6d_native.c): refused, recovered."""
    _refused_then_recovered(all_cases["native"][name], _native_crafted)


@pytest.mark.parametrize("name", FMU_NAMES)
def test_record_values_the_model_cannot_continue_from_are_refused(cases, name):
    """Sound containers whose values the model's own check refuses (non-finite, out of range: the
    native check_state hooks, the Python models' check_snapshot): refused at restore, recovered."""
    _refused_then_recovered(cases[name], _value_crafted)


@pytest.mark.parametrize("index", [-(10**12), -1, NOISE_BLOCK + 1, 2**62], ids=["-1e12", "-1", "block+1", "2^62"])
def test_a_noise_index_outside_the_block_is_refused(cases, index):
    """The plant's noise-stream position (0 … NOISE_BLOCK, the block empty at NOISE_BLOCK) out of
    range in a sound container: refused at restore, naming it, not read out of the block."""
    case = cases["StagePlant"]
    good, first, inst = case.first_run()
    try:
        head, records = _parse(good)
        data = _build(head, _edit(records, "model.noise_index", lambda r: _with_value(r, 0, index)))
        inst.log.clear()
        assert inst.set_state_bytes(data) == ERROR
        assert f"noise_index must lie in 0 … {NOISE_BLOCK}, got {index}" in inst.messages(), inst.messages()
        assert inst.set_state_bytes(good) == OK, inst.messages()
        assert np.array_equal(step_rows(inst, case.folder, case.inputs, K), first)
    finally:
        inst.free()
