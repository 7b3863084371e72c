"""The native FMUs in other hosts: our C host (linux64; win64 under wine), valgrind, libcosimpy.

Spec docs/interfaces.md §1 (the loop and its timing), §5 (the FMI functions). The native
closed loop Trajectory → DMPC (preview 10) → StagePlant (every realism effect on, noise
seeded) runs in the C host tests/c_host/fmi_host.c (tests/native_host.py writes its
plans: Gauss-Seidel in the order controller, plant, trajectory, the start values
copied, every output recorded) and equals our master's run of the same native FMUs to
1e-12 of each column's largest magnitude (Integer and Boolean outputs exactly). No
libpython (nor any other Python library) is mapped into the host's process. Slow tier:
under valgrind no error, no byte lost or still reachable, and still no libpython; the
host cross-compiled with mingw runs the win64 DLLs under wine and matches the linux64
run to 1e-12. libcosimpy (libcosim, Jacobi, start values copied) equals our master's
Jacobi run to 1e-12. Each win64 DLL exports every function of the FMI 2.0 API for co-simulation
(the linux64 .so too) and imports nothing Python.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from stage6dof.fmus import binary
from stage6dof.harness.master import Master
from stage6dof.harness.scenarios import RunSpec, build_system
from stage6dof.plant_model.conventions import POSE_MEAS, POSE_REF, POSE_TRUE, VOLTAGES
from stage6dof.plant_model.parameters import load_parameters
from tests import native_host as nh

SEED = 5
PREVIEW = 10
N_STEPS = 3000  # 0.3 s of E5
TOL = 1e-12
TIGHT = {"du_max_in": 0.2, "du_max_out": 0.1}  # V per sample: the DMPC needs OSQP on many steps
MINGW_OBJDUMP = "x86_64-w64-mingw32-objdump"
MEASURED: dict[str, float] = {}


@pytest.fixture(scope="module", autouse=True)
def report():
    """Print what the module measured at its end (pytest -s shows it)."""
    yield
    for k, v in MEASURED.items():
        print(f"{k}: {v:.3g}")


# --------------------------------------------------------------------------------------
# fixtures


@pytest.fixture(scope="module")
def work(tmp_path_factory, native_fmu_dir) -> dict:
    """The compiled host, the unpacked native FMUs and the loop's plans."""
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed: the C host tests need it")
    tmp = tmp_path_factory.mktemp("native_hosts")
    fmus = nh.unpack_loop(native_fmu_dir, tmp / "fmus")
    h = load_parameters().value("sample_time")
    return {
        "tmp": tmp,
        "exe": nh.compile_host(tmp),
        "fmus": fmus,
        "columns": nh.record_columns(fmus),
        "plans": lambda n, windows=False, **ctrl: nh.write_loop_plans(
            fmus, tmp, n, h, preview=PREVIEW, seed=SEED, windows=windows, controller_reals=ctrl
        ),
    }


def master_rows(
    fmu_dir: Path, n_steps: int, coupling: str = "gauss-seidel", **controller: float
) -> tuple[list[str], np.ndarray]:
    """Our master on the native FMUs: E5, preview 10, every output recorded (``controller``: DMPC parameters)."""
    h = load_parameters().value("sample_time")
    spec = RunSpec(
        "e5", "dmpc", preview=PREVIEW, duration_s=n_steps * h, seed=SEED, coupling=coupling, fmu_kind="native"
    )
    system = build_system(spec, fmu_dir=fmu_dir)
    if controller:
        system = system.with_parameters("controller", **controller)
    result = Master(system).run()
    assert result.status == "ok", result.error
    return result.columns, result.rows()


@pytest.fixture(scope="module")
def master(fmu_dir) -> tuple[list[str], np.ndarray]:
    return master_rows(fmu_dir, N_STEPS)


def assert_rows_equal(columns: list[str], rows: np.ndarray, ref_cols: list[str], ref: np.ndarray, what: str) -> float:
    """Every column of ``rows`` against the same-named column of ``ref``; the largest relative difference."""
    assert rows.shape[0] == ref.shape[0], (rows.shape, ref.shape)
    assert sorted(columns) == sorted(ref_cols), set(columns) ^ set(ref_cols)
    worst = 0.0
    for j, col in enumerate(columns):
        a, b = rows[:, j], ref[:, ref_cols.index(col)]
        scale = float(np.max(np.abs(b))) or 1.0
        d = float(np.max(np.abs(a - b))) / scale
        worst = max(worst, d)
        assert d <= TOL, f"{what}: {col} differs by {d:.3g} of its scale"
    return worst


def run_loop(work: dict, n: int, *flags: str, prefix: tuple[str, ...] = (), controller=None, **kw) -> tuple:
    record = work["tmp"] / f"record_{n}_{len(prefix)}.f64"
    plans = work["plans"](n, **(controller or {}))
    proc = nh.run_host(work["exe"], plans, "-q", *flags, record=record, prefix=prefix, **kw)
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert not re.search(r"^\[(ERROR|FATAL)\]", proc.stderr, re.M), proc.stderr[-4000:]
    return nh.read_record(record, work["columns"]), proc


# --------------------------------------------------------------------------------------
# the C host, linux64


def test_c_host_native_loop_equals_master(work, master):
    rows, _ = run_loop(work, N_STEPS)
    cols = work["columns"]
    assert rows.shape == (N_STEPS + 1, len(cols))
    worst = assert_rows_equal(cols, rows, *master, "C host vs master")
    MEASURED["C host vs master, largest relative difference"] = worst
    x, v = cols.index("plant.x"), cols.index("controller.V_1")
    assert np.ptp(rows[:, x]) > 1e-7 and np.ptp(rows[:, v]) > 0.1  # the loop really moved


def mapped_files(stderr: str) -> list[str]:
    return [line[4:] for line in stderr.splitlines() if line.startswith("MAP ")]


def assert_no_python(maps: list[str]) -> None:
    names = {Path(m).name for m in maps}
    for model in ("DMPC.so", "StagePlant.so", "Trajectory.so"):
        assert model in names, f"{model} not among the mapped files: the list is not the process's"
    python = [m for m in maps if re.search(r"python", Path(m).name, re.I)]
    assert python == [], f"Python in the native loop's process: {python}"


def test_c_host_native_loop_maps_no_libpython(work):
    _rows, proc = run_loop(work, 10, "-m")
    maps = mapped_files(proc.stderr)
    assert_no_python(maps)
    MEASURED["files mapped into the C host"] = len(maps)


def test_native_binaries_need_no_python(native_fmu_dir, work):
    """What the dynamic linker would load: the .so files' NEEDED entries — libm, libc and the
    dynamic linker itself (``__tls_get_addr``: the allocator's thread-local selection,
    docs/realtime.md §3), nothing else."""
    for u in work["fmus"].values():
        so = u.folder / "binaries" / "linux64" / f"{u.model_id}.so"
        out = subprocess.run(["objdump", "-p", str(so)], capture_output=True, text=True, check=True).stdout
        needed = re.findall(r"^\s*NEEDED\s+(\S+)", out, re.M)
        assert needed and all(re.match(r"(lib(m|c)|ld-linux[-\w.]*)\.so", n) for n in needed), (so.name, needed)


LEAK_KINDS = ("definitely lost", "indirectly lost", "possibly lost", "still reachable")


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind is not installed")
def test_c_host_native_loop_under_valgrind(work, fmu_dir):
    """Tightened Δu bounds: OSQP on most of the 300 steps, so the solver runs under memcheck too."""
    n = 300
    log = work["tmp"] / "valgrind.log"
    vg = (
        "valgrind",
        f"--log-file={log}",
        "--leak-check=full",
        "--show-leak-kinds=all",
        "--errors-for-leak-kinds=all",
        "--track-origins=yes",
        f"--suppressions={nh.ROOT / 'tests' / 'c_host' / 'glibc_tls.supp'}",  # glibc's TLS bookkeeping only
    )
    rows, proc = run_loop(work, n, "-m", prefix=vg, controller=TIGHT, timeout=1800)
    text = log.read_text()
    assert re.search(r"ERROR SUMMARY: 0 errors from 0 contexts", text), text[-5000:]
    leaks = re.search(r"LEAK SUMMARY:(.*?)suppressed: \d[\d,]* bytes in (\d+) blocks", text, flags=re.S)
    freed = "All heap blocks were freed -- no leaks are possible" in text
    clean = leaks is not None and all(f"{kind}: 0 bytes in 0 blocks" in leaks.group(1) for kind in LEAK_KINDS)
    assert freed or clean, text[-5000:]  # every block ours freed; only glibc's TLS entries suppressed
    assert_no_python(mapped_files(proc.stderr))
    cols, ref = master_rows(fmu_dir, n, **TIGHT)
    assert_rows_equal(work["columns"], rows, cols, ref, "C host under valgrind vs master")
    osqp = int(np.count_nonzero(rows[:, work["columns"].index("controller.solver_status")] > 0))
    MEASURED["OSQP steps under valgrind"] = osqp
    assert osqp > 50


# --------------------------------------------------------------------------------------
# win64: the DLLs' exports; the host cross-compiled, under wine


def fmi2_functions() -> list[str]:
    """Every function of the FMI 2.0 API a co-simulation FMU implements (FMI 2.0 §2.1, §4.2):
    the common and the co-simulation functions of fmi2Functions.h (its fmi2FullName
    defines), not the model-exchange ones."""
    text = (binary.fmi_header_dir() / "fmi2Functions.h").read_text()
    head = text[: text.index("Functions for FMI2 for Co-Simulation", text.index("fmi2FullName(fmi2GetTypesPlatform)"))]
    me = head[head.index("Functions for FMI2 for Model Exchange") :]
    cs = text[text.index("Functions for FMI2 for Co-Simulation") :]
    define = r"#define\s+(fmi2\w+)\s+fmi2FullName\("
    names = [n for n in re.findall(define, head) if n not in re.findall(define, me)] + re.findall(define, cs)
    assert len(names) == 34, names  # 25 common + 9 co-simulation
    return names


def test_win64_dlls_export_every_fmi2_function(work):
    objdump = shutil.which(MINGW_OBJDUMP) or shutil.which("objdump")
    if objdump is None:
        pytest.skip(f"neither {MINGW_OBJDUMP} (mingw-w64) nor objdump (binutils) is installed")
    api = fmi2_functions()
    for u in work["fmus"].values():
        dll = u.folder / "binaries" / "win64" / f"{u.model_id}.dll"
        if not dll.exists():
            pytest.skip(f"{dll.name}: the native FMUs were built without mingw-w64 (no win64 binaries)")
        out = subprocess.run([objdump, "-p", str(dll)], capture_output=True, text=True, check=True).stdout
        table = out[out.index("[Ordinal/Name Pointer] Table") :]
        exported = set(re.findall(r"^\s*\[\s*\d+\]\s+(\w+)", table, re.M))
        missing = sorted(set(api) - exported)
        assert missing == [], f"{dll.name} does not export {missing}"
        assert exported == set(api), f"{dll.name} exports more: {sorted(exported - set(api))}"
        imported = re.findall(r"DLL Name:\s*(\S+)", out)
        assert imported and not any("python" in d.lower() for d in imported), (dll.name, imported)
        so = u.folder / "binaries" / "linux64" / f"{u.model_id}.so"
        nm = subprocess.run(["nm", "-D", "--defined-only", str(so)], capture_output=True, text=True, check=True)
        assert set(re.findall(r"\bT (fmi2\w+)", nm.stdout)) == set(api), so.name


def _wine_env(prefix: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(WINEPREFIX=str(prefix), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    return env


@pytest.mark.slow
def test_win64_host_under_wine_matches_linux64(work):
    missing = [t for t in (nh.MINGW, "wine") if shutil.which(t) is None]
    if missing:
        pytest.skip(f"not installed: {', '.join(missing)} (make native-tools wine-tools)")
    if not (work["fmus"]["controller"].folder / "binaries" / "win64").is_dir():
        pytest.skip("the native FMUs were built without mingw-w64 (no win64 binaries)")
    exe = nh.compile_host(work["tmp"], nh.MINGW)
    n = 1000
    linux, _ = run_loop(work, n)
    record = work["tmp"] / "record_wine.f64"
    plans = work["plans"](n, windows=True)
    env = _wine_env(work["tmp"] / "wineprefix")
    proc = nh.run_host(exe, plans, "-q", record=record, prefix=("wine",), windows=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    rows = nh.read_record(record, work["columns"])
    cols = work["columns"]
    worst = assert_rows_equal(cols, rows, cols, linux, "win64 under wine vs linux64")
    MEASURED["win64 (wine) vs linux64, largest relative difference"] = worst


# --------------------------------------------------------------------------------------
# libcosimpy


def test_libcosim_native_loop_equals_master_jacobi(fmu_dir, native_fmu_dir):
    libcosim = pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    assert libcosim
    log_output_level(CosimLogLevel.ERROR)
    n = 1200
    ex = CosimExecution.from_step_size(100_000)
    idx, vr = {}, {}
    for name, fmu in nh.LOOP:
        path = native_fmu_dir / f"{fmu}.fmu"
        idx[name] = ex.add_local_slave(CosimLocalSlave(fmu_path=str(path), instance_name=name))
        vr[name] = {v.name: v.valueReference for v in read_model_description(str(path)).modelVariables}
    ex.integer_initial_value(idx["plant"], vr["plant"]["seed"], SEED)
    ex.integer_initial_value(idx["trajectory"], vr["trajectory"]["scenario"], 5)
    ex.integer_initial_value(idx["trajectory"], vr["trajectory"]["lead_samples"], PREVIEW)
    ex.integer_initial_value(idx["controller"], vr["controller"]["preview_samples"], PREVIEW)
    links = [("trajectory", r, "controller", r) for r in POSE_REF] + [("plant", m, "controller", m) for m in POSE_MEAS]
    links += [("controller", v, "plant", v) for v in VOLTAGES]
    for s, sv, t, tv in links:
        assert ex.connect_real_variables(idx[s], vr[s][sv], idx[t], vr[t][tv]) == 0
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    names = [f"plant.{a}" for a in (*POSE_TRUE, *POSE_MEAS)] + [f"controller.{v}" for v in VOLTAGES]
    rows = []
    for _ in range(n):
        assert ex.step()
        rows.append(
            obs.last_real_values(idx["plant"], [vr["plant"][a] for a in (*POSE_TRUE, *POSE_MEAS)])
            + obs.last_real_values(idx["controller"], [vr["controller"][v] for v in VOLTAGES])
        )
    cols, ref = master_rows(fmu_dir, n, coupling="jacobi")
    # libcosim's row k holds the values after step k, at t_k+1: our row k+1
    ours = ref[1:, [cols.index(c) for c in names]]
    worst = assert_rows_equal(names, np.array(rows), names, ours, "libcosim vs master (Jacobi)")
    MEASURED["libcosim vs master Jacobi, largest relative difference"] = worst
    assert np.ptp(np.array(rows)[:, 0]) > 1e-7
