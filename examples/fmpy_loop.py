"""Drive the native DMPC and StagePlant FMUs with fmpy alone: the README's quick start.

The loop is docs/interfaces.md §1's Gauss-Seidel step (controller, plant, trajectory),
with the connected outputs' start values copied into the inputs before the first step and
a 10-sample preview (docs/interfaces.md §2: the Trajectory leads by L samples, the DMPC
keeps the last L + 1 references). Run it from a checkout after ``make fmus``::

    .venv/bin/python examples/fmpy_loop.py build/fmus/native 0.2 out.csv
"""

import shutil
import sys
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

AXES = ["x", "y", "alpha", "theta_x", "theta_y", "z"]
STEP_S = 1e-4  # the FMUs' DefaultExperiment stepSize (docs/fmus/DMPC.md)
PREVIEW = 10


def open_fmu(path: Path, name: str, parameters: dict) -> tuple[FMU2Slave, dict]:
    """Instantiate one FMU, set its (Integer) parameters and leave it in step mode."""
    md = read_model_description(str(path))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path)),  # a temporary folder: removed after freeInstance
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName=name,
    )
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    for key, value in parameters.items():
        fmu.setInteger([refs[key]], [value])
    fmu.exitInitializationMode()
    return fmu, refs


def main(fmu_dir: Path, stop_s: float, out_csv: Path) -> None:
    traj, tr = open_fmu(fmu_dir / "Trajectory.fmu", "trajectory", {"scenario": 5, "lead_samples": PREVIEW})
    dmpc, dr = open_fmu(fmu_dir / "DMPC.fmu", "controller", {"preview_samples": PREVIEW})
    plant, pr = open_fmu(fmu_dir / "StagePlant.fmu", "plant", {"seed": 0})
    volts = [f"V_{i}" for i in range(1, 7)]
    meas = [f"{a}_meas" for a in AXES]
    refs = [f"{a}_ref" for a in AXES]
    rows = []
    for k in range(round(stop_s / STEP_S)):
        t = k * STEP_S
        # inputs from the outputs at t_k (at k = 0: the outputs' start values)
        dmpc.setReal([dr[n] for n in meas], plant.getReal([pr[n] for n in meas]))
        dmpc.setReal([dr[n] for n in refs], traj.getReal([tr[n] for n in refs]))
        pose = plant.getReal([pr[a] for a in AXES])
        dmpc.doStep(t, STEP_S)  # the controller first, then the plant it drives
        plant.setReal([pr[n] for n in volts], dmpc.getReal([dr[n] for n in volts]))
        plant.doStep(t, STEP_S)
        traj.doStep(t, STEP_S)
        rows.append([t, *pose])
    for fmu in (traj, dmpc, plant):
        fmu.terminate()
        fmu.freeInstance()
        shutil.rmtree(fmu.unzipDirectory, ignore_errors=True)
    out_csv.parent.mkdir(parents=True, exist_ok=True)
    with open(out_csv, "w") as f:
        f.write("time," + ",".join(AXES) + "\n")
        f.writelines(",".join(repr(v) for v in row) + "\n" for row in rows)


if __name__ == "__main__":
    main(Path(sys.argv[1]), float(sys.argv[2]), Path(sys.argv[3]))
