"""Hostile FMU states, round two: a valid CRC, values the model cannot continue from (docs/limits.md §6).

Every crafted state below passes the container's checks (lengths, CRC: ``_build`` recomputes
it) and carries one value no run of the model reaches — NaN or infinite plant values and
outputs, a negative time, amplifier states outside V_min … V_max, a DMPC ``u_prev`` or a PID
``u`` of 1e6 V. Each is refused with fmi2Error naming the record and the index, by the
Python FMU and by the native FMI 2.0 FMU alike (the rules of
``fmus/adapters/state_records.MODEL_RULES`` and their C twins), and a good state recovers
the instance bit for bit. A Trajectory's state carries its CSV table: the file edited or
deleted after the state was taken does not change the restored run.
"""

from __future__ import annotations

import ctypes
import math
import os
import struct

import numpy as np
import pytest

from stage6dof.plant_model.conventions import FMU_NAMES
from tests import test_fmu_state
from tests.fmi2_driver import ERROR, OK
from tests.fmu_state_runner import step_rows
from tests.test_fmu_state import Case, K, _build, _edit, _parse, _refused_then_recovered, _with_value

all_cases = test_fmu_state.all_cases  # the fixtures: kind → name → Case, and one kind's cases
cases = test_fmu_state.cases

# model → (label, record, element, value, what the refusal names), for both kinds; "<out>" is the
# plant's output record (Python: meas, native: outputs)
VALUES: dict[str, list[tuple[str, str, int, float, str]]] = {
    "StagePlant": [
        ("NaN pose state", "model.x", 0, math.nan, "StagePlant state: x[0] = nan is not finite"),
        ("inf velocity state", "model.x", 7, math.inf, "StagePlant state: x[7] = inf is not finite"),
        ("low-pass at 1e6 V", "model.lp", 1, 1e6, "StagePlant state: lp[1] = "),
        ("amplifier output -1 V", "model.v", 2, -1.0, "StagePlant state: v[2] = "),
        ("NaN hysteresis", "model.h", 3, math.nan, "StagePlant state: h[3] = nan is not finite"),
        ("inf drive", "model.u", 4, -math.inf, "StagePlant state: u[4] = -inf is not finite"),
        ("negative time", "model.time", 0, -1.0, "StagePlant state: time[0] = "),
        ("NaN output", "<out>", 5, math.nan, "[5] = nan is not finite"),
        ("NaN noise", "model.noise_block", 11, math.nan, "StagePlant state: noise_block[11] = nan is not finite"),
    ],
    "DMPC": [
        ("u_prev 1e6 V", "model.u_prev", 0, 1e6, "DMPC state: u_prev[0] = "),
        ("u_prev -1e6 V", "model.u_prev", 5, -1e6, "DMPC state: u_prev[5] = "),
    ],
    "PID": [
        ("u 1e6 V", "model.u", 0, 1e6, "PID state: u[0] = "),
        ("u below u_min", "model.u", 3, -1e3, "PID state: u[3] = "),
    ],
    "Trajectory": [
        ("inf start", "model.start_s", 0, math.inf, "Trajectory state: start_s must be finite"),
        ("NaN step", "model.step_s", 0, math.nan, "Trajectory state: start_s must be finite"),
    ],
}
OUTPUT_RECORD = {"python": "model.meas", "native": "model.outputs"}


def _value_crafted(kind: str):
    def crafted(name: str, good: bytes) -> list[tuple[str, bytes, str]]:
        head, records = _parse(good)
        out = []
        for label, rec, index, value, why in VALUES[name]:
            rec = OUTPUT_RECORD[kind] if rec == "<out>" else rec
            state = _build(head, _edit(records, rec, lambda r, i=index, v=value: _with_value(r, i, v)))
            out.append((label, state, why))
        return out

    return crafted


@pytest.mark.parametrize("name", FMU_NAMES)
def test_valid_crc_states_the_model_cannot_continue_from_are_refused(cases, name):
    """Every kind refuses each value naming the record and index; a good state recovers bit for bit."""
    case = cases[name]
    _refused_then_recovered(case, _value_crafted(case.kind))


def _csv(path, x_m: float) -> None:
    rows = "".join(f"{0.001 * k!r},{x_m * k / 50!r},0,0,0,0,0\n" for k in range(60))
    path.write_text("time,x,y,alpha,theta_x,theta_y,z\n" + rows, encoding="utf-8")


def _csv_trajectory(case: Case, path) -> tuple[bytes, np.ndarray, object]:
    inst = case.instance()
    assert inst.f("SetInteger", (ctypes.c_uint * 1)(case.vr("scenario")), 1, (ctypes.c_int * 1)(0)) == OK
    text = (ctypes.c_char_p * 1)(str(path).encode())
    assert inst.f("SetString", (ctypes.c_uint * 1)(case.vr("reference_csv")), 1, text) == OK, inst.messages()
    inst.to_step_mode()
    step_rows(inst, case.folder, case.inputs[:K], 0)
    state = inst.get_state_bytes()
    return state, step_rows(inst, case.folder, case.inputs, K), inst


@pytest.mark.parametrize("change", ["edited", "deleted"])
def test_a_trajectory_state_carries_its_table(cases, change, tmp_path):
    """The CSV file edited or deleted after the state was taken: the restored run is the first run."""
    case = cases["Trajectory"]
    path = tmp_path / "ref.csv"
    _csv(path, 2e-6)
    state, first, inst = _csv_trajectory(case, path)
    assert np.ptp(first[:, 0]) > 0  # the reference moves: a changed table would show
    if change == "edited":
        _csv(path, -3e-6)
    else:
        path.unlink()
    assert inst.set_state_bytes(state) == OK, inst.messages()
    again = step_rows(inst, case.folder, case.inputs, K)
    assert np.array_equal(again, first)
    inst.free()


def test_a_native_trajectory_table_record_is_checked_like_a_file(all_cases, tmp_path):
    """A crafted table (a NaN pose, times that go backwards, a pose past the stroke) is refused."""
    case = all_cases["native"]["Trajectory"]
    path = tmp_path / "ref.csv"
    _csv(path, 2e-6)
    good, _, inst = _csv_trajectory(case, path)
    head, records = _parse(good)
    n = next(r[2][0] for r in records if r[0] == "model.table_times")
    bad = {
        "NaN pose": ("model.table_poses", 6 * 3, math.nan, "Trajectory state: model.table, data row 4"),
        "time backwards": ("model.table_times", 5, 0.0, "time goes backwards"),
        "past the stroke": ("model.table_poses", 6 * 7, 1.0, "is outside the stroke"),
    }
    for label, (rec, index, value, why) in bad.items():
        state = _build(head, _edit(records, rec, lambda r, i=index, v=value: _with_value(r, i, v)))
        inst.log.clear()
        assert inst.set_state_bytes(state) != OK, label
        assert why in inst.messages(), (label, inst.messages())
    short = [(r[0], r[1], (n - 1,), r[3][:-8]) if r[0] == "model.table_times" else r for r in records]
    inst.log.clear()
    assert inst.set_state_bytes(_build(head, short)) != OK
    assert "model.table_poses" in inst.messages()
    assert inst.set_state_bytes(good) == OK, inst.messages()
    inst.free()


def test_state_rules_are_one_table(all_cases):
    """The rules as data name real records of each Python model's snapshot (no rule that cannot apply)."""
    from stage6dof.fmus.adapters.state_records import MODEL_RULES

    for name, rules in MODEL_RULES.items():
        case = all_cases["python"][name]
        _, records = _parse(case.first_run()[0])
        names = {r[0] for r in records}
        assert all(f"model.{rule.record}" in names for rule in rules), (name, sorted(names))


def _with_mode(head: bytes, mode: int) -> bytes:
    """The header with its mode code replaced (fmus/c/s6d_state.h: after the GUID and the time)."""
    at = 16 + struct.unpack_from("<I", head, 12)[0] + 8
    return head[:at] + struct.pack("<I", mode) + head[at + 4 :]


def _with_time(head: bytes, time: float) -> bytes:
    at = 16 + struct.unpack_from("<I", head, 12)[0]
    return head[:at] + struct.pack("<d", time) + head[at + 8 :]


def _mode_crafted(case: Case):
    """A state taken while Instantiated (no model), patched to step mode with the CRC recomputed;
    a negative time; a negative step count."""

    def crafted(name: str, good: bytes) -> list[tuple[str, bytes, str]]:
        fresh = case.instance()
        try:
            early = fresh.get_state_bytes()
        finally:
            fresh.free()
        head, records = _parse(early)
        ghead, grecords = _parse(good)
        steps = _edit(grecords, "fmu.steps", lambda r: _with_value(r, 0, -5))
        return [
            ("instantiated patched to step mode", _build(_with_mode(head, 3), records), "fmu.has_model = 0"),
            ("negative time", _build(_with_time(ghead, -1.0), grecords), "time = -1 s is negative"),
            ("negative step count", _build(ghead, steps), "fmu.steps = -5 is negative"),
        ]

    return crafted


@pytest.mark.parametrize("name", FMU_NAMES)
def test_a_state_whose_mode_or_time_does_not_fit_its_records_is_refused(cases, name):
    """A step-mode state needs a model; times and step counts >= 0: refused (no SIGSEGV at the
    next doStep), and a good state recovers bit for bit."""
    case = cases[name]
    _refused_then_recovered(case, _mode_crafted(case))


@pytest.mark.parametrize("name", FMU_NAMES)
def test_a_step_that_does_not_advance_time_is_refused(cases, name):
    """A start time of 1e300, where t + h == t: doStep is fmi2Error naming both, not "OK"."""
    case = cases[name]
    inst = case.instance()
    try:
        assert inst.f("SetupExperiment", 0, 0.0, 1e300, 0, 0.0) == OK, inst.messages()
        assert inst.f("EnterInitializationMode") == OK and inst.f("ExitInitializationMode") == OK, inst.messages()
        inst.time = 1e300
        inst.log.clear()
        assert inst.do_step(1e-4) == ERROR
        assert "t + h == t" in inst.messages(), inst.messages()
    finally:
        inst.free()


# --- one CSV grammar: the same reference corpus through the Trajectory FMU of each kind ------

HEAD = "time,x,y,alpha,theta_x,theta_y,z\n"
ROWS = "".join(f"{0.001 * k!r},{2e-6 * k / 50!r},0,0,0,0,0\n" for k in range(60))
CORPUS: dict[str, bytes | None] = {  # label → file bytes (None: a special file made by the test)
    "plain": (HEAD + ROWS).encode(),
    "UTF-8 BOM": b"\xef\xbb\xbf" + (HEAD + ROWS).encode(),
    "CRLF": (HEAD + ROWS).replace("\n", "\r\n").encode(),
    "spaces and tabs around numbers": (HEAD + ROWS.replace(",", " ,\t")).encode(),
    "vertical tab around a number": (HEAD + ROWS.replace("0.001,", "0.001\v,", 1)).encode(),
    "U+00A0 around a number": (HEAD + ROWS.replace("0.001,", "0.001\u00a0,", 1)).encode(),
    "non-ASCII digit": (HEAD + ROWS.replace("0.001,", "0.00\u0661,", 1)).encode(),
    "field over 64 bytes": (HEAD + ROWS.replace("0.001,", "0.001" + "0" * 70 + ",", 1)).encode(),
    "|t| over 1e6 s": (HEAD + ROWS + "2000000.0,0,0,0,0,0,0\n").encode(),
    "quoted field across lines": (HEAD + ROWS + '"0.5\n",0,0,0,0,0,0\n').encode(),
    "line of 131 072 bytes": (HEAD + ROWS + "1," + "0" * 131072 + ",0,0,0,0,0\n").encode(),
    "blank lines between rows": (HEAD + ROWS.replace("\n", "\n\n")).encode(),
    "latin-1 byte": (HEAD + ROWS).encode() + b"# \xe9\n",
    "FIFO": None,
    "folder": None,
}


def _reference(tmp, label: str):
    path = tmp / f"ref-{abs(hash(label))}.csv"
    data = CORPUS[label]
    if label == "FIFO":
        os.mkfifo(path)
    elif label == "folder":
        path.mkdir()
    else:
        path.write_bytes(data)
    return path


def _run_reference(case: Case, path) -> tuple[str, np.ndarray | None]:
    """("accepted", outputs of the first K steps) or ("refused", the message)."""
    inst = case.instance()
    try:
        assert inst.f("SetInteger", (ctypes.c_uint * 1)(case.vr("scenario")), 1, (ctypes.c_int * 1)(0)) == OK
        text = (ctypes.c_char_p * 1)(str(path).encode())
        st = inst.f("SetString", (ctypes.c_uint * 1)(case.vr("reference_csv")), 1, text)
        for call in (inst.setup, lambda: inst.f("EnterInitializationMode"), lambda: inst.f("ExitInitializationMode")):
            if st != OK:
                break
            st = call()
        if st != OK:
            assert "\n" not in inst.messages().strip(), inst.messages()
            return "refused", None
        return "accepted", step_rows(inst, case.folder, case.inputs[:K], 0)
    finally:
        inst.free()


@pytest.mark.parametrize("label", list(CORPUS))
def test_one_reference_corpus_same_verdict_and_values_from_every_kind(all_cases, label, tmp_path):
    """Each reference file: the Python and the native Trajectory FMU both refuse it, or both
    accept it with the same outputs (docs/limits.md §1); special files refused, never a hang."""
    path = _reference(tmp_path, label)
    verdicts = {kind: _run_reference(all_cases[kind]["Trajectory"], path) for kind in ("python", "native")}
    (pv, po), (nv, no) = verdicts["python"], verdicts["native"]
    assert pv == nv, (label, pv, nv)
    if pv == "accepted":
        assert np.array_equal(po, no), label
    expected = (
        "accepted"
        if label in ("plain", "UTF-8 BOM", "CRLF", "spaces and tabs around numbers", "blank lines between rows")
        else "refused"
    )
    assert pv == expected, (label, pv)
