"""Tests of our FMI 2.0 C layer for pythonfmu FMUs (fmus/c/pyfmi2.c, fmus/binary.py).

The pass-through FMU (tests/fixtures/passthrough_slave.py) is built with pythonfmu, its
linux64 binary replaced with ours, and run in fmpy and in the C host tests/c_host/fmi_host.c.
"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.validation import validate_fmu

from stage6dof.fmus import binary

ROOT = Path(__file__).resolve().parents[1]

MODEL_ID = "PassThroughSlave"
SLAVE = ROOT / "tests" / "fixtures" / "passthrough_slave.py"
HOST_SRC = ROOT / "tests" / "c_host" / "fmi_host.c"
U = list(range(0, 6))
Y = list(range(6, 12))
Z = list(range(12, 18))
GAIN, FAIL_AT, STEP_COUNT, BYPASS, LABEL = 18, 19, 20, 21, 22
H = 1e-4


# --------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, Path]:
    """pythonfmu's FMU ("orig") and a copy with our linux64 binary ("ours"), unpacked."""
    tmp = tmp_path_factory.mktemp("c_layer")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pythonfmu",
            "build",
            "-f",
            str(SLAVE),
            "-d",
            str(tmp),
            "--handle-state",
            "--serialize-state",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    orig = tmp / "orig.fmu"
    (tmp / f"{MODEL_ID}.fmu").rename(orig)
    ours = tmp / "ours.fmu"
    shutil.copy(orig, ours)
    binary.replace_binary(ours, MODEL_ID)
    unpacked = tmp / "ours_unpacked"
    with zipfile.ZipFile(ours) as z:
        z.extractall(unpacked)
    return {"tmp": tmp, "orig": orig, "ours": ours, "unpacked": unpacked}


@pytest.fixture(scope="module")
def host_exe(built) -> Path:
    exe = built["tmp"] / "fmi_host"
    proc = subprocess.run(
        ["gcc", "-O2", "-Wall", "-Wextra", "-Werror", *binary.include_flags(), str(HOST_SRC), "-o", str(exe), "-ldl"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    return exe


def host_environ(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(binary.host_env())
    env.update(extra)
    return env


_KEEP_ALIVE: list[object] = []


class Log:
    """fmi2 callbacks whose logger collects (status, category, message).

    fmpy's logger proxy (which does the printf formatting) keeps the last registered
    Python logger in a process-wide variable, so these objects are never freed.
    """

    def __init__(self) -> None:
        _KEEP_ALIVE.append(self)
        self.records: list[tuple[int, str, str]] = []
        from fmpy import calloc, free
        from fmpy.logging import addLoggerProxy

        def logger(env, name, status, category, message):
            self.records.append((status, (category or b"").decode(), (message or b"").decode()))

        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(self.callbacks))

    def text(self) -> str:
        return "\n".join(m for _, _, m in self.records)


def make_slave(
    built, name: str = "inst", log: Log | None = None, logging_on: bool = False, **params: float
) -> FMU2Slave:
    md = read_model_description(str(built["ours"]))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(built["unpacked"]), modelIdentifier=MODEL_ID, instanceName=name)
    fmu.instantiate(callbacks=log.callbacks if log else None, loggingOn=logging_on)
    if "gain" in params:
        fmu.setReal([GAIN], [params["gain"]])
    if "fail_at_step" in params:
        fmu.setInteger([FAIL_AT], [int(params["fail_at_step"])])
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    return fmu


def inputs(n: int, seed: int = 1) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 6))


def run_fmpy(fmu: FMU2Slave, u: np.ndarray, k0: int = 0) -> list[list[float]]:
    out = []
    for k, row in enumerate(u, start=k0):
        fmu.setReal(U, list(row))
        fmu.doStep(k * H, H)
        out.append(fmu.getReal(Y + Z))
    return out


# --------------------------------------------------------------------------------------
# tests


def test_only_linux_binary_changed(built):
    """Our binary replaces pythonfmu's linux64 one; pythonfmu's win64 one (none of our
    guarantees) is dropped; resources/fmu_guid.txt names the model description's GUID."""
    linux, win = f"binaries/linux64/{MODEL_ID}.so", f"binaries/win64/{MODEL_ID}.dll"
    with zipfile.ZipFile(built["orig"]) as a, zipfile.ZipFile(built["ours"]) as b:
        assert win in a.namelist() and win not in b.namelist()
        assert set(b.namelist()) == set(a.namelist()) - {win} | {"resources/fmu_guid.txt"}
        for name in set(a.namelist()) - {linux, win}:
            assert a.read(name) == b.read(name), name
        assert a.read(linux) != b.read(linux)
        guid = read_model_description(str(built["ours"])).guid
        assert b.read("resources/fmu_guid.txt").decode().strip() == guid


def test_exports_all_fmi2_cs_functions(built):
    names = """GetTypesPlatform GetVersion SetDebugLogging Instantiate FreeInstance
    SetupExperiment EnterInitializationMode ExitInitializationMode Terminate Reset GetReal
    GetInteger GetBoolean GetString SetReal SetInteger SetBoolean SetString GetFMUstate
    SetFMUstate FreeFMUstate SerializedFMUstateSize SerializeFMUstate DeSerializeFMUstate
    GetDirectionalDerivative SetRealInputDerivatives GetRealOutputDerivatives DoStep
    CancelStep GetStatus GetRealStatus GetIntegerStatus GetBooleanStatus
    GetStringStatus""".split()
    lib = ctypes.CDLL(str(built["unpacked"] / "binaries" / "linux64" / f"{MODEL_ID}.so"))
    missing = [n for n in names if not hasattr(lib, "fmi2" + n)]
    assert missing == []
    lib.fmi2GetVersion.restype = ctypes.c_char_p
    lib.fmi2GetTypesPlatform.restype = ctypes.c_char_p
    assert lib.fmi2GetVersion() == b"2.0"
    assert lib.fmi2GetTypesPlatform() == b"default"


def test_validate_fmu(built):
    # Our binary does not touch the model description; this checks pythonfmu's XML of the
    # fixture (a problem here would be in to_xml(), not in the C layer).
    assert validate_fmu(str(built["ours"])) == []


def test_simulate_fmu_outputs_are_gain_times_inputs(built):
    t = np.arange(0, 51) * 1e-3
    dtype = [("time", float)] + [(f"u_{i}", float) for i in range(6)]
    signals = np.zeros(len(t), dtype=dtype)
    signals["time"] = t
    for i in range(6):
        signals[f"u_{i}"] = (i + 1) * np.where(t < 0.02, 1.0, -0.5)
    res = simulate_fmu(
        str(built["ours"]),
        stop_time=0.05,
        output_interval=1e-3,
        start_values={"gain": 2.5},
        input=signals,
        output=[f"y_{i}" for i in range(6)],
    )
    for i in range(6):
        # fmpy applies the input at t_k, steps to t_k+1 and records y there
        expected = 2.5 * (i + 1) * np.where(res["time"][:-1] < 0.02, 1.0, -0.5)
        np.testing.assert_allclose(res[f"y_{i}"][1:], expected, rtol=1e-12, atol=1e-12)


def test_get_set_all_types_and_reset(built):
    log = Log()
    fmu = make_slave(built, log=log, logging_on=True, gain=3.0)
    assert fmu.getString([LABEL]) == [b"passthrough"]
    fmu.setString([LABEL], ["hello world"])
    assert fmu.getString([LABEL]) == [b"hello world"]
    assert fmu.getBoolean([BYPASS]) == [0]
    run_fmpy(fmu, np.ones((3, 6)))
    assert fmu.getInteger([STEP_COUNT, FAIL_AT]) == [3, -1]
    assert fmu.getReal([GAIN]) == [3.0]
    fmu.setBoolean([BYPASS], [True])
    fmu.setReal(U, [7.0] * 6)
    fmu.doStep(3 * H, H)
    assert fmu.getReal(Y) == [7.0] * 6
    # the slave's own log, forwarded with '%' intact through fmpy's formatting proxy
    assert "passthrough ready: gain=3.0 label=passthrough 100%" in log.text()
    assert "first step" in log.text()
    fmu.reset()  # pythonfmu semantics: the slave object is created anew; the instance is instantiated again
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()  # values can be read from initialisation mode on (FMI 2.0 §4.2.4)
    assert fmu.getInteger([STEP_COUNT]) == [0]
    assert fmu.getReal([GAIN]) == [1.0]
    fmu.exitInitializationMode()
    fmu.terminate()
    fmu.freeInstance()


def test_fmu_state_roundtrip_bit_identical(built):
    u = inputs(40)
    fmu = make_slave(built, "a", gain=1.7)
    run_fmpy(fmu, u[:20])
    state = fmu.getFMUstate()
    data = fmu.serializeFMUstate(state)
    ref = run_fmpy(fmu, u[20:], 20)
    fmu.setFMUstate(state)
    assert fmu.getInteger([STEP_COUNT]) == [20]
    again = run_fmpy(fmu, u[20:], 20)
    restored = fmu.deSerializeFMUstate(data)
    fmu.setFMUstate(restored)
    from_bytes = run_fmpy(fmu, u[20:], 20)
    fmu.freeFMUstate(state)
    fmu.freeFMUstate(restored)
    # a second instance continues from the serialised state of the first
    other = make_slave(built, "b")
    s2 = other.deSerializeFMUstate(bytes(data))
    other.setFMUstate(s2)
    other.freeFMUstate(s2)
    elsewhere = run_fmpy(other, u[20:], 20)
    assert ref == again == from_bytes == elsewhere
    for f in (fmu, other):
        f.terminate()
        f.freeInstance()


def test_python_exception_is_fmi2error_with_message(built):
    log = Log()
    fmu = make_slave(built, log=log, fail_at_step=3)  # loggingOn=False: errors still come
    run_fmpy(fmu, np.ones((3, 6)))
    with pytest.raises(FMICallException) as exc:
        fmu.doStep(3 * H, H)
    assert exc.value.status == 3  # fmi2Error
    errors = [r for r in log.records if r[0] == 3]
    assert errors, log.records
    status, category, message = errors[-1]
    assert category == "logStatusError"
    assert "ValueError: fail_at_step reached at step 3" in message
    assert "File " not in message  # a ValueError is an input error: its message, no traceback fragment
    assert not [r for r in log.records if r[0] == 0]  # OK-level log suppressed
    # the instance is in the error state (FMI 2.0 §4.2.4): the getters answer, for debugging,
    # but only a state, a reset or free go on (docs/realtime.md §6)
    fmu.getInteger([STEP_COUNT])
    with pytest.raises(FMICallException):
        fmu.doStep(4 * H, H)
    assert "fmi2DoStep: not allowed in state 'error'" in log.text()
    fmu.reset()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    with pytest.raises(FMICallException):
        fmu.getReal([LABEL])  # a String variable: TypeError in get_real
    assert "is not of type Real" in log.text()
    type_error = [m for st, _, m in log.records if st == 3 and "is not of type Real" in m][-1]
    assert "TypeError" in type_error and '.py", line ' in type_error, type_error  # a bug: where it was raised
    fmu.freeInstance()


def test_null_pointers_give_fmi2error(built):
    fmu = make_slave(built)
    lib = ctypes.CDLL(str(built["unpacked"] / "binaries" / "linux64" / f"{MODEL_ID}.so"))
    lib.fmi2DoStep.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    assert lib.fmi2DoStep(None, 0.0, H, 1) == 3
    for fn in ("fmi2GetReal", "fmi2SetReal", "fmi2GetInteger", "fmi2SetString"):
        f = getattr(lib, fn)
        f.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p]
        assert f(None, None, 1, None) == 3
        assert f(fmu.component, None, 1, None) == 3
    lib.fmi2GetFMUstate.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    assert lib.fmi2GetFMUstate(fmu.component, None) == 3
    lib.fmi2SetFMUstate.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    assert lib.fmi2SetFMUstate(fmu.component, None) == 3
    lib.fmi2Terminate.argtypes = [ctypes.c_void_p]
    assert lib.fmi2Terminate(None) == 3
    lib.fmi2FreeInstance.argtypes = [ctypes.c_void_p]
    lib.fmi2FreeInstance(None)
    with pytest.raises(FMICallException):  # a NULL argument put the instance into the error state
        fmu.terminate()
    fmu.freeInstance()


def test_python_version_mismatch_fails_instantiate(built, tmp_path):
    unpacked = tmp_path / "mismatch"
    shutil.copytree(built["unpacked"], unpacked)
    md = read_model_description(str(built["ours"]))
    so = unpacked / "binaries" / "linux64" / f"{MODEL_ID}.so"
    binary.build_binary(so, guid=md.guid, extra_flags=["-DPYFMI2_EXPECT_MINOR=99"])
    log = Log()
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unpacked), modelIdentifier=MODEL_ID, instanceName="mismatch")
    with pytest.raises(Exception, match="Failed to instantiate"):
        fmu.instantiate(callbacks=log.callbacks)
    v = f"{sys.version_info.major}.{sys.version_info.minor}"
    assert f"compiled for Python 3.99 but the running interpreter is Python {v}" in log.text()
    fmu.freeLibrary()


def write_plan(
    path: Path, unpacked: Path, u: np.ndarray, params: str = "", outputs: list[int] = Y + Z, extra: str = ""
) -> Path:
    lines = [
        f"fmu {unpacked} {MODEL_ID}",
        f"time 0 {H!r}",
        params,
        extra,
        "inputs " + " ".join(map(str, U)),
        "outputs " + " ".join(map(str, outputs)),
        "steps",
    ]
    lines += [" ".join(repr(float(x)) for x in row) for row in u]
    path.write_text("\n".join(lines) + "\n")
    return path


def parse_host(stdout: str) -> dict[int, list[list[float]]]:
    rows: dict[int, list[list[float]]] = {}
    for line in stdout.splitlines():
        p, _k, *vals = line.split()
        rows.setdefault(int(p), []).append([float(v) for v in vals])
    return rows


@pytest.mark.parametrize("pymalloc", ["default", "debug"])
def test_c_host_matches_fmpy(built, host_exe, tmp_path, pymalloc):
    u = inputs(200, seed=7)
    plan = write_plan(tmp_path / "plan.txt", built["unpacked"], u, "real 18 1.25\ninteger 19 -1")
    env = host_environ(**({"PYTHONMALLOC": "debug"} if pymalloc == "debug" else {}))
    proc = subprocess.run([str(host_exe), str(plan)], capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    host = parse_host(proc.stdout)[0]
    fmu = make_slave(built, gain=1.25)
    expected = run_fmpy(fmu, u)
    fmu.terminate()
    fmu.freeInstance()
    assert host == expected


def test_c_host_two_fmus_and_link(built, host_exe, tmp_path):
    u = inputs(50, seed=3)
    a = write_plan(tmp_path / "a.txt", built["unpacked"], u, "real 18 2.0")
    b = write_plan(tmp_path / "b.txt", built["unpacked"], u, "real 18 0.5", extra="instance second\nlink 0 0 0")
    proc = subprocess.run(
        [str(host_exe), str(a), str(b)],
        capture_output=True,
        text=True,
        env=host_environ(PYTHONMALLOC="debug"),
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    rows = parse_host(proc.stdout)
    ya = np.array(rows[0])[:, :6]
    yb = np.array(rows[1])[:, :6]
    np.testing.assert_array_equal(ya, 2.0 * u)
    np.testing.assert_array_equal(yb[:, 0], 0.5 * ya[:, 0])  # linked to plan 0's y_0
    np.testing.assert_array_equal(yb[:, 1:], 0.5 * u[:, 1:])


def test_c_host_reports_python_error(built, host_exe, tmp_path):
    plan = write_plan(tmp_path / "fail.txt", built["unpacked"], inputs(10), "integer 19 4")
    proc = subprocess.run(
        [str(host_exe), "-q", str(plan)],
        capture_output=True,
        text=True,
        env=host_environ(PYTHONMALLOC="debug"),
        check=False,
    )
    assert proc.returncode == 1, proc.stderr
    assert "ValueError: fail_at_step reached at step 4" in proc.stderr
    assert "fmi2DoStep returned ERROR" in proc.stderr


def _frames_in(block: str, objects: list[str]) -> bool:
    """True if the top frame ("at ...") of a valgrind error block is in one of objects."""
    for line in block.splitlines():
        if " at 0x" in line:
            return any(o in line for o in objects)
    return False


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_c_host_under_valgrind(built, host_exe, tmp_path):
    plan = write_plan(tmp_path / "vg.txt", built["unpacked"], inputs(20), "real 18 2.0")
    vg_log = tmp_path / "valgrind.log"
    proc = subprocess.run(
        ["valgrind", f"--log-file={vg_log}", str(host_exe), "-q", str(plan), str(plan)],
        capture_output=True,
        text=True,
        env=host_environ(PYTHONMALLOC="malloc"),
        check=False,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    text = vg_log.read_text()
    blocks = re.split(r"\n==\d+== \n", text)
    ours = [f"{MODEL_ID}.so", "fmi_host", "pyfmi2.c", "fmi_host.c"]
    bad = [b for b in blocks if re.search(r"Invalid (read|write|free)|Mismatched free", b) and _frames_in(b, ours)]
    assert bad == [], "\n\n".join(bad)
    # no invalid write or free anywhere in the process (pythonfmu's binary has one at exit)
    assert not re.search(r"Invalid (write|free)", text), text[-5000:]
