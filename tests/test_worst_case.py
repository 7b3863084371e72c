"""A bounded worst case (docs/worst-case.md): the DMPC's iteration budget and the plant's
constant per-step work, in the Python libraries and their C twins alike.

- DMPC (§2): with the budget ``max_iter`` exhausted a step reports solver_status 2 and
  qp_iterations = max_iter, applies clip(u(k−1) + clip(Δu₁, ±Δu_max), u_min, u_max) of
  the last iterate and keeps that iterate as the next warm start; the C DMPC does the
  same steps (lockstep 1e-12 V, free-running 1e-9 V), and a state restored mid-run
  continues bit for bit in both.
- Plant (§3): every step draws exactly six normals (the generator state after step k is
  numpy's after 6 (NOISE_BLOCK + 1 + k) draws) and rewrites one row of the noise ring,
  never the whole block.
- OSQP's generated C in a source FMU (fmus/native_osqp.py): no pragma, clean under
  -Werror, the template const.
"""

from __future__ import annotations

import ctypes
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from stage6dof.controller.codegen import workspace_globals, write_dmpc_sources
from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.settings import DMPCSettings
from stage6dof.fmus.native_osqp import fix_warnings, stage_osqp
from stage6dof.plant_model.codegen import write_plant_header
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import NOISE_BLOCK, StagePlant, _pcg64_words
from tests.cbuild import compile_shared
from tests.test_native_dmpc import FAST_TOL, L_MAX, Native, build_native
from tests.test_native_plant import BENCH, C_DIR, SOURCES, NativePlant, _load

BUDGET = 5
# V, one budget-limited step from the same state: measured up to 1.3e-12 V (~60 V: a few
# hundred ulps) — an unconverged iterate keeps the rounding differences a converged solve
# damps (tests/test_native_dmpc.py holds those to 1e-12)
LOCKSTEP_BUDGET_TOL = 1e-11
FAR = np.array([1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1e-3])  # m, m, rad, rad, rad, m: far outside the stroke


@pytest.fixture(scope="module")
def params():
    return load_parameters()


@pytest.fixture(scope="module")
def native(params, tmp_path_factory) -> Native:
    settings = DMPCSettings.from_parameters(params, preview_samples=L_MAX)
    return build_native(tmp_path_factory.mktemp("worst_case_dmpc"), params, settings)


def far_inputs(n: int, seed: int = 21) -> tuple[np.ndarray, np.ndarray]:
    """References far outside the stroke with a random sign per axis and step; a pose near home."""
    rng = np.random.default_rng(seed)
    refs = rng.choice([-1.0, 1.0], size=(n, 6)) * FAR
    meas = rng.uniform(-1.0, 1.0, size=(n, 6)) * FAR * 1e-3
    return refs, meas


def budget_settings(params, budget: int = BUDGET) -> DMPCSettings:
    return DMPCSettings.from_parameters(params, max_iter=budget)


def documented_move(st: DMPCSettings, u_prev: np.ndarray, iterate: np.ndarray) -> np.ndarray:
    """docs/worst-case.md §2: the last iterate's first move clipped to |Δu|, then to u_min … u_max."""
    du = np.minimum(np.maximum(iterate[:6], -np.array(st.du_max)), np.array(st.du_max))
    return np.minimum(np.maximum(u_prev + du, np.array(st.u_min)), np.array(st.u_max))


def test_default_budget_comes_from_the_parameter_file(params):
    assert DMPCSettings.from_parameters(params).max_iter == params.value("qp_max_iter")
    q = params.with_values(qp_max_iter=7)
    assert DMPCSettings.from_parameters(q).max_iter == 7


def test_python_budget_exhausted_step_applies_the_documented_move(params):
    st = budget_settings(params)
    d = DMPC(params, st)
    refs, meas = far_inputs(300)
    exhausted = 0
    for r, q in zip(refs, meas, strict=True):
        u_prev = d.u_prev
        u = d.step(r, q)
        status = d.status
        assert status.solver_status in (1, 2)
        if status.solver_status == 2:
            exhausted += 1
            assert status.qp_iterations == BUDGET and status.bound_active
            assert np.array_equal(u, documented_move(st, u_prev, d.qp.x))
            assert np.array_equal(d.last_du, d.qp.x)  # the iterate is the next warm start
        else:
            assert status.qp_iterations <= BUDGET
    assert exhausted > 250, "far references should exhaust a 5-iteration budget on most steps"


def test_a_larger_budget_changes_the_step(params):
    """The budget is what the solver runs: the same inputs with 5 and 400 iterations differ."""
    refs, meas = far_inputs(50)
    small, large = DMPC(params, budget_settings(params)), DMPC(params, budget_settings(params, 400))
    us = [small.step(r, q) for r, q in zip(refs, meas, strict=True)]
    ul = [large.step(r, q) for r, q in zip(refs, meas, strict=True)]
    assert small.status.qp_iterations == BUDGET and large.status.qp_iterations > BUDGET
    assert not np.array_equal(np.array(us), np.array(ul))


def test_native_budget_exhausted_steps_match_python(native, params):
    """Free-running: the same status and iterations every step, V within 1e-9 V; lockstep
    from the Python's state: 1e-11 V and the documented move of the C's own iterate."""
    st = budget_settings(params)
    refs, meas = far_inputs(2000)
    py = DMPC(params, st)
    inst = native.new(native.config(max_iter=BUDGET))
    V, status, _ = inst.replay(refs, meas)
    py_V = np.array([py.step(r, q) for r, q in zip(refs, meas, strict=True)])
    py_status = DMPC(params, st)
    statuses = []
    for r, q in zip(refs, meas, strict=True):
        py_status.step(r, q)
        statuses.append(py_status.status[:2])
    np.testing.assert_array_equal(status[:, :2], np.array(statuses))
    assert (status[:, 0] == 2).sum() > 1500 and (status[status[:, 0] == 2, 1] == BUDGET).all()
    assert float(np.abs(V - py_V).max()) <= FAST_TOL

    py = DMPC(params, st)
    lock = native.new(native.config(max_iter=BUDGET))
    for r, q in zip(refs[:300], meas[:300], strict=True):
        lock.load_python_snapshot(py.snapshot())
        u_prev = py.u_prev
        u = py.step(r, q)
        rc, v, msg = lock.step(r, q)
        assert rc == 0, msg
        assert lock.status()[:2] == tuple(py.status[:2])
        assert float(np.abs(v - u).max()) <= LOCKSTEP_BUDGET_TOL
        if py.solver_status == 2:
            assert np.array_equal(v, documented_move(st, u_prev, lock.fields()["du"]))


def test_native_refuses_a_budget_below_one(native):
    cfg = native.config(max_iter=0)
    mem = (ctypes.c_double * (native.size // 8 + 1))()
    err = ctypes.create_string_buffer(512)
    assert native.lib.s6d_dmpc_init(mem, ctypes.byref(cfg), err) == 1
    assert "max_iter must be an integer >= 1, got 0" in err.value.decode()


def test_state_restored_mid_run_continues_bit_for_bit(native, params):
    """Saved after 400 budget-limited steps, restored into the same and a fresh instance:
    the next 400 steps are bit-identical (Python snapshot and C fields alike)."""
    st = budget_settings(params)
    refs, meas = far_inputs(800, seed=3)
    py = DMPC(params, st)
    for r, q in zip(refs[:400], meas[:400], strict=True):
        py.step(r, q)
    snap = py.snapshot()
    first = np.array([py.step(r, q) for r, q in zip(refs[400:], meas[400:], strict=True)])
    again = DMPC(params, st)
    again.restore(snap)
    second = np.array([again.step(r, q) for r, q in zip(refs[400:], meas[400:], strict=True)])
    assert first.tobytes() == second.tobytes()

    cfg = native.config(max_iter=BUDGET)
    inst = native.new(cfg)
    inst.replay(refs[:400], meas[:400])
    saved = inst.state_bytes()
    V1, S1, _ = inst.replay(refs[400:], meas[400:])
    assert (S1[:, 0] == 2).sum() > 300
    fresh = native.new(cfg)
    fresh.set_state_bytes(saved)
    V2, S2, _ = fresh.replay(refs[400:], meas[400:])
    assert V1.tobytes() == V2.tobytes() and S1.tobytes() == S2.tobytes()


# ------------------------------------------------------------------------ the plant
@pytest.fixture(scope="module")
def plant_lib(tmp_path_factory) -> ctypes.CDLL:
    out = tmp_path_factory.mktemp("worst_case_plant")
    write_plant_header(out, load_parameters())
    return _load(compile_shared([*SOURCES, BENCH], out, include=[C_DIR, out], flags=["-pedantic"]))


def _mirror(seed: int) -> np.random.Generator:
    """numpy's stream after the reset's ring fill and its first sample (NOISE_BLOCK + 1 rows)."""
    g = np.random.default_rng(seed)
    g.standard_normal((NOISE_BLOCK + 1) * 6)
    return g


def test_plant_draws_six_normals_every_step(plant_lib):
    """Over 3 NOISE_BLOCKs of steps (Python and C): after each, the generator is numpy's
    advanced by exactly six normals, and exactly one row of the ring changed."""
    seed, volts = 4, [50.0] * 6
    py, nat = StagePlant(load_parameters(), seed=seed), NativePlant(plant_lib, seed=seed)
    g = _mirror(seed)
    before_py, before_c = py.snapshot()["noise_block"], nat.fields()["noise_block"].reshape(NOISE_BLOCK, 6).copy()
    for k in range(3 * NOISE_BLOCK):
        py.step(volts, 1e-4)
        nat.step(volts, 1e-4)
        g.standard_normal(6)
        words = _pcg64_words(g.bit_generator.state)
        snap, f = py.snapshot(), nat.fields()
        assert snap["rng"].tolist() == words.tolist() and f["rng"].tolist() == words[:4].tolist(), k
        ring_c = f["noise_block"].reshape(NOISE_BLOCK, 6)
        for before, after in ((before_py, snap["noise_block"]), (before_c, ring_c)):
            changed = np.flatnonzero((before != after).any(axis=1))
            assert changed.tolist() == [(k + 1) % NOISE_BLOCK], k
        before_py, before_c = snap["noise_block"], ring_c.copy()
        assert snap["noise_index"] == int(f["noise_index"][0]) == (k + 2) % NOISE_BLOCK


def test_plant_noise_ring_gives_numpys_stream_in_order():
    """The ring's samples are numpy's draws in order across refills (the reset took row 0)."""
    seed = 11
    plant = StagePlant(load_parameters(), seed=seed)
    expected = np.random.default_rng(seed).standard_normal((3 * NOISE_BLOCK + 1, 6))
    assert plant._noise
    seen = [plant._next_noise() for _ in range(3 * NOISE_BLOCK)]
    assert np.array_equal(np.array(seen), expected[1:])


# ------------------------------------------------------------------------ OSQP's staged C
def test_staged_osqp_has_no_pragma_compiles_clean_and_the_template_is_const(params, tmp_path):
    """The copies in a source FMU: no pragma, each compiles alone with -Wall -Wextra -Werror
    -pedantic, every global of the workspace is const (also in its header)."""
    gen = write_dmpc_sources(tmp_path / "gen", params, DMPCSettings.from_parameters(params, preview_samples=L_MAX))
    src = tmp_path / "sources"
    src.mkdir()
    names = stage_osqp(gen, src, "DMPC_")
    assert len(names) == 14
    for name in names:
        text = (src / name).read_text(encoding="utf-8")
        assert "#pragma" not in text, name
        cmd = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c", name, "-o", "/dev/null"]
        proc = subprocess.run(cmd, cwd=src, capture_output=True, text=True, check=False)
        assert proc.returncode == 0, f"{name}: {proc.stderr[-2000:]}"
    ws = (src / gen.workspace.name).read_text(encoding="utf-8")
    defined = {n for _, n, _ in workspace_globals(gen.workspace.read_text(encoding="utf-8"))}
    const = set(re.findall(r"^const \w+\s+(\w+)", ws, re.M))
    assert defined and const == defined
    assert "extern const OSQPSolver" in (src / gen.workspace.with_suffix(".h").name).read_text(encoding="utf-8")


def test_a_warning_fix_that_finds_no_text_stops_the_build():
    with pytest.raises(RuntimeError, match="OSQP's generated kkt.c: expected 1 match"):
        fix_warnings("kkt.c", "/* another OSQP */\n")


# ------------------------------------------------------------------------ the FMUs
def _run_dmpc_fmu(fmu: Path, where: Path, refs: np.ndarray, meas: np.ndarray, budget: int):
    """The DMPC FMU with qp_max_iter = budget over the inputs: V (n × 6), status (n × 2)."""
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(fmu), unzipdir=str(where)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="budget",
    )
    s.instantiate()
    try:
        s.setupExperiment(startTime=0.0)
        s.setInteger([vr["qp_max_iter"]], [budget])
        s.enterInitializationMode()
        s.exitInitializationMode()
        ins = [vr[f"{a}_{w}"] for w in ("ref", "meas") for a in ("x", "y", "alpha", "theta_x", "theta_y", "z")]
        volts, ints = [vr[f"V_{i}"] for i in range(1, 7)], [vr["solver_status"], vr["qp_iterations"]]
        V, S = [], []
        for k, (r, q) in enumerate(zip(refs, meas, strict=True)):
            s.setReal(ins, [*r, *q])
            s.doStep(k * 1e-4, 1e-4)
            V.append(s.getReal(volts))
            S.append(s.getInteger(ints))
        s.terminate()
    finally:
        s.freeInstance()
    return np.array(V), np.array(S)


def test_fmus_budget_parameter_python_and_native_alike(fmu_dir, native_fmu_dir, tmp_path):
    """qp_max_iter = 5 in the Python and the native DMPC FMU: status 2 with 5 iterations on
    the same steps, V within 1e-9 V, and the library DMPC's commands."""
    p = load_parameters()
    refs, meas = far_inputs(300)
    Vp, Sp = _run_dmpc_fmu(fmu_dir / "DMPC.fmu", tmp_path / "py", refs, meas, BUDGET)
    Vn, Sn = _run_dmpc_fmu(native_fmu_dir / "DMPC.fmu", tmp_path / "native", refs, meas, BUDGET)
    np.testing.assert_array_equal(Sp, Sn)
    assert (Sn[:, 0] == 2).sum() > 250 and (Sn[Sn[:, 0] == 2, 1] == BUDGET).all()
    assert float(np.abs(Vp - Vn).max()) <= FAST_TOL
    lib = DMPC(p, budget_settings(p))
    assert np.array_equal(Vp, np.array([lib.step(r, q) for r, q in zip(refs, meas, strict=True)]))
