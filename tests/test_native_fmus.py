"""The native FMUs (fmus/native.py, fmus/c/models) against the Python FMUs, through FMI.

Spec docs/interfaces.md §1 (steps), §2 (preview), §4 (seeds), §5 (variables, FMU state,
errors). Both kinds of each FMU are loaded into this process and driven call by call
through ctypes (tests/fmi2_driver.py), open loop, with inputs replayed from closed-loop
runs of the libraries (controller.closed_loop.simulate: the Python DMPC on the nonlinear
plant, noise on, seed 0, 0.3 s of E1 and of E5 with a 10-sample preview). Outputs agree to
1e-12·max(|value|, the axis' range over the run) — the plant (noise on, the same seed),
the PID, the Trajectory — and the DMPC's to 1e-9 V on fast-path steps; on OSQP steps
(the bounds tightened so that many steps need it) both take the same path (solver_status
class) and agree within the solver's eps_abs. The module prints what it measured
(pytest -s), the ns per doStep among it (not asserted, docs/interfaces.md §8).
"""

from __future__ import annotations

import shutil
import subprocess
import time
from ctypes import byref, c_char_p, c_double, c_int, c_uint, c_void_p
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.closed_loop import simulate
from stage6dof.controller.codegen import OSQP_WARNING_FLAGS, write_dmpc_sources
from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.settings import DMPCSettings
from stage6dof.fmus import native, native_osqp
from stage6dof.fmus.build import main as build_main
from stage6dof.fmus.interfaces.spec import PINNED_HINT
from stage6dof.fmus.kinds import FMI2_KINDS
from stage6dof.plant_model.conventions import DELTAS, FMU_NAMES, POSE_MEAS, POSE_REF, POSE_TRUE, VOLTAGES
from stage6dof.plant_model.parameters import DEFAULT_PARAMETER_FILE, load_parameters
from stage6dof.plant_model.plant import StagePlant
from tests.fmi2_driver import ERROR, OK, Binary, Instance, unpack

DURATION_S = 0.3
REL_TOL = 1e-12  # of max(|value|, the axis' range): plant, PID, Trajectory
FAST_TOL = 1e-9  # V, the DMPC on fast-path steps
TIGHT = {"du_max_in": 0.2, "du_max_out": 0.1}  # V per sample: OSQP on ~100-300 of 3000 steps
PLANT_OUT = (*POSE_MEAS, *POSE_TRUE, *DELTAS)
DMPC_OUT = (*VOLTAGES, "solver_status", "qp_iterations", "bound_active")
MEASURED: dict[str, float] = {}


@pytest.fixture(scope="module", autouse=True)
def report():
    """Print what the module measured at its end (pytest -s shows it)."""
    yield
    for k, v in MEASURED.items():
        print(f"{k}: {v:.3g}")


# ------------------------------------------------------------------------ the FMUs, through ctypes
@dataclass
class Fmu:
    """One extracted FMU: its binary and its variables by name."""

    name: str
    folder: Path
    guid: str
    binary: Binary
    vr: dict[str, int]
    type: dict[str, str]
    md: object

    def instance(self, name: str = "inst") -> Instance:
        inst = Instance(self.binary, self.guid, self.folder, name)
        assert inst.c, inst.messages()
        return inst


def open_fmu(path: Path, dest: Path) -> Fmu:
    folder = unpack(path, dest)
    md = read_model_description(str(folder / "modelDescription.xml"))
    name = md.coSimulation.modelIdentifier
    binary = Binary(folder / "binaries" / "linux64" / f"{name}.so")
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return Fmu(name, folder, md.guid, binary, vr, {v.name: v.type for v in md.modelVariables}, md)


@pytest.fixture(scope="module")
def fmus(fmu_dir, native_fmu_dir, tmp_path_factory) -> dict[tuple[str, str], Fmu]:
    """(kind, name) → the extracted FMU, kind "python" or "native"."""
    tmp = tmp_path_factory.mktemp("fmus")
    out = {}
    for kind, folder in (("python", fmu_dir), ("native", native_fmu_dir)):
        for name in FMU_NAMES:
            out[kind, name] = open_fmu(folder / f"{name}.fmu", tmp / kind / name)
    return out


def set_values(inst: Instance, fmu: Fmu, values: dict[str, object]) -> int:
    """Set each value by its type; the first non-OK status (or OK)."""
    for name, v in values.items():
        kind, vr = fmu.type[name], (c_uint * 1)(fmu.vr[name])
        if kind == "Real":
            st = inst.f("SetReal", vr, 1, (c_double * 1)(v))
        elif kind == "String":
            st = inst.f("SetString", vr, 1, (c_char_p * 1)(str(v).encode()))
        else:
            st = inst.f(f"Set{kind}", vr, 1, (c_int * 1)(int(v)))
        if st != OK:
            return st
    return OK


def started(fmu: Fmu, params: dict[str, object] | None = None, start_time: float = 0.0, name: str = "inst"):
    """An instance in step mode at ``start_time`` with ``params``."""
    inst = fmu.instance(name)
    assert inst.f("SetupExperiment", 0, 0.0, start_time, 0, 0.0) == OK
    inst.time = start_time
    assert set_values(inst, fmu, params or {}) == OK, inst.messages()
    assert inst.f("EnterInitializationMode") == OK, inst.messages()
    assert inst.f("ExitInitializationMode") == OK, inst.messages()
    return inst


class Stepper:
    """Preallocated ctypes arrays for one instance: set the inputs, step, read the outputs."""

    def __init__(self, fmu: Fmu, inst: Instance, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> None:
        self.inst, self.lib = inst, fmu.binary.lib
        self.in_vr = (c_uint * len(inputs))(*(fmu.vr[n] for n in inputs))
        self.in_val = (c_double * len(inputs))()
        self.n_in = len(inputs)
        self.groups = []
        for kind in ("Real", "Integer", "Boolean"):
            cols = [i for i, n in enumerate(outputs) if fmu.type[n] == kind]
            if cols:
                vrs = (c_uint * len(cols))(*(fmu.vr[outputs[i]] for i in cols))
                buf = ((c_double if kind == "Real" else c_int) * len(cols))()
                self.groups.append((getattr(self.lib, f"fmi2Get{kind}"), vrs, buf, cols))
        self.n_out = len(outputs)

    def outputs(self) -> np.ndarray:
        row = np.empty(self.n_out)
        for get, vrs, buf, cols in self.groups:
            assert get(self.inst.c, vrs, len(cols), buf) == OK, self.inst.messages()
            row[cols] = buf
        return row

    def step(self, u: list[float] | None, h: float) -> int:
        if self.n_in:
            self.in_val[:] = u
            assert self.lib.fmi2SetReal(self.inst.c, self.in_vr, self.n_in, self.in_val) == OK, self.inst.messages()
        return self.inst.do_step(h)


def replay(fmu: Fmu, inst: Instance, inputs: dict[str, np.ndarray], outputs: tuple[str, ...], n: int, h: float):
    """Outputs after initialisation (row 0) and after each of n steps with the inputs of row k."""
    names = tuple(inputs)
    rows = np.column_stack([inputs[k] for k in names]).tolist() if names else [None] * n
    s = Stepper(fmu, inst, names, outputs)
    out = np.empty((n + 1, len(outputs)))
    out[0] = s.outputs()
    for k in range(n):
        assert s.step(rows[k], h) == OK, inst.messages()
        out[k + 1] = s.outputs()
    return out


def run_both(fmus, name: str, inputs, outputs, params=None, n=None, h=1e-4, start_time=0.0):
    """The Python and the native FMU of ``name`` on the same inputs: (python, native) outputs."""
    n = n if n is not None else len(next(iter(inputs.values())))
    res = []
    for kind in FMI2_KINDS:
        fmu = fmus[kind, name]
        inst = started(fmu, params, start_time)
        try:
            res.append(replay(fmu, inst, inputs, outputs, n, h))
        finally:
            inst.free()
    return res


# ------------------------------------------------------------------------ recorded closed loops
@dataclass(frozen=True)
class Recording:
    lead: int
    refs_led: np.ndarray  # what the DMPC received at step k: r(t_k + L Ts)
    refs: np.ndarray  # r(t_k)
    meas: np.ndarray
    volts: np.ndarray


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def recordings(params) -> dict[str, Recording]:
    """E1 (no preview) and E5 (10-sample preview), DMPC on the plant, seed 0, 0.3 s."""
    out = {}
    for name, scenario, lead in (("E1", 1, 0), ("E5", 5, 10)):
        ref = scenario_reference(scenario, params)
        st = DMPCSettings.from_parameters(params, preview_samples=lead)
        res = simulate(
            StagePlant(params, seed=0),
            DMPC(params, st),
            ref,
            DURATION_S,
            params.value("sample_time"),
            lead_samples=lead,
            seed=0,
        )
        k = np.arange(res.t.size, dtype=np.int64)
        out[name] = Recording(
            lead, ref.sample((k + lead) * params.value("sample_time")), res.reference, res.pose_measured, res.volts
        )
    return out


def columns(names, array: np.ndarray) -> dict[str, np.ndarray]:
    return {n: array[:, i] for i, n in enumerate(names)}


def dmpc_inputs(rec: Recording) -> dict[str, np.ndarray]:
    return {**columns(POSE_REF, rec.refs_led), **columns(POSE_MEAS, rec.meas)}


def assert_scaled_close(py: np.ndarray, nat: np.ndarray, label: str) -> None:
    """|native − python| <= REL_TOL · max(|value|, the column's range), element by element."""
    scale = np.maximum(np.abs(py), np.ptp(py, axis=0))
    diff = np.abs(nat - py)
    MEASURED[f"{label}: max |diff| / scale"] = float(np.max(diff / np.where(scale > 0, scale, 1.0)))
    assert np.all(diff <= REL_TOL * scale), f"{label}: worst {np.max(diff - REL_TOL * scale):.3g} beyond the bound"


# ------------------------------------------------------------------------ the model descriptions
@pytest.mark.parametrize("name", FMU_NAMES)
def test_native_fmu_validates(native_fmu_dir, name):
    assert validate_fmu(str(native_fmu_dir / f"{name}.fmu")) == []


def _signature(fmu: Fmu) -> list[tuple]:
    return [(v.name, v.causality, v.type, v.valueReference, v.start) for v in fmu.md.modelVariables]


@pytest.mark.parametrize("name", FMU_NAMES)
def test_same_variables_as_the_python_fmu(fmus, params, name):
    """Names, causalities, types, value references and start values are the Python FMU's;
    the DMPC's generation-time parameters have min = max = start, its preview the compiled maximum."""
    py, nat = fmus["python", name], fmus["native", name]
    assert _signature(nat) == _signature(py)
    assert nat.md.coSimulation.needsExecutionTool in (False, "false")
    if name == "DMPC":
        by = {v.name: v for v in nat.md.modelVariables}
        for fixed in ("Np", "Nc", "loop_delay_samples", "sample_time"):
            assert float(by[fixed].min) == float(by[fixed].max) == float(by[fixed].start), fixed
        assert int(by["preview_samples"].max) == params.value("Np")  # the compiled maximum: every preview Python takes


# ------------------------------------------------------------------------ open-loop replays against Python
@pytest.mark.parametrize("case", ["E1", "E5"])
def test_plant_replays_like_python(fmus, recordings, case):
    """The recorded voltages into both plants, every effect on (noise seed 3)."""
    rec = recordings[case]
    switches = {s: True for s in ("hysteresis", "creep", "amplifier", "noise", "quantisation", "misalignment")}
    py, nat = run_both(fmus, "StagePlant", columns(VOLTAGES, rec.volts), PLANT_OUT, {"seed": 3, **switches})
    assert np.ptp(py[:, :6], axis=0).max() > 1e-7  # the stage moved
    assert_scaled_close(py, nat, f"StagePlant {case}")


def _status_class(s: np.ndarray) -> np.ndarray:
    return np.select([s == 0, s <= 2], [0, 1], 2)  # fast path, OSQP move, solver failed


@pytest.mark.parametrize("bounds", ["default", "tight"])
@pytest.mark.parametrize("case", ["E1", "E5"])
def test_dmpc_replays_like_python(fmus, recordings, case, bounds):
    rec = recordings[case]
    extra = TIGHT if bounds == "tight" else {}
    py, nat = run_both(fmus, "DMPC", dmpc_inputs(rec), DMPC_OUT, {"preview_samples": rec.lead, **extra})
    np.testing.assert_array_equal(_status_class(nat[:, 6]), _status_class(py[:, 6]))
    np.testing.assert_array_equal(nat[:, 8], py[:, 8])  # bound_active
    qp = py[:, 6] > 0
    dv = np.abs(nat[:, :6] - py[:, :6]).max(axis=1)
    label = f"DMPC {case} {bounds}"
    MEASURED[f"{label}: OSQP steps"] = float(qp.sum())
    MEASURED[f"{label}: max |dV| fast, V"] = float(dv[~qp].max())
    MEASURED[f"{label}: max |dV| OSQP, V"] = float(dv[qp].max()) if qp.any() else 0.0
    MEASURED[f"{label}: OSQP steps with other iteration counts"] = float((nat[qp, 7] != py[qp, 7]).sum())
    assert dv[~qp].max() <= FAST_TOL
    if bounds == "tight":
        assert qp.sum() > 50
        assert dv[qp].max() <= DMPCSettings.from_parameters(load_parameters()).eps_abs
    else:
        assert not qp.any()


PID_CASES = {
    "margins": {},
    "paper": {"tuning": 2},
    "margins-delay1": {"loop_delay_samples": 1},  # the generated grid's gains; the Python searches them (~9 s)
    "given-gains": None,  # half the margins rule's: k_i_1 … k_i_6 set win over the tuning
}


@pytest.mark.parametrize(("case", "tuning"), [("E1", "margins"), *(("E5", t) for t in PID_CASES)])
def test_pid_replays_like_python(fmus, recordings, case, tuning):
    rec = recordings[case]
    inputs = {**columns(POSE_REF, rec.refs), **columns(POSE_MEAS, rec.meas)}
    values = PID_CASES[tuning]
    if values is None:
        starts = {v.name: v.start for v in fmus["python", "PID"].md.modelVariables}
        values = {f"k_i_{i}": 0.5 * float(starts[f"k_i_{i}"]) for i in range(1, 7)}
    py, nat = run_both(fmus, "PID", inputs, VOLTAGES, values)
    assert np.ptp(py, axis=0).max() > 0.1  # the loops acted
    assert_scaled_close(py, nat, f"PID {case} {tuning}")


TRAJECTORY_CASES = {
    "E1": ({"scenario": 1}, 0.0),
    "E5-lead10": ({"scenario": 5, "lead_samples": 10}, 0.0),
    "E5-lead10-start0.25": ({"scenario": 5, "lead_samples": 10}, 0.25),
    "E8-scaled": ({"scenario": 8, "amplitude_scale": 0.5, "frequency_scale": 3.0, "y_centre": 1e-6}, 0.0),
    "E5-ramp-in-lead10": ({"scenario": 5, "lead_samples": 10, "ramp_in_s": 0.2, "x_centre": 2e-7}, 0.0),
}


@pytest.mark.parametrize("case", list(TRAJECTORY_CASES))
def test_trajectory_like_python(fmus, case):
    values, start = TRAJECTORY_CASES[case]
    py, nat = run_both(fmus, "Trajectory", {}, POSE_REF, values, n=3000, start_time=start)
    assert np.ptp(py, axis=0).max() > 1e-7
    assert_scaled_close(py, nat, f"Trajectory {case}")


def test_trajectory_csv_by_relative_path(fmus, tmp_path, monkeypatch):
    """reference_csv read at initialisation, a relative path from the working directory (as Python opens it)."""
    t = np.linspace(0.0, 0.2, 21)
    pose = np.zeros((t.size, 6))
    pose[:, 0], pose[:, 5] = 1e-6 * np.sin(30 * t), 2e-7 * t
    rows = (",".join(repr(float(x)) for x in (ti, *p)) for ti, p in zip(t, pose, strict=True))
    lines = ["time,x,y,alpha,theta_x,theta_y,z", *rows]
    (tmp_path / "ref.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    values = {"scenario": 0, "reference_csv": "ref.csv", "lead_samples": 3}
    py, nat = run_both(fmus, "Trajectory", {}, POSE_REF, values, n=2500)
    assert np.ptp(py[:, 0]) > 1e-7
    assert_scaled_close(py, nat, "Trajectory CSV")
    for kind in FMI2_KINDS:  # a file that is not there: refused at initialisation, the same words
        inst = fmus[kind, "Trajectory"].instance()
        assert set_values(inst, fmus[kind, "Trajectory"], {**values, "reference_csv": "nope.csv"}) == OK
        assert inst.f("EnterInitializationMode") == OK and inst.f("ExitInitializationMode") == ERROR
        assert "nope.csv: cannot read reference file: No such file or directory" in inst.messages()
        inst.free()


# ------------------------------------------------------------------------ refusals
def _exit_init_message(fmu: Fmu, values: dict[str, object]) -> str:
    """Set ``values``, initialise: must fail; the last log line."""
    inst = fmu.instance()
    try:
        assert set_values(inst, fmu, values) == OK, inst.messages()
        assert inst.f("EnterInitializationMode") == OK
        assert inst.f("ExitInitializationMode") == ERROR
        return inst.log[-1][2]
    finally:
        inst.free()


# Generation pins these (min = max in the model description): a set of another value is
# refused at once, and the variable's description names the command for another FMU.
PINNED = [
    ({"Np": 30}, "Np = 30 is fixed at 40"),
    ({"Nc": 3}, "Nc = 3 is fixed at 4"),
    ({"loop_delay_samples": 1}, "loop_delay_samples = 1 is fixed at 0"),
    ({"sample_time": 2e-4}, "sample_time = 0.0002 is fixed at 0.0001"),
]


@pytest.mark.parametrize(("values", "what"), PINNED)
def test_dmpc_pinned_parameters_refused_at_set_with_the_command_in_the_description(fmus, values, what):
    fmu = fmus["native", "DMPC"]
    inst = fmu.instance()
    try:
        assert set_values(inst, fmu, values) == ERROR
        assert inst.log[-1][2] == f"{what} in this FMU{PINNED_HINT}"
    finally:
        inst.free()
    (name,) = values
    by = {v.name: v for v in fmu.md.modelVariables}
    assert by[name].min == by[name].max == by[name].start
    assert by[name].description.endswith(f"fixed in this native FMU: {native.SET_COMMAND} {name}=…")


def test_dmpc_fixed_overrides_refused_with_the_command(fmus):
    msg = _exit_init_message(fmus["native", "DMPC"], {"parameter_overrides": "zeta = 0.02"})
    want = "DMPC: parameter_overrides = 'zeta = 0.02' is fixed at '' in this native FMU; generate one with:"
    assert msg == f"{want} {native.SET_COMMAND} parameter_overrides='zeta = 0.02'"


@pytest.mark.parametrize(
    "values",
    [{"r_w": 0.0}, {"du_max_out": 0.0}, {"u_min": 60.0}, {"u_min": 70.0, "u_max": 60.0}],
)
def test_dmpc_refusals_say_what_the_python_says(fmus, values):
    py = _exit_init_message(fmus["python", "DMPC"], values)
    nat = _exit_init_message(fmus["native", "DMPC"], values)
    assert nat.startswith("DMPC: ") and nat.removeprefix("DMPC: ") in py, (nat, py)


def test_pid_without_generated_gains_refused_with_the_command(fmus):
    msg = _exit_init_message(fmus["native", "PID"], {"loop_delay_samples": 3})
    assert msg.startswith("PID: tuning = 1 (margins): no generated gains for loop_delay_samples = 3")
    assert msg.endswith(f"generate them with {native.SET_COMMAND} loop_delay_samples=3")
    msg = _exit_init_message(fmus["native", "PID"], {"parameter_overrides": "zeta = 0.02"})
    assert msg.endswith(f"{native.SET_COMMAND} parameter_overrides='zeta = 0.02'")


STEP_RULES = {
    "DMPC": ({}, "communication step 0.0002 s differs from sample_time = 0.0001 s; set sample_time"),
    "PID": ({}, "communication step 0.0002 s differs from sample_time = 0.0001 s; set sample_time"),
    "Trajectory": (
        {"lead_samples": 10},
        "communication step 0.0002 s differs from sample_time = 0.0001 s with lead_samples > 0",
    ),
}


@pytest.mark.parametrize("name", list(STEP_RULES))
def test_another_step_refused_at_every_step(fmus, recordings, name):
    """The controllers, and the Trajectory when it leads, take only sample_time: at the fourth step too."""
    values, want = STEP_RULES[name]
    inputs = dmpc_inputs(recordings["E1"]) if name != "Trajectory" else {}
    for kind in FMI2_KINDS:
        fmu = fmus[kind, name]
        inst = started(fmu, values)
        s = Stepper(fmu, inst, tuple(inputs), ())
        for k in range(3):
            assert s.step([inputs[n][k] for n in inputs], 1e-4) == OK
        assert s.step([inputs[n][3] for n in inputs], 2e-4) == ERROR
        assert want in inst.log[-1][2], inst.messages()
        if kind == "native":
            assert inst.log[-1][2].startswith(f"{name}: ")
        inst.free()
    inst = started(fmus["native", "Trajectory"])  # no lead: any step
    assert inst.do_step(1e-4) == OK and inst.do_step(3e-4) == OK and inst.do_step(5e-5) == OK
    inst.free()


INPUTS = {"StagePlant": ("V_3", float("inf")), "DMPC": ("x_meas", float("nan")), "PID": ("theta_y_ref", float("-inf"))}


@pytest.mark.parametrize("name", FMU_NAMES)
def test_non_finite_values_refused_naming_the_variable(fmus, name):
    """An input (the Trajectory: a Real parameter) set to NaN/inf: fmi2Error with the Python FMU's message."""
    var, value = INPUTS.get(name, ("amplitude_scale", float("nan")))
    msgs = {}
    for kind in FMI2_KINDS:
        fmu = fmus[kind, name]
        inst = started(fmu) if name != "Trajectory" else fmu.instance()
        assert set_values(inst, fmu, {var: value}) == ERROR
        msgs[kind] = inst.log[-1][2]
        inst.free()
    text = "nan" if value != value else repr(value)
    assert msgs["native"] == f"{'input ' if name != 'Trajectory' else ''}{var} = {text} is not a finite number"
    assert msgs["native"] in msgs["python"]


# ------------------------------------------------------------------------ FMU state
def _case_inputs(name: str, recordings) -> tuple[dict[str, np.ndarray], tuple[str, ...], dict[str, object]]:
    rec = recordings["E5"]
    if name == "StagePlant":
        return columns(VOLTAGES, rec.volts), PLANT_OUT, {"seed": 5}
    if name == "DMPC":  # E1's X step at 0.01 s: OSQP from step 100 on (the tight bounds)
        return dmpc_inputs(recordings["E1"]), DMPC_OUT, TIGHT
    if name == "PID":
        return {**columns(POSE_REF, rec.refs), **columns(POSE_MEAS, rec.meas)}, VOLTAGES, {}
    return {}, POSE_REF, {"scenario": 5, "lead_samples": 10}


def _run_on(fmu: Fmu, inst: Instance, inputs, outputs, k0: int, n: int) -> bytes:
    part = {k: v[k0 : k0 + n] for k, v in inputs.items()}
    return replay(fmu, inst, part, outputs, n, 1e-4).tobytes()


@pytest.mark.parametrize("name", FMU_NAMES)
def test_state_round_trip_bit_for_bit(fmus, recordings, name):
    """Save at step k0, run on, restore, rerun: the same bytes; the serialised state
    deserialised into a fresh instance: the same again (and its state the same bytes)."""
    fmu = fmus["native", name]
    inputs, outputs, values = _case_inputs(name, recordings)
    k0, n = 110, 400  # the DMPC: inside E1's first OSQP stretch (rho adapted), OSQP steps on both sides
    inst = started(fmu, values)
    _run_on(fmu, inst, inputs, outputs, 0, k0)
    state, t_saved = c_void_p(), inst.time
    assert inst.f("GetFMUstate", byref(state)) == OK
    saved = inst.get_state_bytes()
    first = _run_on(fmu, inst, inputs, outputs, k0, n)
    assert inst.f("SetFMUstate", state) == OK and inst.f("FreeFMUstate", byref(state)) == OK
    inst.time = t_saved
    assert _run_on(fmu, inst, inputs, outputs, k0, n) == first
    fresh = fmu.instance("fresh")
    assert fresh.set_state_bytes(saved) == OK, fresh.messages()
    assert fresh.get_state_bytes() == saved
    fresh.time = t_saved
    assert _run_on(fmu, fresh, inputs, outputs, k0, n) == first
    if name == "DMPC":
        status = np.frombuffer(first).reshape(n + 1, len(outputs))[:, 6]
        assert (status > 0).sum() > 10, "the rerun should cross OSQP steps"
    inst.free()
    fresh.free()


def test_two_dmpc_instances_interleaved_equal_each_alone(fmus, recordings):
    fmu = fmus["native", "DMPC"]
    cases = [(dmpc_inputs(recordings[c]), {"preview_samples": recordings[c].lead, **TIGHT}) for c in ("E1", "E5")]
    alone = []
    for inputs, values in cases:
        inst = started(fmu, values)
        alone.append(replay(fmu, inst, inputs, DMPC_OUT, 3000, 1e-4))
        inst.free()
    insts = [started(fmu, values, name=f"i{j}") for j, (_, values) in enumerate(cases)]
    steppers = [Stepper(fmu, inst, tuple(inputs), DMPC_OUT) for inst, (inputs, _) in zip(insts, cases, strict=True)]
    rows = [np.column_stack(list(inputs.values())).tolist() for inputs, _ in cases]
    both = [np.empty_like(a) for a in alone]
    for j, s in enumerate(steppers):
        both[j][0] = s.outputs()
    for k in range(3000):
        for j, s in enumerate(steppers):
            assert s.step(rows[j][k], 1e-4) == OK
            both[j][k + 1] = s.outputs()
    for a, b in zip(alone, both, strict=True):
        assert a.tobytes() == b.tobytes()
    assert all((a[:, 6] > 0).sum() > 50 for a in alone)
    for inst in insts:
        inst.free()


# ------------------------------------------------------------------------ the source FMUs
def _gcc() -> str:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not installed")
    return gcc


def _sources(fmu: Fmu, dest: Path) -> tuple[Path, list[str]]:
    """The FMU's sources/ copied into the empty folder ``dest``, and its <SourceFiles>."""
    shutil.copytree(fmu.folder / "sources", dest)
    listed = [f.get("name") for f in _source_files(fmu)]
    assert listed and listed[0] == f"{fmu.name}.c"
    return dest, listed


def _source_files(fmu: Fmu):
    from xml.etree import ElementTree as ET

    root = ET.parse(fmu.folder / "modelDescription.xml").getroot()
    return root.find("CoSimulation/SourceFiles")


@pytest.mark.parametrize("name", FMU_NAMES)
def test_sources_compile_in_an_empty_folder(fmus, tmp_path, name):
    gcc = _gcc()
    folder, listed = _sources(fmus["native", name], tmp_path / "empty")
    cmd = [gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-c", *listed]
    proc = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    if name == "DMPC":
        assert len(listed) > 10  # OSQP's generated C beside the unity file


MAIN_C = """#include <stdio.h>
const char *StagePlant_fmi2GetVersion(void);
const char *DMPC_fmi2GetVersion(void);
const char *PID_fmi2GetVersion(void);
const char *Trajectory_fmi2GetVersion(void);
int osqp_solve(void *solver); /* the user's own OSQP */
int main(void)
{
    printf("%s %s %s %s %d\\n", StagePlant_fmi2GetVersion(), DMPC_fmi2GetVersion(), PID_fmi2GetVersion(),
           Trajectory_fmi2GetVersion(), osqp_solve != 0);
    return 0;
}
"""


def _user_osqp(params, out: Path, gcc: str) -> list[Path]:
    """A user's own OSQP (the generator's, symbols not renamed), compiled into objects."""
    gen = write_dmpc_sources(out / "gen", params, DMPCSettings.from_parameters(params, Np=10, Nc=2))
    objs = out / "objs"
    objs.mkdir()
    inc = [f"-I{d}" for d in gen.osqp_include_dirs]
    cmd = [gcc, "-std=c99", *OSQP_WARNING_FLAGS, *inc, "-c", *map(str, gen.osqp_sources)]
    subprocess.run(cmd, cwd=objs, check=True, capture_output=True)
    return sorted(objs.glob("*.o"))


def _defined_globals(objects: list[Path]) -> list[str]:
    out = subprocess.run(
        ["nm", "-P", "-g", "--defined-only", *map(str, objects)], capture_output=True, text=True, check=True
    ).stdout
    return [ln.split()[0] for ln in out.splitlines() if ln and not ln.split()[0].endswith(":")]


def test_four_source_fmus_link_into_one_executable(fmus, params, tmp_path):
    """Each FMU's sources with -DFMI2_FUNCTION_PREFIX=<Model>_, plus a user's own OSQP, in one program."""
    gcc = _gcc()
    objects = []
    for name in FMU_NAMES:
        folder, listed = _sources(fmus["native", name], tmp_path / name)
        cmd = [gcc, "-std=c99", "-Wall", "-Wextra", "-Werror", f"-DFMI2_FUNCTION_PREFIX={name}_", "-c", *listed]
        proc = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, check=False)
        assert proc.returncode == 0, proc.stderr[-3000:]
        objects += [folder / Path(src).with_suffix(".o").name for src in listed]
    ours = _defined_globals(objects)
    assert ours and all(s.startswith(tuple(f"{n}_" for n in FMU_NAMES)) for s in ours), sorted(ours)[:20]
    user = _user_osqp(params, tmp_path / "user", gcc)
    (tmp_path / "main.c").write_text(MAIN_C, encoding="utf-8")
    app = tmp_path / "app"
    cmd = [gcc, "-std=c99", str(tmp_path / "main.c"), *map(str, objects), *map(str, user), "-o", str(app), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert subprocess.run([str(app)], capture_output=True, text=True, check=True).stdout == "2.0 2.0 2.0 2.0 1\n"


# ------------------------------------------------------------------------ another generation
def test_set_generates_the_dmpc_the_message_asks_for(fmus, recordings, tmp_path):
    """--set Np=30 Nc=3 preview_samples_max=5: that DMPC fixes them, refuses a preview of 6 with
    the command for it, and replays like the Python DMPC FMU set to the same values."""
    generation = native.parse_settings(["Np=30", "Nc=3", "preview_samples_max=5"])
    path = native.build_native_fmu("DMPC", tmp_path, DEFAULT_PARAMETER_FILE, generation)
    other = open_fmu(path, tmp_path / "x")
    by = {v.name: v for v in other.md.modelVariables}
    assert (by["Np"].start, by["Np"].min, by["Np"].max) == ("30", "30", "30")
    assert int(by["preview_samples"].max) == 5
    inst = other.instance()  # a longer preview is above the model description's maximum
    try:
        assert set_values(inst, other, {"preview_samples": 6}) == ERROR
        assert inst.log[-1][2] == "preview_samples = 6 is above its maximum 5"
    finally:
        inst.free()
    rec = recordings["E5"]
    values = {"Np": 30, "Nc": 3, "preview_samples": 5, **TIGHT}
    inputs = {**columns(POSE_REF, rec.refs), **columns(POSE_MEAS, rec.meas)}  # (led by 0, not 5: open loop)
    out = []
    for fmu in (fmus["python", "DMPC"], other):
        inst = started(fmu, values)
        out.append(replay(fmu, inst, inputs, DMPC_OUT, 1000, 1e-4))
        inst.free()
    py, nat = out
    np.testing.assert_array_equal(_status_class(nat[:, 6]), _status_class(py[:, 6]))
    qp = py[:, 6] > 0
    assert qp.sum() > 10
    assert np.abs(nat[~qp, :6] - py[~qp, :6]).max() <= FAST_TOL
    MEASURED["DMPC Np30 Nc3 L5 tight: max |dV|, V"] = float(np.abs(nat[:, :6] - py[:, :6]).max())


@pytest.mark.parametrize(
    ("items", "needle"),
    [
        (["Np"], "expected NAME=VALUE"),
        (["horizon=3"], "expected NAME=VALUE"),
        (["Np=x"], "'x' is not a int"),
        (["Nc=50"], "setting 'Nc' = 50 must not exceed 'Np' = 40"),
        (["loop_delay_samples=11"], "loop_delay_samples = 11 is above its maximum 10"),
        (["Np=3"], "'Nc' = 4 must not exceed 'Np' = 3"),
        (["parameter_overrides=nope = 1"], "unknown parameter 'nope'"),
    ],
)
def test_set_refuses_what_cannot_be_generated(items, needle, capsys):
    with pytest.raises(ValueError, match="--set") as exc:
        generation = native.parse_settings(items)
        native.check_generation(native.Inputs(DEFAULT_PARAMETER_FILE, load_parameters(), generation))
    assert needle in str(exc.value)
    with pytest.raises(SystemExit) as stop:  # the command line: one line, before anything is built
        build_main(["--kind", "native", "--out", "unused", "--set", *items])
    assert stop.value.code == 2 and needle in capsys.readouterr().err


def test_set_is_for_the_native_build_only(capsys):
    with pytest.raises(SystemExit) as stop:
        build_main(["--set", "Np=30"])
    assert stop.value.code == 2 and "--set applies to the native FMUs" in capsys.readouterr().err


# ------------------------------------------------------------------------ step time (measured, not asserted)
def _time_steps(fmu: Fmu, inst: Instance, inputs, outputs, n: int) -> tuple[np.ndarray, np.ndarray]:
    """ns of each fmi2DoStep (inputs set and outputs read outside the timing), and the outputs."""
    s = Stepper(fmu, inst, tuple(inputs), outputs)
    rows = np.column_stack(list(inputs.values())).tolist() if inputs else [None] * n
    do_step, c, ns, out = fmu.binary.lib.fmi2DoStep, inst.c, np.empty(n), np.empty((n, len(outputs)))
    for k in range(n):
        if inputs:
            s.in_val[:] = rows[k]
            assert fmu.binary.lib.fmi2SetReal(c, s.in_vr, s.n_in, s.in_val) == OK
        t0 = time.perf_counter_ns()
        st = do_step(c, k * 1e-4, 1e-4, 1)
        ns[k] = time.perf_counter_ns() - t0
        assert st == OK, inst.messages()
        out[k] = s.outputs()
    return ns, out


def test_ns_per_do_step_measured(fmus, recordings):
    """ns per fmi2DoStep through ctypes, each FMU on its state-test inputs (the DMPC: E1, the
    tight bounds; its OSQP steps apart). Reported, not asserted (docs/interfaces.md §8)."""
    for name in FMU_NAMES:
        inputs, outputs, values = _case_inputs(name, recordings)
        for kind in ("native", "python"):
            fmu = fmus[kind, name]
            inst = started(fmu, values)
            ns, out = _time_steps(fmu, inst, inputs, outputs, 2500)
            inst.free()
            if name == "DMPC":
                qp = out[:, 6] > 0
                assert qp.sum() > 50
                MEASURED[f"DMPC {kind}: median ns per doStep, fast path"] = float(np.median(ns[~qp]))
                MEASURED[f"DMPC {kind}: median ns per doStep, OSQP"] = float(np.median(ns[qp]))
            else:
                MEASURED[f"{name} {kind}: median ns per doStep"] = float(np.median(ns))


def test_staged_osqp_is_the_same_from_the_same_inputs(params, tmp_path):
    """OSQP's time stamp is dropped (a native FMU is reproducible), every external symbol is renamed."""
    staged = []
    for i in range(2):
        gen = write_dmpc_sources(tmp_path / f"gen{i}", params, DMPCSettings.from_parameters(params, Np=10, Nc=2))
        out = tmp_path / f"sources{i}"
        out.mkdir()
        listed = native_osqp.stage_osqp(gen, out, "DMPC_")
        staged.append({p.name: p.read_bytes() for p in sorted(out.iterdir())})
        time.sleep(1.1 * (i == 0))  # codegen's stamp has seconds
    assert staged[0] == staged[1]
    assert not any(b"autogenerated by OSQP on" in text for text in staged[0].values())
    names = staged[0][native_osqp.NAMES_HEADER].decode()
    assert "#define osqp_solve DMPC_osqp_solve" in names
    assert "#define s6d_dmpc_ws_solver DMPC_s6d_dmpc_ws_solver" in names
    assert sorted(listed) == sorted(n for n in staged[0] if n.endswith(".c"))
