"""Our FMUs in a non-Python host: DMPC → StagePlant in the C host tests/c_host/fmi_host.c (docs/interfaces.md §1, §5).

The C host (compiled here with gcc) loads build/fmus/DMPC.fmu and StagePlant.fmu into one
process and steps them in lockstep, DMPC first: the DMPC reads r(t_k) from its step lines
and the measured pose through ``link`` from the plant's previous step (at k = 0 from the
step line, which holds the plant's t_0 measurement); the plant reads the DMPC's V of the
same step. That is Gauss-Seidel in the order controller, plant — the direct loop
(controller.closed_loop.simulate, preview 0) and our master on fmpy, to 1e-12, every
realism effect on, the sensor noise seeded. The host exits 0 after terminate, free and
dlclose (also with PYTHONMALLOC=debug, and valgrind-clean in our code: slow); a NaN
input is fmi2Error with a log line naming the input, and exit code 1, never a signal.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.fmus import binary
from stage6dof.plant_model.conventions import POSE_AXES
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant
from tests.loops import direct_run, master_run, rel_err, split_rows
from tests.test_c_layer import _frames_in

ROOT = Path(__file__).resolve().parents[1]
HOST_SRC = ROOT / "tests" / "c_host" / "fmi_host.c"
SEED = 7
N_STEPS = 300
SWITCHES = ("hysteresis", "creep", "amplifier", "noise", "quantisation", "misalignment")
MEAS = [f"{a}_meas" for a in POSE_AXES]
REF = [f"{a}_ref" for a in POSE_AXES]
VOLTS = [f"V_{i}" for i in range(1, 7)]
PLANT_OUT = MEAS + list(POSE_AXES)


# --------------------------------------------------------------------------------------
# fixtures and helpers


@pytest.fixture(scope="module")
def host(tmp_path_factory, fmu_dir) -> dict:
    """The compiled C host and the two unpacked FMUs with their value references."""
    tmp = tmp_path_factory.mktemp("c_host_loop")
    exe = tmp / "fmi_host"
    proc = subprocess.run(
        ["gcc", "-O2", "-Wall", "-Wextra", "-Werror", *binary.include_flags(), str(HOST_SRC), "-o", str(exe), "-ldl"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    out: dict = {"tmp": tmp, "exe": exe}
    for name in ("DMPC", "StagePlant"):
        unpacked = tmp / name
        with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
            z.extractall(unpacked)
        md = read_model_description(str(fmu_dir / f"{name}.fmu"))
        out[name] = (unpacked, {v.name: v.valueReference for v in md.modelVariables})
    return out


def host_environ(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(binary.host_env())
    env.update(extra)
    return env


def _num(x: float) -> str:
    return repr(float(x))  # 17 significant digits: strtod gives back the same double


def write_loop_plans(host: dict, n: int, seed: int = SEED) -> tuple[Path, Path]:
    """Plan 0 = DMPC (preview 0), plan 1 = StagePlant with every realism effect on."""
    p = load_parameters()
    h = p.value("sample_time")
    dmpc_dir, dvr = host["DMPC"]
    plant_dir, pvr = host["StagePlant"]
    ref = scenario_reference("e5", p).sample(np.arange(n, dtype=np.int64) * h)
    meas0 = StagePlant(p, seed=seed).pose_measured  # what the plant measures at t_0
    dmpc = [
        f"fmu {dmpc_dir} DMPC",
        "instance controller",
        f"time 0 {_num(h)}",
        f"real {dvr['sample_time']} {_num(h)}",
        f"integer {dvr['preview_samples']} 0",
        "inputs " + " ".join(str(dvr[v]) for v in REF + MEAS),
        "outputs " + " ".join(str(dvr[v]) for v in VOLTS),
    ]
    dmpc += [f"link {6 + j} 1 {j}" for j in range(6)]  # x_meas… ← plant's x_meas… (previous step)
    dmpc.append("steps")
    dmpc += [" ".join(_num(x) for x in (*ref[k], *meas0)) for k in range(n)]
    plant = [
        f"fmu {plant_dir} StagePlant",
        "instance plant",
        f"time 0 {_num(h)}",
        f"nsteps {n}",
        f"integer {pvr['seed']} {seed}",
        *(f"boolean {pvr[s]} 1" for s in SWITCHES),
        "inputs " + " ".join(str(pvr[v]) for v in VOLTS),
        "outputs " + " ".join(str(pvr[v]) for v in PLANT_OUT),
    ]
    plant += [f"link {j} 0 {j}" for j in range(6)]  # V_i ← the DMPC's V_i of the same step
    plant += ["steps", " ".join(_num(p.actuator.V_bias) for _ in range(6))]
    a, b = host["tmp"] / f"dmpc_{n}.plan", host["tmp"] / f"plant_{n}.plan"
    a.write_text("\n".join(dmpc) + "\n")
    b.write_text("\n".join(plant) + "\n")
    return a, b


def parse_host(stdout: str) -> dict[int, np.ndarray]:
    rows: dict[int, list[list[float]]] = {}
    ks: dict[int, list[int]] = {}
    for line in stdout.splitlines():
        plan, k, *vals = line.split()
        rows.setdefault(int(plan), []).append([float(v) for v in vals])
        ks.setdefault(int(plan), []).append(int(k))
    for plan, kk in ks.items():
        assert kk == list(range(len(kk))), f"plan {plan}: steps out of order"
    return {plan: np.array(r) for plan, r in rows.items()}


def run_host(host: dict, plans: list[Path], *flags: str, timeout: float = 300, **env: str):
    return subprocess.run(
        [str(host["exe"]), *flags, *map(str, plans)],
        capture_output=True,
        text=True,
        env=host_environ(**env),
        check=False,
        timeout=timeout,
    )


# --------------------------------------------------------------------------------------
# tests


@pytest.fixture(scope="module")
def references(fmu_dir) -> dict[str, dict[str, np.ndarray]]:
    """The same 300 steps in the direct loop and in our master on fmpy."""
    duration = N_STEPS * load_parameters().value("sample_time")
    direct = direct_run("e5", "dmpc", duration, preview=0, seed=SEED)
    assert direct.t.size == N_STEPS
    cosim = split_rows(master_run(fmu_dir, "e5", "dmpc", duration, preview=0, seed=SEED))
    assert cosim["t"].size == N_STEPS + 1
    return {
        "direct": {"volts": direct.volts, "meas": direct.pose_measured, "true": direct.pose_true},
        "master": {"volts": cosim["volts"], "meas": cosim["pose_measured"], "true": cosim["pose_true"]},
    }


@pytest.mark.parametrize("pymalloc", ["default", "debug"])
def test_c_host_loop_equals_direct_loop_and_master(host, references, pymalloc):
    plans = write_loop_plans(host, N_STEPS)
    env = {"PYTHONMALLOC": "debug"} if pymalloc == "debug" else {}
    proc = run_host(host, list(plans), **env)
    assert proc.returncode == 0, proc.stderr[-4000:]
    rows = parse_host(proc.stdout)
    volts, plant = rows[0], rows[1]
    assert volts.shape == (N_STEPS, 6) and plant.shape == (N_STEPS, 12)
    meas, true = plant[:, :6], plant[:, 6:]  # after step k: the pose at t_k+1
    d, m = references["direct"], references["master"]
    # the DMPC's V of step k is u(k), applied over [t_k, t_k+1): direct row k, master row k+1
    assert rel_err(volts, d["volts"]) <= 1e-12
    assert rel_err(volts, m["volts"][1:]) <= 1e-12
    # the plant's outputs after step k are the pose at t_k+1
    assert rel_err(meas[:-1], d["meas"][1:]) <= 1e-12
    assert rel_err(true[:-1], d["true"][1:]) <= 1e-12
    assert rel_err(meas, m["meas"][1:]) <= 1e-12
    assert rel_err(true, m["true"][1:]) <= 1e-12
    assert np.ptp(true[:, 0]) > 1e-9 and np.ptp(volts) > 0.1  # the loop really moved
    assert not re.search(r"\[(ERROR|FATAL)\]", proc.stderr), proc.stderr[-4000:]


def test_c_host_nan_input_is_fmi2error_not_a_crash(host):
    p = load_parameters()
    plant_dir, pvr = host["StagePlant"]
    ok = " ".join(_num(p.actuator.V_bias) for _ in range(6))
    bad = " ".join(["50.0", "nan", "50.0", "50.0", "50.0", "50.0"])
    plan = host["tmp"] / "nan.plan"
    plan.write_text(
        "\n".join(
            [
                f"fmu {plant_dir} StagePlant",
                "instance plant",
                f"integer {pvr['seed']} 1",
                "inputs " + " ".join(str(pvr[v]) for v in VOLTS),
                "outputs " + " ".join(str(pvr[v]) for v in PLANT_OUT),
                "steps",
                ok,
                ok,
                ok,
                bad,
                ok,
            ]
        )
        + "\n"
    )
    proc = run_host(host, [plan], PYTHONMALLOC="debug", timeout=120)
    assert proc.returncode == 1, (proc.returncode, proc.stderr[-4000:])  # documented error code, no signal
    err_lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("[ERROR]")]
    assert any("V_2" in ln and "nan" in ln for ln in err_lines), proc.stderr[-4000:]
    assert "V_2 = nan is not a finite number" in proc.stderr
    assert "fmi_host: plant: fmi2SetReal returned ERROR" in proc.stderr
    rows = parse_host(proc.stdout)[0]
    assert rows.shape == (3, 12) and np.all(np.isfinite(rows))  # three good steps, then the stop


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_c_host_loop_under_valgrind(host):
    plans = write_loop_plans(host, 20)
    vg_log = host["tmp"] / "valgrind_loop.log"
    proc = subprocess.run(
        ["valgrind", f"--log-file={vg_log}", str(host["exe"]), "-q", *map(str, plans)],
        capture_output=True,
        text=True,
        env=host_environ(PYTHONMALLOC="malloc"),
        check=False,
        timeout=1800,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    text = vg_log.read_text()
    blocks = re.split(r"\n==\d+== \n", text)
    ours = ["DMPC.so", "StagePlant.so", "fmi_host", "pyfmi2.c", "fmi_host.c"]
    bad = [b for b in blocks if re.search(r"Invalid (read|write|free)|Mismatched free", b) and _frames_in(b, ours)]
    assert bad == [], "\n\n".join(bad)
    assert not re.search(r"Invalid (write|free)", text), text[-5000:]
