"""C twins of the PID and of the Trajectory against the Python (docs/model.md §5 PID, §6;
docs/interfaces.md §1, §2, §5).

The C (controller/c/s6d_pid.c, s6d_trajectory.c, s6d_csvref.c) is compiled with the
project's flags against headers that controller/codegen_pid_trajectory.py generates into
tmp_path, and called through ctypes. References: the Python PID FMU adapter and the
Trajectory FMU adapter (fmus/adapters/), the direct loop's recorded runs
(controller.closed_loop.simulate) and controller.references.
"""

from __future__ import annotations

import ctypes as C  # noqa: N812 - C.c_double reads like the C it mirrors
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.closed_loop import simulate
from stage6dof.controller.codegen_pid_trajectory import pid_header, trajectory_header
from stage6dof.controller.pid import PID
from stage6dof.controller.reference_csv import load_reference_csv
from stage6dof.controller.references import ReferenceError, transformed
from stage6dof.controller.settings import PIDSettings
from stage6dof.fmus.adapters.base import FmuInputError
from stage6dof.fmus.adapters.controllers import PID as PIDAdapter  # noqa: N811
from stage6dof.fmus.adapters.trajectory import Trajectory as TrajectoryAdapter
from stage6dof.plant_model.dynamics import StageDynamics
from stage6dof.plant_model.parameters import DEFAULT_PARAMETER_FILE, load_parameters
from stage6dof.plant_model.plant import StagePlant
from tests.cbuild import compile_shared

ROOT = Path(__file__).resolve().parents[1]
C_DIR = ROOT / "controller" / "c"
COMMON = ROOT / "plant_model" / "c"
SOURCES = ("s6d_format.c", "s6d_pid.c", "s6d_csvref.c", "s6d_trajectory.c")
SQUARE_CSV = ROOT / "examples" / "reference-square.csv"
TS = 1e-4
CHEAP_OVERRIDE = "V_bias = 50.0"  # a design "with overrides" equal to the file: its margins search is cached

# Test-only C: layout of the structs, loops for sampling and timing (C99 clock()).
HELPER_C = r"""
#include <stddef.h>
#include <time.h>
#include "s6d_pid.h"
#include "s6d_trajectory.h"

size_t layout(int i)
{
    const size_t v[] = {
        sizeof(s6d_pid), offsetof(s6d_pid, use_p), offsetof(s6d_pid, u), offsetof(s6d_pid, e_prev),
        sizeof(s6d_pid_params), offsetof(s6d_pid_params, k_i), offsetof(s6d_pid_params, parameter_overrides),
        sizeof(s6d_trajectory), offsetof(s6d_trajectory, csv), offsetof(s6d_trajectory, t0),
        offsetof(s6d_trajectory, h), sizeof(s6d_trajectory_params), offsetof(s6d_trajectory_params, lead_samples),
        offsetof(s6d_trajectory_params, sample_time), sizeof(s6d_field), sizeof(s6d_error),
    };
    return i < 0 ? sizeof v / sizeof v[0] : v[i];
}

void traj_steps(const s6d_trajectory *tr, long long first, long n, double *out)
{
    long i;
    for (i = 0; i < n; ++i) s6d_trajectory_at_step(tr, first + i, out + 6 * i);
}

void traj_outputs(const s6d_trajectory *tr, const double *t, long n, double *out)
{
    long i;
    for (i = 0; i < n; ++i) s6d_trajectory_output(tr, t[i], out + 6 * i);
}

int pid_run(s6d_pid *pid, const double *r, const double *q, long n, double *u, s6d_error *err)
{
    long i;
    for (i = 0; i < n; ++i) {
        if (s6d_pid_step(pid, r + 6 * i, q + 6 * i, u + 6 * i, err) != S6D_OK) return (int)i + 1;
    }
    return 0;
}

double pid_ns_per_step(s6d_pid *pid, long n)
{
    double r[6] = {0}, q[6] = {0}, u[6], sink = 0.0;
    clock_t c0 = clock();
    long i;
    for (i = 0; i < n; ++i) {
        r[0] = 1e-9 * (double)(i % 97);
        q[1] = -1e-9 * (double)(i % 89);
        s6d_pid_step(pid, r, q, u, NULL);
        sink += u[0];
    }
    return sink != sink ? -1.0 : 1e9 * (double)(clock() - c0) / CLOCKS_PER_SEC / (double)n;
}

double traj_ns_per_step(const s6d_trajectory *tr, long n)
{
    double r[6], sink = 0.0;
    clock_t c0 = clock();
    long i;
    for (i = 0; i < n; ++i) {
        s6d_trajectory_at_step(tr, i, r);
        sink += r[0] + r[5];
    }
    return sink != sink ? -1.0 : 1e9 * (double)(clock() - c0) / CLOCKS_PER_SEC / (double)n;
}
"""


# ---------------------------------------------------------------------------------
# ctypes mirrors of the C structs (checked against the C layout in test_struct_layout)

D6 = C.c_double * 6


class Error(C.Structure):
    _fields_ = [("msg", C.c_char * 512)]

    @property
    def text(self) -> str:
        return self.msg.decode("utf-8")


class Field(C.Structure):
    _fields_ = [("name", C.c_char_p), ("type", C.c_int), ("count", C.c_size_t), ("data", C.c_void_p)]


class PidParams(C.Structure):
    _fields_ = [
        ("sample_time", C.c_double),
        ("tuning", C.c_int),
        ("loop_delay_samples", C.c_long),
        ("k_i", D6),
        ("k_p", D6),
        ("parameter_overrides", C.c_char_p),
    ]


class Pid(C.Structure):
    _fields_ = [
        ("T", C.c_double * 36),
        ("k_i", D6),
        ("k_p", D6),
        ("kiTs", D6),
        ("u_min", D6),
        ("u_max", D6),
        ("V_bias", C.c_double),
        ("sample_time", C.c_double),
        ("use_p", C.c_int),
        ("u", D6),
        ("e_prev", D6),
    ]


class TrajParams(C.Structure):
    _fields_ = [
        ("scenario", C.c_int),
        ("reference_csv", C.c_char_p),
        ("amplitude_scale", C.c_double),
        ("frequency_scale", C.c_double),
        ("centre", D6),
        ("lead_samples", C.c_long),
        ("sample_time", C.c_double),
        ("ramp_in_s", C.c_double),
    ]


class CsvRef(C.Structure):
    _fields_ = [("n", C.c_size_t), ("times", C.POINTER(C.c_double)), ("poses", C.POINTER(C.c_double))]


class Traj(C.Structure):
    _fields_ = [
        ("scenario", C.c_int),
        ("identity", C.c_int),
        ("amplitude_scale", C.c_double),
        ("frequency_scale", C.c_double),
        ("centre", D6),
        ("lead_samples", C.c_long),
        ("sample_time", C.c_double),
        ("ramp_in_s", C.c_double),
        ("csv", CsvRef),
        ("t0", C.c_double),
        ("h", C.c_double),
    ]


def _dptr(a: np.ndarray):
    return a.ctypes.data_as(C.POINTER(C.c_double))


class Native:
    """The compiled twins and the test helper, with typed signatures."""

    def __init__(self, so: Path) -> None:
        lib = self.lib = C.CDLL(str(so))
        P, E, R = C.POINTER, C.POINTER(Error), C.c_int
        sig = {
            "s6d_pid_default_params": (None, [P(PidParams)]),
            "s6d_pid_init": (R, [P(Pid), P(PidParams), E]),
            "s6d_pid_reset": (None, [P(Pid)]),
            "s6d_pid_check_step": (R, [P(Pid), C.c_double, E]),
            "s6d_pid_step": (R, [P(Pid), P(C.c_double), P(C.c_double), P(C.c_double), E]),
            "s6d_pid_fields": (C.c_size_t, [P(Pid), P(Field)]),
            "s6d_trajectory_default_params": (None, [P(TrajParams)]),
            "s6d_trajectory_init": (R, [P(Traj), P(TrajParams), E]),
            "s6d_trajectory_free": (None, [P(Traj)]),
            "s6d_trajectory_start": (None, [P(Traj), C.c_double]),
            "s6d_trajectory_first_step": (R, [P(Traj), C.c_double, E]),
            "s6d_trajectory_reference": (None, [P(Traj), C.c_double, P(C.c_double)]),
            "s6d_trajectory_at_step": (None, [P(Traj), C.c_longlong, P(C.c_double)]),
            "s6d_trajectory_output": (None, [P(Traj), C.c_double, P(C.c_double)]),
            "s6d_trajectory_fields": (C.c_size_t, [P(Traj), P(Field)]),
            "layout": (C.c_size_t, [C.c_int]),
            "traj_steps": (None, [P(Traj), C.c_longlong, C.c_long, P(C.c_double)]),
            "traj_outputs": (None, [P(Traj), P(C.c_double), C.c_long, P(C.c_double)]),
            "pid_run": (R, [P(Pid), P(C.c_double), P(C.c_double), C.c_long, P(C.c_double), E]),
            "pid_ns_per_step": (C.c_double, [P(Pid), C.c_long]),
            "traj_ns_per_step": (C.c_double, [P(Traj), C.c_long]),
        }
        for name, (res, args) in sig.items():
            fn = getattr(lib, name)
            fn.restype, fn.argtypes = res, args

    # --- PID
    def pid_params(self, **values) -> PidParams:
        p = PidParams()
        self.lib.s6d_pid_default_params(C.byref(p))
        for k, v in values.items():
            if k in ("k_i", "k_p"):
                getattr(p, k)[:] = [float(x) for x in v]
            elif k == "parameter_overrides":
                p.parameter_overrides = v.encode()
            else:
                setattr(p, k, v)
        return p

    def pid(self, **values) -> Pid:
        pid, err = Pid(), Error()
        status = self.lib.s6d_pid_init(C.byref(pid), C.byref(self.pid_params(**values)), C.byref(err))
        assert status == 0, err.text
        return pid

    def pid_error(self, **values) -> str:
        pid, err = Pid(), Error()
        assert self.lib.s6d_pid_init(C.byref(pid), C.byref(self.pid_params(**values)), C.byref(err)) == 1
        return err.text

    def pid_run(self, pid: Pid, r: np.ndarray, q: np.ndarray) -> np.ndarray:
        r, q = np.ascontiguousarray(r, float), np.ascontiguousarray(q, float)
        u, err = np.empty_like(r), Error()
        failed = self.lib.pid_run(C.byref(pid), _dptr(r), _dptr(q), len(r), _dptr(u), C.byref(err))
        assert failed == 0, err.text
        return u

    # --- Trajectory
    def traj_params(self, **values) -> TrajParams:
        p = TrajParams()
        self.lib.s6d_trajectory_default_params(C.byref(p))
        for k, v in values.items():
            if k == "centre":
                p.centre[:] = [float(x) for x in v]
            elif k == "reference_csv":
                p.reference_csv = str(v).encode()
            else:
                setattr(p, k, v)
        return p

    def traj(self, **values) -> Traj:
        tr, err = Traj(), Error()
        status = self.lib.s6d_trajectory_init(C.byref(tr), C.byref(self.traj_params(**values)), C.byref(err))
        assert status == 0, err.text
        return tr

    def traj_error(self, **values) -> str:
        tr, err = Traj(), Error()
        assert self.lib.s6d_trajectory_init(C.byref(tr), C.byref(self.traj_params(**values)), C.byref(err)) == 1
        assert not tr.csv.times and not tr.csv.poses and tr.csv.n == 0  # nothing left allocated
        return err.text

    def traj_steps(self, tr: Traj, n: int, first: int = 0) -> np.ndarray:
        out = np.empty((n, 6))
        self.lib.traj_steps(C.byref(tr), first, n, _dptr(out))
        return out

    def traj_outputs(self, tr: Traj, times: np.ndarray) -> np.ndarray:
        t = np.ascontiguousarray(times, float)
        out = np.empty((t.size, 6))
        self.lib.traj_outputs(C.byref(tr), _dptr(t), t.size, _dptr(out))
        return out

    def fields(self, obj: C.Structure, kind: str) -> list[Field]:
        out = (Field * 4)()
        n = getattr(self.lib, f"s6d_{kind}_fields")(C.byref(obj), out)
        return list(out[:n])


def _field_bytes(fields: list[Field]) -> list[bytes]:
    return [C.string_at(f.data, 8 * f.count) for f in fields]


def _restore(fields: list[Field], saved: list[bytes]) -> None:
    for f, b in zip(fields, saved, strict=True):
        C.memmove(f.data, b, len(b))


# ---------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def gen_dir(tmp_path_factory, params) -> Path:
    """The generated headers: margins gains for delays 0 and 1 (2 is left out on purpose)."""
    out = tmp_path_factory.mktemp("gen")
    (out / "s6d_pid_config.h").write_text(
        pid_header(params, delays=(0, 1), overrides=(CHEAP_OVERRIDE,)), encoding="utf-8"
    )
    (out / "s6d_trajectory_config.h").write_text(trajectory_header(params), encoding="utf-8")
    return out


def _build(gen: Path, out: Path, flags: tuple[str, ...] = ()) -> Native:
    helper = out / "helper.c"
    helper.write_text(HELPER_C, encoding="utf-8")
    so = compile_shared(
        [*(C_DIR / s for s in SOURCES), helper], out, include=[C_DIR, COMMON, gen], flags=("-pedantic", *flags)
    )
    return Native(so)


@pytest.fixture(scope="module")
def native(gen_dir, tmp_path_factory) -> Native:
    return _build(gen_dir, tmp_path_factory.mktemp("so"))


@pytest.fixture(scope="module")
def resources(tmp_path_factory) -> Path:
    """An FMU resources folder for the Python adapters (the parameter file only)."""
    res = tmp_path_factory.mktemp("resources")
    shutil.copy2(DEFAULT_PARAMETER_FILE, res / "stage6dof.toml")
    return res


def _pid_adapter(
    resources: Path, *, tuning: int = 1, delay: int = 0, ts: float | None = None, k_i=None, overrides: str = ""
) -> PIDAdapter:
    a = PIDAdapter(instance_name="pid", resources=str(resources))
    a.set_integer([a.vr_tuning, a.vr_delay], [tuning, delay])
    if ts is not None:
        a.set_real([a.vr_ts], [ts])
    if k_i is not None:
        a.set_real(a.vr_ki, list(k_i))
    a.set_string([a.vr_overrides], [overrides])
    a.setup_experiment(0.0, None, None)
    a.exit_initialization_mode()
    return a


def _adapter_run(a: PIDAdapter, r: np.ndarray, q: np.ndarray, h: float) -> np.ndarray:
    out = np.empty_like(r)
    for k in range(len(r)):
        a.set_real(a.vr_ref + a.vr_meas, [*r[k], *q[k]])
        a.do_step(k * h, h)
        out[k] = a.get_real(a.vr_volts)
    return out


def _volt_err(c: np.ndarray, py: np.ndarray) -> float:
    """max |ΔV| / max(|V|, 100 V): the criterion 1e-12·max(|V|, 100 V)."""
    return float(np.max(np.abs(c - py) / np.maximum(np.abs(py), 100.0)))


# ---------------------------------------------------------------------------------
# build, layout


def test_struct_layout(native):
    lib = native.lib
    n = lib.layout(-1)
    got = [lib.layout(i) for i in range(n)]
    want = [
        C.sizeof(Pid),
        Pid.use_p.offset,
        Pid.u.offset,
        Pid.e_prev.offset,
        C.sizeof(PidParams),
        PidParams.k_i.offset,
        PidParams.parameter_overrides.offset,
        C.sizeof(Traj),
        Traj.csv.offset,
        Traj.t0.offset,
        Traj.h.offset,
        C.sizeof(TrajParams),
        TrajParams.lead_samples.offset,
        TrajParams.sample_time.offset,
        C.sizeof(Field),
        C.sizeof(Error),
    ]
    assert got == want


def test_one_translation_unit(gen_dir, tmp_path):
    """Every source in one TU with S6D_API=static (how an FMU compiles them): no clashing names."""
    unit = tmp_path / "all.c"
    unit.write_text("".join(f'#include "{s}"\n' for s in SOURCES), encoding="utf-8")
    compile_shared(
        [unit],
        tmp_path,
        include=[C_DIR, COMMON, gen_dir],
        flags=("-pedantic", "-DS6D_API=static", "-Wno-unused-function"),
    )


def test_generated_constants_are_the_libraries(params, gen_dir):
    """The defaults the C starts from are the Python's: rule gains, paper gains, Ts."""
    text = (gen_dir / "s6d_pid_config.h").read_text(encoding="utf-8")
    rule = PID(params).k_i
    assert "{0, 0.0001, 0, {" + ", ".join(repr(float(k)) for k in rule) + "}}" in text
    paper = PID(params, PIDSettings.from_parameters(params, tuning="paper")).k_i
    assert "{" + ", ".join(repr(float(k)) for k in paper) + "}" in text
    traj = (gen_dir / "s6d_trajectory_config.h").read_text(encoding="utf-8")
    half = StageDynamics(params).strokes() / 2
    assert "S6D_TRAJ_STROKE_HALF[6] = {" + ", ".join(repr(float(h)) for h in half) + "}" in traj


# ---------------------------------------------------------------------------------
# PID


def test_pid_defaults_are_the_adapters(native, resources):
    p = native.pid_params()
    a = PIDAdapter(instance_name="pid", resources=str(resources))
    assert list(p.k_i) == [a.get_real([vr])[0] for vr in a.vr_ki]  # the FMU's k_i start values, exactly
    assert p.sample_time == a.get_real([a.vr_ts])[0] and p.tuning == 1 and p.loop_delay_samples == 0


@pytest.fixture(scope="module")
def recorded(params):
    """Closed-loop runs of the Python direct loop with the Python PID: (r(t_k), q_meas(t_k), u(k))."""
    runs = {}
    for scenario, duration, tuning in (("E1", 0.3, "margins"), ("E5", 0.5, "margins"), ("E5", 0.3, "paper")):
        pid = PID(params, PIDSettings.from_parameters(params, tuning=tuning))
        res = simulate(StagePlant(params, seed=0), pid, scenario_reference(scenario, params), duration, TS, seed=0)
        runs[(scenario, tuning)] = (res.reference, res.pose_measured, res.volts)
    return runs


@pytest.mark.parametrize("key", [("E1", "margins"), ("E5", "margins"), ("E5", "paper")])
def test_pid_replays_the_closed_loop(native, recorded, key):
    r, q, volts = recorded[key]
    pid = native.pid(tuning=1 if key[1] == "margins" else 2)
    u = native.pid_run(pid, r, q)
    err = _volt_err(u, volts)
    print(f"PID replay {key}: {len(r)} steps, max |ΔV|/max(|V|,100) = {err:.3g}")
    assert err <= 1e-12
    assert np.ptp(volts, axis=0).max() > 1.0  # the run did move the legs
    assert np.array_equal(np.asarray(pid.u), u[-1])


def _random_inputs(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    r = rng.uniform(-3e-6, 3e-6, (n, 6)) * np.array([1, 1, 30, 10, 10, 1])
    q = r + rng.normal(0.0, 2e-7, (n, 6)) * np.array([1, 1, 30, 10, 10, 1])
    q[n // 2 : n // 2 + 300] -= 2e-5  # a stretch that drives the legs into their clip
    return r, q


PID_CASES = {
    "margins-d0": {},
    "margins-d1": {"delay": 1},
    "paper-d0": {"tuning": 2},
    "paper-d3": {"tuning": 2, "delay": 3},
    "explicit-margins": {"k_i": (3e9, 4e9, 5e9, 6e8, 7e8, 8e8)},
    "explicit-paper-d5-ts": {"tuning": 2, "delay": 5, "ts": 5e-5, "k_i": (1e9, 2e9, 3e9, 4e8, 5e8, 6e8)},
    "overrides": {"overrides": CHEAP_OVERRIDE},
}


@pytest.mark.parametrize("case", list(PID_CASES))
def test_pid_matches_the_adapter_on_random_inputs(native, resources, case):
    """Gains picked as the Python adapter picks them (exactly), then per-step outputs to 1e-12."""
    kw = PID_CASES[case]
    ts = kw.get("ts", TS)
    a = _pid_adapter(resources, **kw)
    c_kw = {"tuning": kw.get("tuning", 1), "loop_delay_samples": kw.get("delay", 0), "sample_time": ts}
    if "k_i" in kw:
        c_kw["k_i"] = kw["k_i"]
    if "overrides" in kw:
        c_kw["parameter_overrides"] = kw["overrides"]
    pid = native.pid(**c_kw)
    assert list(pid.k_i) == list(a._model.k_i)
    r, q = _random_inputs(list(PID_CASES).index(case), 3000)
    u = native.pid_run(pid, r, q)
    py = _adapter_run(a, r, q, ts)
    err = _volt_err(u, py)
    print(f"PID random {case}: max |ΔV|/max(|V|,100) = {err:.3g}, bit-identical steps {np.mean(u == py):.3f}")
    assert err <= 1e-12
    assert np.any(py == 0.0) or np.any(py == 100.0)  # the clip was exercised


def test_pid_proportional_path(native, params):
    """k_p > 0 (library setting, no FMU parameter): the velocity-form P term as the Python adds it."""
    k_i, k_p = (2e9, 3e9, 3e9, 5e8, 5e8, 5e8), (4e5, 3e5, 3e5, 2e5, 2e5, 1e5)
    py = PID(params, PIDSettings.from_parameters(params, k_i=k_i, k_p=k_p))
    pid = native.pid(k_i=k_i, k_p=k_p)
    assert pid.use_p == 1
    r, q = _random_inputs(7, 2000)
    u = native.pid_run(pid, r, q)
    ref = np.array([py.step(r[k], q[k]) for k in range(len(r))])
    assert _volt_err(u, ref) <= 1e-12
    assert np.allclose(np.asarray(pid.e_prev), py.snapshot()["e"], rtol=1e-12, atol=1e-24)


def test_pid_refuses_what_it_has_no_gains_for(native):
    msg = native.pid_error(loop_delay_samples=2)
    assert "loop_delay_samples = 2" in msg and "generated delays there: 0, 1" in msg
    assert msg.endswith("python -m stage6dof.fmus.build --kind native --out DIR --set loop_delay_samples=2")
    msg = native.pid_error(sample_time=5e-5)
    assert "sample_time = 5e-05 s" in msg and "generated delays there: none" in msg
    assert msg.endswith("--set loop_delay_samples=0 sample_time=5e-05")
    msg = native.pid_error(parameter_overrides="zeta = 0.02")
    assert msg.startswith("parameter_overrides = 'zeta = 0.02': no design generated")
    assert msg.endswith(
        "python -m stage6dof.fmus.build --kind native --out DIR --set parameter_overrides='zeta = 0.02'"
    )
    # what does not need generated gains works at any delay and sample time
    native.pid(tuning=2, loop_delay_samples=7, sample_time=2e-4)
    native.pid(k_i=(1.0,) * 6, loop_delay_samples=7, sample_time=2e-4)


def test_pid_refuses_bad_parameters_and_inputs(native):
    assert native.pid_error(tuning=3) == "tuning = 3 must be 1 (margins) or 2 (paper)"
    assert native.pid_error(sample_time=0.0) == "sample_time = 0.0 s must be a finite number > 0"
    assert native.pid_error(loop_delay_samples=-1).startswith("loop_delay_samples = -1")
    k_i = [1.0] * 6
    k_i[3] = -2.0
    assert native.pid_error(k_i=k_i) == "k_i_4 = -2.0 V/(m.s) must be a finite number >= 0"
    k_i[3] = float("nan")
    assert native.pid_error(k_i=k_i).startswith("k_i_4 = nan")
    pid = native.pid()
    u, err = D6(), Error()
    r = D6(*([1e-7] * 6))
    assert native.lib.s6d_pid_step(C.byref(pid), r, D6(), u, C.byref(err)) == 0
    before = bytes(pid)
    q = D6(0, 0, float("nan"), 0, 0, 0)
    assert native.lib.s6d_pid_step(C.byref(pid), r, q, u, C.byref(err)) == 1
    assert err.text == "PID step: measured_pose[2] (alpha) = nan is not a finite number"
    assert bytes(pid) == before  # state untouched


def test_pid_step_size_check(native):
    pid, err = native.pid(), Error()
    assert native.lib.s6d_pid_check_step(C.byref(pid), 1e-4 * (1 + 5e-10), C.byref(err)) == 0
    assert native.lib.s6d_pid_check_step(C.byref(pid), 2e-4, C.byref(err)) == 1
    assert err.text.startswith("communication step 0.0002 s differs from sample_time = 0.0001 s")


def test_pid_state_round_trip(native):
    pid = native.pid()
    fields = native.fields(pid, "pid")
    assert [(f.name, f.type, f.count) for f in fields] == [(b"u", 1, 6), (b"e_prev", 1, 6)]
    r, q = _random_inputs(3, 400)
    native.pid_run(pid, r[:200], q[:200])
    saved = _field_bytes(fields)
    first = native.pid_run(pid, r[200:], q[200:])
    native.lib.s6d_pid_reset(C.byref(pid))
    assert list(pid.u) == [50.0] * 6 and list(pid.e_prev) == [0.0] * 6
    _restore(fields, saved)
    assert np.array_equal(native.pid_run(pid, r[200:], q[200:]), first)


# ---------------------------------------------------------------------------------
# Trajectory: E1-E10


TRANSFORMS = {
    "identity": (1.0, 1.0, (0.0,) * 6),
    "scaled": (1.7, 2.5, (1e-6, -2e-6, 3e-5, 0.0, -1e-5, 5e-7)),
}


def _expected_steps(reference, n: int, lead: int, t0: float = 0.0, h: float = TS) -> np.ndarray:
    """The Trajectory adapter's block rule: r(t0 + (k + L)·h) for k = 0 … n−1."""
    steps = np.arange(0, n, dtype=np.int64) + lead
    return reference.sample(t0 + steps * h)


def _traj_err(c: np.ndarray, py: np.ndarray, axis_range: np.ndarray) -> float:
    scale = np.maximum(np.abs(py), axis_range[None, :])
    diff = np.abs(c - py)
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.where(diff == 0.0, 0.0, diff / scale)
    return float(np.max(rel))


@pytest.mark.parametrize("lead", [0, 10])
@pytest.mark.parametrize("transform", list(TRANSFORMS))
@pytest.mark.parametrize("scenario", range(1, 11))
def test_trajectory_scenarios(native, params, scenario, transform, lead):
    """Every step of the whole experiment (and 0.2 s past its end) against controller.references."""
    a, f, c = TRANSFORMS[transform]
    ref = transformed(scenario_reference(scenario, params), a, f, c)
    n = int(round(ref.duration_s / TS)) + 2000
    py = _expected_steps(ref, n, lead)
    tr = native.traj(scenario=scenario, amplitude_scale=a, frequency_scale=f, centre=c, lead_samples=lead)
    out = native.traj_steps(tr, n)
    err = _traj_err(out, py, np.ptp(py, axis=0))
    assert err <= 1e-12, f"E{scenario} {transform} L={lead}: {err:.3g}"
    if transform == "identity" and lead == 0:
        print(f"E{scenario}: {n} steps, max rel diff {err:.3g}, non-identical values {np.count_nonzero(out != py)}")
    native.lib.s6d_trajectory_free(C.byref(tr))


def _adapter_traj(resources: Path, t0: float, **values) -> TrajectoryAdapter:
    a = TrajectoryAdapter(instance_name="traj", resources=str(resources))
    ints = {"scenario": a.vr_scenario, "lead_samples": a.vr_lead}
    for k, v in values.items():
        if k in ints:
            a.set_integer([ints[k]], [v])
        elif k == "reference_csv":
            a.set_string([a.vr_csv], [str(v)])
        elif k == "centre":
            a.set_real(a.vr_centre, list(v))
        else:
            a.set_real([{"amplitude_scale": a.vr_amp, "frequency_scale": a.vr_freq, "sample_time": a.vr_ts}[k]], [v])
    a.setup_experiment(t0, None, None)
    a.exit_initialization_mode()
    return a


@pytest.mark.parametrize("lead", [10, 0])
@pytest.mark.parametrize("scenario", [3, 5, 9, 0])
def test_trajectory_output_rule_is_the_adapters(native, resources, scenario, lead):
    """Through the adapter's own doStep: start time ≠ 0, lead, grid and off-grid points
    (off the grid only without a lead: a leading reference refuses another step)."""
    kw = {
        "scenario": scenario,
        "lead_samples": lead,
        "amplitude_scale": 0.8,
        "frequency_scale": 1.3,
        "centre": (1e-7, 0, 0, 0, 0, -1e-7),
    }
    if scenario == 0:
        kw["reference_csv"] = SQUARE_CSV
    t0, h = 0.25, TS
    a = _adapter_traj(resources, t0, **kw)
    tr = native.traj(**kw)
    native.lib.s6d_trajectory_start(C.byref(tr), t0)
    err = Error()
    py, times = [a.get_real(a.vr_ref)], [t0]
    assert native.lib.s6d_trajectory_first_step(C.byref(tr), h, C.byref(err)) == 0, err.text
    t = t0
    for k in range(1500):
        a.do_step(t, h)
        t = t0 + (k + 1) * h
        py.append(a.get_real(a.vr_ref))
        times.append(t)
    # off the grid (a variable step seen by the adapter as well): r(t + L·h)
    for dt in (0.37 * h, 2.71 * h):
        if lead > 0:
            with pytest.raises(FmuInputError, match="differs from sample_time"):
                a.do_step(t, dt)
            continue
        a.do_step(t, dt)
        t = t + dt
        py.append(a.get_real(a.vr_ref))
        times.append(t)
    out = native.traj_outputs(tr, np.array(times))
    assert np.array_equal(out, np.array(py))
    native.lib.s6d_trajectory_free(C.byref(tr))


def test_trajectory_refuses_bad_parameters(native):
    assert native.traj_error(scenario=11) == "scenario = 11 must be 0 (CSV) or an experiment 1 ... 10"
    assert native.traj_error(scenario=0) == "scenario = 0 (CSV) needs reference_csv, which is empty"
    assert native.traj_error(frequency_scale=0.0) == "frequency_scale must be > 0, got 0.0"
    assert native.traj_error(centre=(0, 0, float("inf"), 0, 0, 0)) == "alpha_centre = inf is not a finite number"
    assert native.traj_error(lead_samples=-1).startswith("lead_samples = -1")
    tr, err = native.traj(lead_samples=3), Error()
    assert native.lib.s6d_trajectory_first_step(C.byref(tr), 2e-4, C.byref(err)) == 1
    assert err.text == "communication step 0.0002 s differs from sample_time = 0.0001 s with lead_samples > 0"
    tr = native.traj(lead_samples=0)
    assert native.lib.s6d_trajectory_first_step(C.byref(tr), 2e-4, C.byref(err)) == 0  # no lead: any step


def test_trajectory_state_round_trip(native):
    tr, err = native.traj(scenario=8, lead_samples=4), Error()
    native.lib.s6d_trajectory_start(C.byref(tr), 0.125)
    assert native.lib.s6d_trajectory_first_step(C.byref(tr), TS, C.byref(err)) == 0
    fields = native.fields(tr, "trajectory")
    assert [(f.name, f.type, f.count) for f in fields] == [(b"t0", 1, 1), (b"h", 1, 1)]
    saved = _field_bytes(fields)
    times = 0.125 + np.arange(1000) * TS
    before = native.traj_outputs(tr, times)
    native.lib.s6d_trajectory_start(C.byref(tr), 0.0)  # another start, step unknown
    assert tr.t0 == 0.0 and tr.h == 0.0
    _restore(fields, saved)
    assert tr.t0 == 0.125 and tr.h == TS
    assert np.array_equal(native.traj_outputs(tr, times), before)


# ---------------------------------------------------------------------------------
# Trajectory: CSV references


@pytest.fixture(scope="module")
def generated_csv(tmp_path_factory, params) -> Path:
    """A smooth six-axis path at uneven times, within 10 % of every stroke (CRLF, spaces, reordered columns)."""
    rng = np.random.default_rng(11)
    n = 3000
    t = 0.05 + np.cumsum(rng.uniform(2e-5, 8e-4, n))
    half = StageDynamics(params).strokes() / 2
    poses = 0.1 * half * np.sin(2 * np.pi * np.outer(t, rng.uniform(0.5, 3.0, 6)) + rng.uniform(0, 6, 6))
    cols = ["z", "time", "x", "theta_y", "y", "alpha", "theta_x"]
    idx = {"time": None, "x": 0, "y": 1, "alpha": 2, "theta_x": 3, "theta_y": 4, "z": 5}
    lines = [" , ".join(cols)]
    for k in range(n):
        lines.append(",".join(repr(float(t[k] if idx[c] is None else poses[k, idx[c]])) for c in cols))
    path = tmp_path_factory.mktemp("csv") / "generated.csv"
    path.write_bytes(("\r\n".join(lines) + "\r\n\r\n").encode())
    return path


@pytest.mark.parametrize("lead", [0, 10])
@pytest.mark.parametrize("transform", list(TRANSFORMS))
@pytest.mark.parametrize("which", ["square", "generated"])
def test_trajectory_csv(native, params, generated_csv, which, transform, lead):
    path = SQUARE_CSV if which == "square" else generated_csv
    a, f, c = TRANSFORMS[transform]
    base = load_reference_csv(path, params)
    ref = transformed(base, a, f, c)
    n = int(round(ref.duration_s / TS)) + 3000  # past the last row: held
    py = _expected_steps(ref, n, lead, t0=-0.01)
    tr = native.traj(scenario=0, reference_csv=path, amplitude_scale=a, frequency_scale=f, centre=c, lead_samples=lead)
    assert tr.csv.n == (7 if which == "square" else 3000)
    native.lib.s6d_trajectory_start(C.byref(tr), -0.01)  # before the first row too
    out = native.traj_steps(tr, n)
    err = _traj_err(out, py, np.ptp(py, axis=0))
    if transform == "identity" and lead == 0:
        print(f"CSV {which}: {n} steps, max rel diff {err:.3g}, non-identical {np.count_nonzero(out != py)}")
    assert err <= 1e-12
    native.lib.s6d_trajectory_free(C.byref(tr))
    native.lib.s6d_trajectory_free(C.byref(tr))  # twice is safe
    assert tr.csv.n == 0


HEADER = "time,x,y,alpha,theta_x,theta_y,z"
ROW0 = "0.0,0,0,0,0,0,0"

# Files the Python refuses with a ReferenceError: the C must say exactly the same.
PYTHON_REFUSALS = {
    "empty": "",
    "only-blank": "\n  \n,,,\n",
    "unknown-column": "time,x,y,alpha,theta_x,theta_y,zz\n" + ROW0,
    "twice": "time,x,y,alpha,theta_x,x,z\n" + ROW0,
    "twice-later": "time,x,y,alpha,theta_x,theta_y,z,w,time\n" + ROW0,
    "missing": " time , x,y,alpha,theta_x,theta_y\n0,0,0,0,0,0",
    "no-rows": HEADER + "\n\n",
    "too-few": HEADER + "\n" + ROW0 + "\n0.1,0,0,0,0,0\n",
    "too-many": HEADER + "\n" + ROW0 + "\n0.1,0,0,0,0,0,0,0\n",
    "not-a-number": HEADER + "\n" + ROW0 + "\n0.1,0,abc,0,0,0,0\n",
    "hex": HEADER + "\n" + ROW0 + "\n0.1,0,0,0x10,0,0,0\n",
    "bad-underscore": HEADER + "\n" + ROW0 + "\n0.1,1_e-7,0,0,0,0,0\n",
    "empty-field": HEADER + "\n" + ROW0 + "\n0.1,0,0,0,0,,0\n",
    "exponent-only": HEADER + "\n" + ROW0 + "\n0.1,0,0,0,0,0,1e\n",
    "nan": HEADER + "\n" + ROW0 + "\n0.1,0,0,0,nan,0,0\n",
    "inf": HEADER + "\n" + ROW0 + "\n0.1,0,0,0,0,-Infinity,0\n",
    "overflow": HEADER + "\n" + ROW0 + "\n1e400,0,0,0,0,0,0\n",
    "bad-z-and-x": HEADER + "\n" + ROW0 + "\n0.1,x1,0,0,0,0,z1\n",
    "duplicate-time": HEADER + "\n" + ROW0 + "\n0.1,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n",
    "backwards": HEADER + "\n" + ROW0 + "\n0.35,0,0,0,0,0,0\n0.2,0,0,0,0,0,0\n",
    "number-before-time": HEADER + "\n" + ROW0 + "\n0.0,0,0,0,0,0,0\n0.3,0,q,0,0,0,0\n",
    "stroke": HEADER + "\n" + ROW0 + "\n0.1,1e-05,0,0,0,0,0\n",
    "stroke-alpha": HEADER + "\n" + ROW0 + "\n0.1,0,0,-0.000104,0,0,0\n",
    "quoted": 'time,x,"y",alpha,theta_x,theta_y,z\n' + ROW0 + '\n0.1,"1e-7",0,"2""",0,0,0\n',
}


def _volts_refusal(params) -> str:
    """A pose inside every stroke whose static leg voltages leave 0 … 100 V."""
    g_inv = np.linalg.inv(StageDynamics(params).static_gain)
    half = StageDynamics(params).strokes() / 2
    pose = 0.9 * half * np.sign(g_inv[1])
    return HEADER + "\n" + ROW0 + "\n0.1," + ",".join(repr(float(v)) for v in pose) + "\n"


def _write(tmp_path: Path, name: str, content: str | bytes) -> Path:
    path = tmp_path / f"{name}.csv"
    path.write_bytes(content if isinstance(content, bytes) else content.encode("utf-8"))
    return path


@pytest.mark.parametrize("case", [*PYTHON_REFUSALS, "volts", "no-file", "directory"])
def test_csv_refusals_say_what_the_python_says(native, params, tmp_path, case):
    if case == "volts":
        path = _write(tmp_path, case, _volts_refusal(params))
    elif case == "no-file":
        path = tmp_path / "missing.csv"
    elif case == "directory":
        path = tmp_path
    else:
        path = _write(tmp_path, case, PYTHON_REFUSALS[case])
    with pytest.raises(ReferenceError) as exc:
        load_reference_csv(path, params)
    msg = native.traj_error(scenario=0, reference_csv=path)
    # references.validate formats numpy scalars with !r ("np.float64(0.1)"); the C writes the number
    assert msg == re.sub(r"np\.float64\(([^)]*)\)", r"\1", str(exc.value))
    if case == "volts":
        assert "static inverse" in msg


# What the Python accepts (the C too, with the same samples): quoting, blank lines, CR line ends, underscores.
PYTHON_ACCEPTS = {
    "quoted-crlf": 'time,x,y,alpha,theta_x,theta_y,z\r\n"0.0",0,0,0,0,0,0\r\n\r\n"0.1","1e-7",0,0,0,0,0\r\n',
    "cr-only": HEADER + "\r0,0,0,0,0,0,0\r0.2,1e-7,2e-7,0,0,0,3e-7",
    "underscores-spaces": HEADER + "\n 0 ,0,0,0,0,0,0\n1_0.5 , 1_0e-8 ,\t-2.5E-7\t,.5e-5,1.e-6,0,+1e-7\n",
    "blank-rows": "\n\n" + HEADER + "\n  ,  \n" + ROW0 + "\n,,,,,,\n0.1,1e-7,0,0,0,0,0\n",
}


@pytest.mark.parametrize("case", list(PYTHON_ACCEPTS))
def test_csv_accepts_what_the_python_accepts(native, params, tmp_path, case):
    path = _write(tmp_path, case, PYTHON_ACCEPTS[case])
    ref = load_reference_csv(path, params)
    tr = native.traj(scenario=0, reference_csv=path)
    times = np.linspace(-0.1, 12.0, 5001)
    want = ref.sample(times)
    got = np.array([_reference(native, tr, t) for t in times])
    assert np.array_equal(got, want)
    native.lib.s6d_trajectory_free(C.byref(tr))


def _reference(native: Native, tr: Traj, t: float) -> list[float]:
    out = D6()
    native.lib.s6d_trajectory_reference(C.byref(tr), t, out)
    return list(out)


# Files the Python does not refuse cleanly (or accepts) that the C refuses, naming row and column.
C_REFUSALS = {
    "not-utf8": (HEADER + "\n" + ROW0 + "\n0.1,0,\xff,0,0,0,0\n", "data row 2 (line 3), column 'y'", "not UTF-8"),
    "nul": (HEADER + "\n" + ROW0 + "\n0.1,0,0,0\x00,0,0,0\n", "data row 2 (line 3), column 'alpha'", "control"),
    "control": (HEADER + "\n0.0,0,0,0,0,0,\x01\n", "data row 1 (line 2), column 'z'", "control character"),
    "header-junk": ("time,x,y,\x80alpha,theta_x,theta_y,z\n" + ROW0, "header row (line 1), column 4", "not UTF-8"),
    "long-field": (
        HEADER + "\n" + ROW0 + "\n0.1," + "0" * 70 + ",0,0,0,0,0\n",
        "data row 2 (line 3), column 'x'",
        "field longer than 64 bytes",
    ),
    "long-line": (
        HEADER + "\n" + ROW0 + "\n0.1,0,0,0,0,0," + " " * 1100 + "0\n",
        "data row 2 (line 3), column 'z'",
        "line longer than 1024 bytes",
    ),
    "duration": (
        HEADER + "\n" + ROW0 + "\n2e6,0,0,0,0,0,0\n",
        "data row 2 (line 3), column 'time'",
        "beyond the longest reference",
    ),
    "open-quote": (
        HEADER + "\n" + ROW0 + '\n0.1,0,"0,0,0,0,0\n',
        "data row 2 (line 3), column 'y'",
        "quoted field runs past",
    ),
}


@pytest.mark.parametrize("case", list(C_REFUSALS))
def test_csv_junk_is_refused_with_row_and_column(native, tmp_path, case):
    content, where, what = C_REFUSALS[case]
    path = _write(tmp_path, case, content.encode("latin-1"))
    msg = native.traj_error(scenario=0, reference_csv=path)
    assert msg.startswith(f"{path}, {where}: ") and what in msg, msg


def test_csv_row_limit(gen_dir, tmp_path):
    """More rows than S6D_CSVREF_MAX_ROWS (compiled small here) are refused at the first one too many."""
    small = _build(gen_dir, tmp_path, ("-DS6D_CSVREF_MAX_ROWS=50L",))
    path = _write(tmp_path, "rows", HEADER + "\n" + "".join(f"{k * 0.01!r},0,0,0,0,0,0\n" for k in range(51)))
    msg = small.traj_error(scenario=0, reference_csv=path)
    assert msg == f"{path}, data row 51 (line 52), column 'time': more than 50 data rows"
    ok = _write(tmp_path, "rows50", HEADER + "\n" + "".join(f"{k * 0.01!r},0,0,0,0,0,0\n" for k in range(50)))
    small.traj(scenario=0, reference_csv=ok)


# ---------------------------------------------------------------------------------
# messages: numbers as Python writes them


def test_numbers_in_messages_are_pythons(native):
    """s6d_format_repr == repr(float), s6d_format_fixed(x, 3) == f"{x:.3f}" over many magnitudes."""
    lib = native.lib
    lib.s6d_format_repr.argtypes = [C.c_double, C.c_char_p]
    lib.s6d_format_fixed.argtypes = [C.c_double, C.c_int, C.c_char_p]
    rng = np.random.default_rng(5)
    values = [0.0, -0.0, 1.0, 100.0, 0.1, 0.35, 1e-6, 1e-4, 1e-5, 1e15, 1e16, 123456789012345678.0, 5e-324]
    values += [1.7976931348623157e308, float("nan"), float("inf"), -float("inf"), 2.0**52, 0.30000000000000004]
    values += list(rng.normal(size=300) * 10.0 ** rng.integers(-30, 30, 300))
    values += list(np.round(rng.normal(size=100) * 1e4) / 1e3)  # short decimals
    buf = C.create_string_buffer(40)
    for v in values:
        lib.s6d_format_repr(v, buf)
        assert buf.value.decode() == repr(float(v))
        if abs(v) < 1e15:
            lib.s6d_format_fixed(v, 3, buf)
            assert buf.value.decode() == f"{v:.3f}"


# ---------------------------------------------------------------------------------
# cost


def test_ns_per_step(native, generated_csv):
    """One PID step and one Trajectory output in C, in ns (reported; loose bound: well under a 10 kHz step)."""
    pid = native.pid()
    costs = {"PID": native.lib.pid_ns_per_step(C.byref(pid), 2_000_000)}
    for name, kw in (
        ("E5", {"scenario": 5}),
        ("E9", {"scenario": 9}),
        ("CSV 3000 rows", {"scenario": 0, "reference_csv": generated_csv}),
    ):
        tr = native.traj(**kw)
        costs[f"Trajectory {name}"] = native.lib.traj_ns_per_step(C.byref(tr), 2_000_000)
        native.lib.s6d_trajectory_free(C.byref(tr))
    print("ns per step: " + ", ".join(f"{k} {v:.1f}" for k, v in costs.items()))
    assert all(0 < v < 5000 for v in costs.values())


# ---------------------------------------------------------------------------------
# heavy variants


@pytest.mark.slow
def test_pid_design_with_overrides(params, resources, tmp_path):
    """A real parameter_overrides design (another leg matrix and clip): its own margins search (slow)."""
    text = "V_max = 90.0\nr = 0.042"
    gen = tmp_path / "gen"
    gen.mkdir()
    (gen / "s6d_pid_config.h").write_text(pid_header(params, delays=(0,), overrides=(text,)), encoding="utf-8")
    (gen / "s6d_trajectory_config.h").write_text(trajectory_header(params), encoding="utf-8")
    native = _build(gen, tmp_path)
    a = _pid_adapter(resources, overrides=text)
    pid = native.pid(parameter_overrides=text)
    assert list(pid.k_i) == list(a._model.k_i) and list(pid.u_max) == [90.0] * 6
    assert list(pid.T) == list(a._model.legs.T.reshape(-1))
    r, q = _random_inputs(21, 3000)
    u = native.pid_run(pid, r, q)
    py = _adapter_run(a, r, q, TS)
    assert _volt_err(u, py) <= 1e-12 and np.any(py == 90.0)


VALGRIND_DRIVER = r"""
#include <stdio.h>
#include "s6d_pid.h"
#include "s6d_trajectory.h"

int main(int argc, char **argv)
{
    s6d_error err;
    s6d_pid pid;
    s6d_pid_params pp;
    double r[6], q[6] = {0}, u[6];
    long k;
    int i;
    for (i = 1; i < argc; ++i) {
        s6d_trajectory_params p;
        s6d_trajectory tr;
        s6d_trajectory_default_params(&p);
        p.scenario = 0;
        p.reference_csv = argv[i];
        p.lead_samples = 3;
        if (s6d_trajectory_init(&tr, &p, &err) != S6D_OK) {
            printf("%s\n", err.msg);
            continue;
        }
        for (k = -10; k < 20000; k += 7) s6d_trajectory_at_step(&tr, k, r);
        s6d_trajectory_free(&tr);
    }
    s6d_pid_default_params(&pp);
    pp.loop_delay_samples = 9;
    if (s6d_pid_init(&pid, &pp, &err) == S6D_OK) return 2;
    pp.loop_delay_samples = 1;
    if (s6d_pid_init(&pid, &pp, &err) != S6D_OK) return 3;
    for (k = 0; k < 1000; ++k) {
        r[0] = 1e-6;
        s6d_pid_step(&pid, r, q, u, &err);
    }
    return 0;
}
"""


@pytest.mark.slow
def test_valgrind_clean(gen_dir, generated_csv, tmp_path):
    """Loading good and refused CSV files and stepping: no invalid access, nothing leaked."""
    valgrind, gcc = shutil.which("valgrind"), shutil.which("gcc")
    if valgrind is None or gcc is None:
        pytest.skip("valgrind and gcc are needed")
    import subprocess

    driver = tmp_path / "driver.c"
    driver.write_text(VALGRIND_DRIVER, encoding="utf-8")
    exe = tmp_path / "driver"
    cmd = [
        gcc,
        "-std=c99",
        "-g",
        "-O1",
        "-ffp-contract=off",
        "-Wall",
        "-Wextra",
        "-Werror",
        *(f"-I{p}" for p in (C_DIR, COMMON, gen_dir)),
        str(driver),
        *(str(C_DIR / s) for s in SOURCES),
        "-o",
        str(exe),
        "-lm",
    ]
    subprocess.run(cmd, check=True, capture_output=True)
    files = [SQUARE_CSV, generated_csv, tmp_path / "missing.csv", tmp_path]
    for name, content in [*PYTHON_REFUSALS.items(), *((k, v[0]) for k, v in C_REFUSALS.items())]:
        files.append(_write(tmp_path, name, content.encode("latin-1")))
    proc = subprocess.run(
        [
            valgrind,
            "--error-exitcode=9",
            "--leak-check=full",
            "--errors-for-leak-kinds=all",
            "-q",
            str(exe),
            *map(str, files),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("\n") == len(files) - 2  # every refused file said why
