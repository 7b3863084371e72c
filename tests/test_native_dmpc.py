"""The native DMPC (controller/c/s6d_dmpc.c + OSQP's generated C) against controller.dmpc.DMPC.

Spec docs/model.md §5; docs/interfaces.md §2 (preview), §5 (solver_status, state). The C is built
from the sources :func:`controller.codegen.write_dmpc_sources` generates into tmp_path
(generation settings: the parameter file's, r_w = 1, L_max = 10) and driven through
ctypes. Inputs are replayed from closed-loop runs of the Python DMPC on the nonlinear
plant (``controller.closed_loop.simulate``, 1 s each), among them two that saturate and
need OSQP on most steps (E5 at 1.6× radius, a 5 µm X step).
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from stage6dof.controller.catalogue import raster_reference, scenario_reference
from stage6dof.controller.closed_loop import simulate
from stage6dof.controller.codegen import OSQP_PREFIX, OSQP_WARNING_FLAGS, workspace_globals, write_dmpc_sources
from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.references import Reference
from stage6dof.controller.settings import DMPCSettings
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant
from tests.cbuild import CFLAGS, compile_shared

HERE = Path(__file__).resolve().parent
L_MAX = 10
FAST_TOL = 1e-9  # V, free-running replay, fast-path steps (the native DMPC's bound on the fast path)
LOCKSTEP_TOL = 1e-12  # V, one step from the same state
P_DOUBLE = ctypes.POINTER(ctypes.c_double)
MEASURED: dict[str, float] = {}  # largest differences seen, printed at the end (pytest -s)


# ------------------------------------------------------------------------ ctypes layer
class Config(ctypes.Structure):
    _fields_ = [
        ("r_w", ctypes.c_double),
        ("u_min", ctypes.c_double * 6),
        ("u_max", ctypes.c_double * 6),
        ("du_max", ctypes.c_double * 6),
        ("preview_samples", ctypes.c_int),
        ("force_qp", ctypes.c_int),
        ("max_iter", ctypes.c_int),
        ("reference_feedforward", ctypes.c_int),
        ("learning_period", ctypes.c_int),
        ("learning_gain", ctypes.c_double),
        ("learning_q_halfwidth", ctypes.c_int),
    ]


class Field(ctypes.Structure):
    _fields_ = [
        ("name", ctypes.c_char_p),
        ("type", ctypes.c_int),
        ("count", ctypes.c_size_t),
        ("data", ctypes.c_void_p),
    ]


class Native:
    """The compiled library and a few conveniences around it."""

    def __init__(self, lib: ctypes.CDLL, so: Path, workspace_c: Path, workspace_o: Path) -> None:
        self.lib, self.so, self.workspace_c, self.workspace_o = lib, so, workspace_c, workspace_o
        lib.s6d_dmpc_size.restype = ctypes.c_size_t
        lib.s6d_dmpc_fields.restype = ctypes.c_size_t
        lib.s6d_dmpc_osqp_template_ranges.restype = ctypes.c_size_t
        lib.s6d_dmpc_osqp_template_ranges.argtypes = [
            ctypes.POINTER(ctypes.c_void_p),
            ctypes.POINTER(ctypes.c_size_t),
            ctypes.c_size_t,
        ]
        self.size = lib.s6d_dmpc_size()

    def config(
        self,
        r_w: float | None = None,
        preview: int = 0,
        force_qp: bool = False,
        max_iter: int | None = None,
        learning: int = 0,
    ) -> Config:
        cfg = Config()
        self.lib.s6d_dmpc_default_config(ctypes.byref(cfg))
        if r_w is not None:
            cfg.r_w = r_w
        if max_iter is not None:
            cfg.max_iter = max_iter
        cfg.preview_samples = preview
        cfg.force_qp = int(force_qp)
        cfg.learning_period = learning
        return cfg

    def new(self, cfg: Config) -> Instance:
        inst = Instance(self, (ctypes.c_double * (self.size // 8 + 1))())
        err = ctypes.create_string_buffer(512)
        rc = self.lib.s6d_dmpc_init(inst.mem, ctypes.byref(cfg), err)
        assert rc == 0, err.value.decode()
        return inst


@dataclass
class Instance:
    native: Native
    mem: ctypes.Array

    def step(self, r: np.ndarray, q: np.ndarray) -> tuple[int, np.ndarray, str]:
        v = (ctypes.c_double * 6)()
        err = ctypes.create_string_buffer(512)
        r = np.ascontiguousarray(r, dtype=float)
        q = np.ascontiguousarray(q, dtype=float)
        rc = self.native.lib.s6d_dmpc_step(self.mem, r.ctypes.data_as(P_DOUBLE), q.ctypes.data_as(P_DOUBLE), v, err)
        return rc, np.array(v[:]), err.value.decode()

    def status(self) -> tuple[int, int, int]:
        a, b, c = ctypes.c_int(), ctypes.c_int(), ctypes.c_int()
        self.native.lib.s6d_dmpc_status(self.mem, ctypes.byref(a), ctypes.byref(b), ctypes.byref(c))
        return a.value, b.value, c.value

    def replay(self, refs: np.ndarray, meas: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = refs.shape[0]
        refs = np.ascontiguousarray(refs, dtype=float)
        meas = np.ascontiguousarray(meas, dtype=float)
        V = np.zeros((n, 6))
        status = np.zeros((n, 3), dtype=np.int64)
        ns = np.zeros(n)
        err = ctypes.create_string_buffer(512)
        rc = self.native.lib.s6d_dmpc_test_replay(
            self.mem,
            refs.ctypes.data_as(P_DOUBLE),
            meas.ctypes.data_as(P_DOUBLE),
            ctypes.c_long(n),
            V.ctypes.data_as(P_DOUBLE),
            status.ctypes.data_as(ctypes.POINTER(ctypes.c_int64)),
            ns.ctypes.data_as(P_DOUBLE),
            err,
        )
        assert rc == 0, err.value.decode()
        return V, status, ns

    def fields(self) -> dict[str, np.ndarray]:
        """name → numpy view of the field's memory (writes go into the instance)."""
        out = (Field * 16)()
        n = self.native.lib.s6d_dmpc_fields(self.mem, out, 16)
        views = {}
        for f in out[:n]:
            ct = {1: ctypes.c_double, 2: ctypes.c_int64}[f.type]
            views[f.name.decode()] = np.ctypeslib.as_array((ct * f.count).from_address(f.data))
        return views

    def state_bytes(self) -> dict[str, bytes]:
        return {k: v.tobytes() for k, v in self.fields().items()}

    def set_state_bytes(self, state: dict[str, bytes]) -> None:
        for k, v in self.fields().items():
            v[:] = np.frombuffer(state[k], dtype=v.dtype)

    def load_python_snapshot(self, s: dict) -> None:
        """A Python DMPC snapshot into the C fields (the same names and layout)."""
        f = self.fields()
        f["xi"][:] = s["xi"]
        f["u_prev"][:] = s["u_prev"]
        f["preview_count"][0] = s["preview_count"]
        f["preview_window"][:] = s["preview_window"]
        f["du"][:] = s["du"]
        f["y"][:] = s["y"]
        for key in ("solver_status", "qp_iterations", "bound_active"):
            f[key][0] = s[key]
        f["rho"][0] = s["rho"]
        for key in ("learning_phase", "learning_seen"):
            f[key][0] = s[key]
        f["learning_c"][:] = s["learning_c"]
        f["learning_v"][:] = s["learning_v"]

    def check(self) -> tuple[int, str]:
        err = ctypes.create_string_buffer(512)
        rc = self.native.lib.s6d_dmpc_check_state(self.mem, err)
        return rc, err.value.decode()


def _compile_objects(sources, out_dir: Path, include, flags) -> list[Path]:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not installed: the C algorithm tests need it")
    out_dir.mkdir(parents=True, exist_ok=True)
    cflags = [f for f in CFLAGS if f != "-shared"]
    cmd = [gcc, *cflags, *flags, *(f"-I{p}" for p in include), "-c", *map(str, sources)]
    proc = subprocess.run(cmd, cwd=out_dir, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stderr}"
    return [out_dir / (Path(s).stem + ".o") for s in sources]


@pytest.fixture(scope="module", autouse=True)
def report():
    """Print what the module measured at its end (pytest -s shows it)."""
    yield
    for k, v in MEASURED.items():
        print(f"{k}: {v:.3g}")


@pytest.fixture(scope="module")
def params():
    return load_parameters()


def build_native(out: Path, params, settings: DMPCSettings) -> Native:
    """Generate the sources for ``settings`` into ``out`` and build them into one .so."""
    src = write_dmpc_sources(out / "gen", params, settings)
    # the generated OSQP library and workspace: TOOLCHAIN's -Wno-… flags, hidden symbols
    objs = _compile_objects(
        src.osqp_sources, out / "osqp_obj", src.osqp_include_dirs, (*OSQP_WARNING_FLAGS, "-fvisibility=hidden")
    )
    isystem = [a for p in src.osqp_include_dirs for a in ("-isystem", str(p))]
    so = compile_shared(
        [*src.own_sources, HERE / "c_dmpc_replay.c", *objs],
        out,
        include=src.include_dirs,
        flags=("-pedantic", *isystem),
    )
    return Native(ctypes.CDLL(str(so)), so, src.workspace, out / "osqp_obj" / f"{src.workspace.stem}.o")


@pytest.fixture(scope="module")
def native(params, tmp_path_factory) -> Native:
    """The parameter file's design, L_max = 10, generated with r_w = 1."""
    settings = DMPCSettings.from_parameters(params, preview_samples=L_MAX)
    return build_native(tmp_path_factory.mktemp("native_dmpc"), params, settings)


# ------------------------------------------------------------------------ recorded runs
def x_step(size: float = 5e-6, at_s: float = 0.01) -> Reference:
    """A step of ``size`` in X at ``at_s`` (docs/model.md §5: 5 µm drives legs 2/3 to their limits)."""

    def f(t: np.ndarray) -> np.ndarray:
        out = np.zeros((t.size, 6))
        out[:, 0] = np.where(t >= at_s, size, 0.0)
        return out

    return Reference("X step", 1.0, None, (0,), f)


@dataclass(frozen=True)
class Case:
    name: str
    scenario: str
    preview: int
    r_w: float
    saturating: bool = False
    force_qp: bool = False
    max_iter: int | None = None  # OSQP's budget; None: the parameter file's qp_max_iter
    learning: int = 0  # learning_period, samples (docs/tracking.md §3)


CASES = {
    c.name: c
    for c in (
        Case("E1", "E1", 0, 1.0),
        Case("E5-preview10", "E5", 10, 1.0),
        Case("E5x1.6", "E5x1.6", 0, 1.0, True),
        Case("Xstep5um-preview10", "Xstep", 10, 1.0, True),
        Case("E5x1.6-rw0.3", "E5x1.6", 0, 0.3, True),
        Case("Xstep5um-preview10-rw3", "Xstep", 10, 3.0, True),
        Case("E5-force_qp", "E5", 0, 1.0, force_qp=True),
        # a budget above adaptive_rho_interval (25): rho adapts inside a solve
        Case("Xstep5um-preview10-budget400", "Xstep", 10, 1.0, True, max_iter=400),
        Case("Raster-preview10-learning", "Raster", 10, 1.0, learning=500),
    )
}


@dataclass
class Recording:
    settings: DMPCSettings
    refs: np.ndarray  # what the controller received at step k: r(t_k + L Ts)
    meas: np.ndarray
    volts: np.ndarray
    status: np.ndarray  # (n, 3)


_RECORDINGS: dict[str, Recording] = {}


def recording(params, name: str) -> Recording:
    """The Python DMPC on the nonlinear plant, 1 s, seed 0 (cached per module run)."""
    if name in _RECORDINGS:
        return _RECORDINGS[name]
    case = CASES[name]
    p = params
    if case.scenario == "E5x1.6":
        ref = scenario_reference(5, p.with_values(circle_radius=1.6 * p.value("circle_radius")))
    elif case.scenario == "Xstep":
        ref = x_step()
    elif case.scenario == "Raster":
        ref = raster_reference(p)
    else:
        ref = scenario_reference(int(case.scenario[1:]), p)
    budget = {} if case.max_iter is None else {"max_iter": case.max_iter}
    st = DMPCSettings.from_parameters(
        p, preview_samples=case.preview, r_w=case.r_w, force_qp=case.force_qp, learning_period=case.learning, **budget
    )
    res = simulate(
        StagePlant(p, seed=0), DMPC(p, st), ref, 1.0, p.value("sample_time"), lead_samples=case.preview, seed=0
    )
    k = np.arange(res.t.size, dtype=np.int64)
    refs = ref.sample((k + case.preview) * p.value("sample_time"))
    status = np.column_stack([res.solver_status, res.qp_iterations, res.bound_active.astype(np.int64)])
    _RECORDINGS[name] = rec = Recording(st, refs, res.pose_measured.copy(), res.volts.copy(), status)
    return rec


def c_config(native: Native, st: DMPCSettings, force_qp: bool | None = None) -> Config:
    fq = st.force_qp if force_qp is None else force_qp
    return native.config(
        r_w=st.r_w, preview=st.preview_samples, force_qp=fq, max_iter=st.max_iter, learning=st.learning_period
    )


def test_other_design_dimensions(params, tmp_path):
    """Np, Nc, loop_delay_samples and L_max come from the generator: a design with Np 30,
    Nc 3, one sample of loop delay in the model and L_max 5 (generated at r_w = 1, run at
    r_w = 2, preview 4) follows its Python DMPC through a saturating 5 µm X step."""
    gen = DMPCSettings.from_parameters(params, Np=30, Nc=3, loop_delay_samples=1, preview_samples=5)
    nat = build_native(tmp_path, params, gen)
    st = DMPCSettings.from_parameters(params, Np=30, Nc=3, loop_delay_samples=1, preview_samples=4, r_w=2.0)
    ref = x_step()
    res = simulate(
        StagePlant(params, seed=1), DMPC(params, st), ref, 0.3, params.value("sample_time"), lead_samples=4, seed=1
    )
    k = np.arange(res.t.size, dtype=np.int64)
    inst = nat.new(c_config(nat, st))
    assert inst.fields()["xi"].size == 18 + 6 + 6 and inst.fields()["du"].size == 18
    V, S, _ = inst.replay(ref.sample((k + 4) * params.value("sample_time")), res.pose_measured)
    np.testing.assert_array_equal(S[:, 0], res.solver_status)
    qp = res.solver_status > 0
    np.testing.assert_array_equal(S[qp, 1], res.qp_iterations[qp])
    assert qp.sum() > 1000
    dv = float(np.abs(V - res.volts).max())
    MEASURED["Np30 Nc3 delay1 preview4 rw2: max |dV|"] = dv
    assert dv <= FAST_TOL


def test_weighted_design_follows_python(params, tmp_path):
    """Per-axis tracking weights are generated into the tables (docs/tracking.md §2): a design
    weighting x and y 4×, θz 0.25× follows its Python DMPC (feedforward on, preview 8)
    through an AFM raster with learning on."""
    w = (4.0, 4.0, 0.25, 1.0, 1.0, 1.0)
    gen = DMPCSettings.from_parameters(params, preview_samples=8, tracking_weights=w)
    nat = build_native(tmp_path, params, gen)
    st = DMPCSettings.from_parameters(params, preview_samples=8, tracking_weights=w, learning_period=500)
    d = DMPC(params, st)
    assert not np.allclose(d.tracking.Q, np.eye(6))  # the weights shape the cost
    ref = raster_reference(params)
    res = simulate(StagePlant(params, seed=2), d, ref, 0.2, params.value("sample_time"), lead_samples=8, seed=2)
    k = np.arange(res.t.size, dtype=np.int64)
    inst = nat.new(c_config(nat, st))
    V, S, _ = inst.replay(ref.sample((k + 8) * params.value("sample_time")), res.pose_measured)
    np.testing.assert_array_equal(S[:, 0], res.solver_status)
    dv = float(np.abs(V - res.volts).max())
    MEASURED["weighted raster learning: max |dV|"] = dv
    assert dv <= FAST_TOL


def test_state_saved_mid_learning_continues_bit_identical(native, params):
    """The learning memory is part of the state (docs/tracking.md §3): fields saved in the
    middle of learning and written into a fresh instance continue bit for bit, and match
    the Python DMPC restored from its own snapshot at the same sample."""
    rec = recording(params, "Raster-preview10-learning")
    cfg = c_config(native, rec.settings)
    inst = native.new(cfg)
    k0, n = 2750, 1500  # inside the sixth period: the corrections are learned and moving
    inst.replay(rec.refs[:k0], rec.meas[:k0])
    saved = inst.state_bytes()
    c = np.frombuffer(saved["learning_c"])
    assert c.size == 6 * 500 and np.abs(c).max() > 1e-9, "the memory holds a learned correction"
    ref_V, _, _ = inst.replay(rec.refs[k0 : k0 + n], rec.meas[k0 : k0 + n])
    end = inst.state_bytes()
    fresh = native.new(cfg)
    fresh.set_state_bytes(saved)
    assert fresh.check() == (0, "")
    V, _, _ = fresh.replay(rec.refs[k0 : k0 + n], rec.meas[k0 : k0 + n])
    assert V.tobytes() == ref_V.tobytes() and fresh.state_bytes() == end
    np.testing.assert_allclose(V, rec.volts[k0 : k0 + n], rtol=0, atol=FAST_TOL)
    forgot = native.new(cfg)
    zero = np.zeros(6 * 500).tobytes()
    forgot.set_state_bytes({**saved, "learning_c": zero, "learning_v": zero})
    V2, _, _ = forgot.replay(rec.refs[k0 : k0 + n], rec.meas[k0 : k0 + n])
    assert np.abs(V2 - ref_V).max() > 1e-6  # what was learned changes the continuation


# ------------------------------------------------------------------------ the OSQP copy
def _symbols(so: Path) -> dict[str, tuple[int, int]]:
    nm = shutil.which("nm")
    if nm is None:
        pytest.skip("nm (binutils) is not installed")
    out = subprocess.run([nm, "-S", "--defined-only", str(so)], capture_output=True, text=True, check=True).stdout
    syms = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4:
            syms[parts[3]] = (int(parts[0], 16), int(parts[1], 16))
    return syms


def test_copy_covers_every_global_of_the_generated_workspace(native):
    """The walk of the template reaches every global workspace.c defines, each with its full size,
    and nothing else; the copy is self-contained (no word of it points into the template)."""
    syms = _symbols(native.so)
    base = ctypes.cast(native.lib.s6d_dmpc_init, ctypes.c_void_p).value - syms["s6d_dmpc_init"][0]
    names = [name for _, name, _ in workspace_globals(native.workspace_c.read_text(encoding="utf-8"))]
    globs = {n: (base + syms[n][0], syms[n][1]) for n in names}
    assert len(globs) == len(names) and all(n.startswith(OSQP_PREFIX) for n in names)
    assert set(_symbols(native.workspace_o)) == set(names)  # the compiled workspace defines these, no more

    cap = 512
    src, size = (ctypes.c_void_p * cap)(), (ctypes.c_size_t * cap)()
    n = native.lib.s6d_dmpc_osqp_template_ranges(src, size, cap)
    assert 0 < n < cap
    visited = [(src[i], size[i]) for i in range(n)]
    exact = {(a, s) for a, s in visited}
    for name, (a, s) in globs.items():
        assert (a, s) in exact, f"{name} ({s} bytes) is not copied whole"
    for a, s in visited:
        assert any(g <= a and a + s <= g + gs for g, gs in globs.values()), f"block {a:#x}+{s} is no workspace global"
    MEASURED["workspace globals"] = len(globs)
    MEASURED["workspace bytes"] = sum(s for _, s in globs.values())

    inst = native.new(native.config())
    err = ctypes.create_string_buffer(512)
    assert native.lib.s6d_dmpc_osqp_check(inst.mem, err) == 0, err.value.decode()


# ------------------------------------------------------------------------ against Python
@pytest.mark.parametrize("name", list(CASES))
def test_replay_matches_python(native, params, name):
    """Free-running replay: the same path at every step, the same OSQP iteration counts,
    V within 1e-9 V on fast-path steps and on OSQP steps."""
    rec = recording(params, name)
    case = CASES[name]
    inst = native.new(c_config(native, rec.settings))
    V, status, _ = inst.replay(rec.refs, rec.meas)
    np.testing.assert_array_equal(status[:, 0], rec.status[:, 0])  # solver_status
    np.testing.assert_array_equal(status[:, 2], rec.status[:, 2])  # bound_active
    qp = rec.status[:, 0] > 0
    np.testing.assert_array_equal(status[qp, 1], rec.status[qp, 1])  # qp_iterations
    dv = np.abs(V - rec.volts).max(axis=1)
    fast_max = float(dv[~qp].max()) if (~qp).any() else 0.0
    qp_max = float(dv[qp].max()) if qp.any() else 0.0
    MEASURED[f"{name}: fast steps"] = float((~qp).sum())
    MEASURED[f"{name}: OSQP steps"] = float(qp.sum())
    MEASURED[f"{name}: max |dV| fast"] = fast_max
    MEASURED[f"{name}: max |dV| OSQP"] = qp_max
    assert fast_max <= FAST_TOL
    # OSQP steps: the same iterations on the same data (above), so agreement is far inside
    # the solver's eps_abs = 1e-4; assert the fast path's bound there too
    assert qp_max <= FAST_TOL
    if case.saturating:
        assert qp.sum() > 3000, "the case should need OSQP on many steps"
    if case.force_qp:
        assert qp.all() and not status[:, 2].all()  # every step solved; bound_active only where needed


@pytest.mark.parametrize("name", ["E5x1.6", "Xstep5um-preview10-rw3"])
def test_lockstep_matches_python(native, params, name):
    """Every step from the Python's own state (its snapshot loaded into the C fields): one
    step of each agrees to 1e-12 V, on both paths (the state layouts are the same)."""
    rec = recording(params, name)
    py = DMPC(params, rec.settings)
    inst = native.new(c_config(native, rec.settings))
    worst = np.zeros(2)
    for k in range(rec.refs.shape[0]):
        inst.load_python_snapshot(py.snapshot())
        u = py.step(rec.refs[k], rec.meas[k])
        rc, v, msg = inst.step(rec.refs[k], rec.meas[k])
        assert rc == 0, msg
        assert inst.status()[0] == py.solver_status
        path = int(py.solver_status > 0)
        worst[path] = max(worst[path], float(np.abs(v - u).max()))
    MEASURED[f"{name}: lockstep max |dV| fast"] = worst[0]
    MEASURED[f"{name}: lockstep max |dV| OSQP"] = worst[1]
    assert worst.max() <= LOCKSTEP_TOL


def test_two_instances_interleaved_equal_each_alone(native, params):
    """No shared mutable state: A and B stepped alternately equal each run alone, bit for bit."""
    ra, rb = recording(params, "E5x1.6"), recording(params, "Xstep5um-preview10-rw3")
    alone = []
    for rec in (ra, rb):
        V, status, _ = native.new(c_config(native, rec.settings)).replay(rec.refs, rec.meas)
        alone.append((V, status))
    a, b = native.new(c_config(native, ra.settings)), native.new(c_config(native, rb.settings))
    n = ra.refs.shape[0]
    Va, Vb = np.zeros((n, 6)), np.zeros((n, 6))
    Sa, Sb = np.zeros((n, 3), np.int64), np.zeros((n, 3), np.int64)
    for k in range(n):
        for inst, rec, V, S in ((a, ra, Va, Sa), (b, rb, Vb, Sb)):
            rc, V[k], msg = inst.step(rec.refs[k], rec.meas[k])
            assert rc == 0, msg
            S[k] = inst.status()
    for (V, S), (Vi, Si) in zip(alone, ((Va, Sa), (Vb, Sb)), strict=True):
        assert V.tobytes() == Vi.tobytes()
        np.testing.assert_array_equal(S, Si)


def _template_bytes(native: Native) -> bytes:
    syms = _symbols(native.so)
    base = ctypes.cast(native.lib.s6d_dmpc_init, ctypes.c_void_p).value - syms["s6d_dmpc_init"][0]
    names = sorted(_symbols(native.workspace_o))
    return b"".join(ctypes.string_at(base + syms[n][0], syms[n][1]) for n in names)


def test_instances_never_write_the_template(native, params):
    """The generated globals are only read: byte-identical after instances were set up and solved."""
    before = _template_bytes(native)
    rec = recording(params, "Xstep5um-preview10-rw3")
    inst = native.new(c_config(native, rec.settings))
    _, S, _ = inst.replay(rec.refs[:2000], rec.meas[:2000])
    assert (S[:, 0] > 0).sum() > 1000
    assert _template_bytes(native) == before


def test_two_instances_in_threads_equal_each_alone(native, params):
    """Two instances replayed at the same time in two threads (ctypes releases the GIL)."""
    recs = [recording(params, "E5x1.6"), recording(params, "Xstep5um-preview10-rw3")]
    alone = [native.new(c_config(native, r.settings)).replay(r.refs, r.meas)[:2] for r in recs]
    insts = [native.new(c_config(native, r.settings)) for r in recs]
    out: list = [None, None]

    def run(i: int) -> None:
        out[i] = insts[i].replay(recs[i].refs, recs[i].meas)[:2]

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for (V, S), (Vt, St) in zip(alone, out, strict=True):
        assert V.tobytes() == Vt.tobytes() and S.tobytes() == St.tobytes()


# ------------------------------------------------------------------------ state
def test_state_fields_round_trip_bit_identical(native, params):
    """Fields saved mid-run and written back (into the same and into a fresh instance) make
    every later step bit-identical; without the adaptive rho the continuation differs (a
    budget of 400 iterations, so that rho adapts)."""
    rec = recording(params, "Xstep5um-preview10-budget400")
    cfg = c_config(native, rec.settings)
    inst = native.new(cfg)
    names = list(inst.fields())
    assert names == [
        "xi",
        "u_prev",
        "preview_count",
        "preview_window",
        "du",
        "y",
        "solver_status",
        "qp_iterations",
        "bound_active",
        "rho",
        "learning_phase",
        "learning_seen",
        "learning_c",
        "learning_v",
    ]
    assert set(names) == set(DMPC(params, rec.settings).snapshot())  # the Python snapshot's names
    k0, n = 3000, 1500
    inst.replay(rec.refs[:k0], rec.meas[:k0])
    saved = inst.state_bytes()
    rho = np.frombuffer(saved["rho"])[0]
    assert rho != rec.settings.rho, "pick a save point where rho has adapted"
    ref_V, ref_S, _ = inst.replay(rec.refs[k0 : k0 + n], rec.meas[k0 : k0 + n])
    assert (ref_S[:, 0] > 0).sum() > n // 2
    end = inst.state_bytes()

    inst.set_state_bytes(saved)
    assert inst.check() == (0, "")
    V, S, _ = inst.replay(rec.refs[k0 : k0 + n], rec.meas[k0 : k0 + n])
    assert V.tobytes() == ref_V.tobytes() and S.tobytes() == ref_S.tobytes() and inst.state_bytes() == end

    fresh = native.new(cfg)  # its solver copy starts at the nominal rho: restored lazily
    fresh.set_state_bytes(saved)
    V, S, _ = fresh.replay(rec.refs[k0 : k0 + n], rec.meas[k0 : k0 + n])
    assert V.tobytes() == ref_V.tobytes() and S.tobytes() == ref_S.tobytes() and fresh.state_bytes() == end

    no_rho = native.new(cfg)
    no_rho.set_state_bytes({**saved, "rho": np.array([rec.settings.rho]).tobytes()})
    V, _, _ = no_rho.replay(rec.refs[k0 : k0 + n], rec.meas[k0 : k0 + n])
    assert V.tobytes() != ref_V.tobytes()
    MEASURED["round trip: rho at the save point"] = float(rho)


def test_check_state_refuses_bad_fields(native):
    inst = native.new(native.config(preview=3))
    f = inst.fields()
    assert f["preview_window"].size == 24
    f["preview_count"][0] = 5
    rc, msg = inst.check()
    assert rc == 1 and "preview_count" in msg and "5" in msg
    f["preview_count"][0] = 4
    f["rho"][0] = -1.0
    rc, msg = inst.check()
    assert rc == 1 and "rho" in msg


# ------------------------------------------------------------------------ errors
@pytest.mark.parametrize(
    ("which", "index", "value"),
    [("reference_pose", 2, np.nan), ("measured_pose", 4, np.inf), ("measured_pose", 0, -np.inf)],
)
def test_non_finite_input_is_an_error_naming_it(native, params, which, index, value):
    rec = recording(params, "E5x1.6")
    inst = native.new(c_config(native, rec.settings))
    twin = native.new(c_config(native, rec.settings))
    inst.replay(rec.refs[:200], rec.meas[:200])
    twin.replay(rec.refs[:200], rec.meas[:200])
    before = inst.state_bytes()
    r, q = rec.refs[200].copy(), rec.meas[200].copy()
    (r if which == "reference_pose" else q)[index] = value
    rc, _, msg = inst.step(r, q)
    assert rc == 1 and f"{which}[{index}]" in msg and "finite" in msg, msg
    assert inst.state_bytes() == before
    # the failed call left no trace: both continue identically
    V1, _, _ = inst.replay(rec.refs[200:400], rec.meas[200:400])
    V2, _, _ = twin.replay(rec.refs[200:400], rec.meas[200:400])
    assert V1.tobytes() == V2.tobytes()


def test_overflowing_prediction_is_an_error_and_undoes_the_preview(native, params):
    inst = native.new(native.config(preview=10))
    rec = recording(params, "E5-preview10")
    inst.replay(rec.refs[:50], rec.meas[:50])
    before = inst.state_bytes()
    rc, _, msg = inst.step(np.full(6, 1e306), rec.meas[50])
    assert rc == 1 and "overflowed" in msg, msg
    assert inst.state_bytes() == before


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("r_w", 0.0, "r_w"),
        ("r_w", np.nan, "r_w"),
        ("preview_samples", L_MAX + 1, "preview_samples"),
        ("preview_samples", -1, "preview_samples"),
        ("u_min", 100.0, "u_min[0]"),
        ("u_min", 60.0, "V_bias"),
        ("du_max", 0.0, "du_max[0]"),
    ],
)
def test_init_refuses_bad_configuration(native, field, value, needle):
    cfg = native.config()
    if field in ("u_min", "du_max"):
        getattr(cfg, field)[0] = value
    else:
        setattr(cfg, field, value)
    mem = (ctypes.c_double * (native.size // 8 + 1))()
    err = ctypes.create_string_buffer(512)
    assert native.lib.s6d_dmpc_init(mem, ctypes.byref(cfg), err) == 1
    assert needle in err.value.decode(), err.value.decode()


def test_workspace_parse_refuses_unknown_globals():
    with pytest.raises(ValueError, match="unknown type"):
        workspace_globals("OSQPSolver s = {\n};\nOSQPFoo x = {\n};\n")
    with pytest.raises(ValueError, match="no OSQPSolver"):
        workspace_globals("OSQPFloat x[3];\n")


# ------------------------------------------------------------------------ timing (measured only)
def test_step_time_measured(native, params):
    """Per-step wall time of s6d_dmpc_step in C (clock_gettime around each call): reported,
    not asserted (docs/interfaces.md §8)."""
    rec = recording(params, "Xstep5um-preview10")
    _, S, ns = native.new(c_config(native, rec.settings)).replay(rec.refs, rec.meas)
    qp = S[:, 0] > 0
    rec_e1 = recording(params, "E1")
    _, S1, ns1 = native.new(c_config(native, rec_e1.settings)).replay(rec_e1.refs, rec_e1.meas)
    rec5 = recording(params, "E5x1.6")
    _, S5, ns5 = native.new(c_config(native, rec5.settings, force_qp=True)).replay(rec5.refs, rec5.meas)
    assert (S1[:, 0] == 0).all() and (S5[:, 0] > 0).all()
    for label, t in (
        ("OSQP path, X step", ns[qp]),
        ("OSQP path, E5x1.6 force_qp", ns5),
        ("fast path, E1", ns1),
    ):
        MEASURED[f"time {label}: median µs"] = float(np.median(t)) / 1e3
        MEASURED[f"time {label}: p99 µs"] = float(np.percentile(t, 99)) / 1e3
    MEASURED["X step: median OSQP iterations"] = float(np.median(S[qp, 1]))
