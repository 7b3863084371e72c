"""The Trajectory FMU's interface (docs/model.md §6; docs/interfaces.md §2).

Outputs ``x_ref … z_ref``: experiment ``scenario`` (0: the CSV file ``reference_csv``),
led by ``lead_samples`` for a previewing controller. Any positive communication step
while ``lead_samples`` = 0 (off the constant-step grid the reference is read at the
communication point itself), so it says canHandleVariableCommunicationStepSize in every kind.
"""

from __future__ import annotations

from ...plant_model.conventions import PREVIEW_MAX
from .controller_signals import CONTROLLER_C, sample_time
from .spec import Interface, Variable, pose

SCENARIOS = (
    ("csv", "reference from the CSV file reference_csv"),
    ("E1_steps", "1 µm steps X, Y, Z"),
    ("E2_strokes", "open-loop strokes (reference at home)"),
    ("E3_staircase", "resolution staircase"),
    ("E4_y_sine", "Y sine 1 Hz, 5 µm p-p"),
    ("E5_xy_circle", "XY circle, radius 2.5 µm, 1 Hz"),
    ("E6_axis_sines", "six single-axis sines"),
    ("E7_yz_circle", "YZ circle"),
    ("E8_eq21", "eq (21), XY"),
    ("E9_pentagon", "pentagon, XZ"),
    ("E10_helix", "helix, eq (22)"),
)

INTERFACE = Interface(
    name="Trajectory",
    description="Reference source for the 6-DOF stage: the paper's experiments or a CSV file",
    members=(
        Variable(
            "scenario",
            "Integer",
            "parameter",
            5,
            "; ".join(f"{k} = {name}" for k, (name, _d) in enumerate(SCENARIOS)),
            minimum=0,
            maximum=len(SCENARIOS) - 1,
        ),
        Variable("reference_csv", "String", "parameter", "", "CSV file: time, x, y, alpha, …, z (SI)"),
        Variable("amplitude_scale", "Real", "parameter", 1.0, "scales the reference about its centre"),
        Variable("frequency_scale", "Real", "parameter", 1.0, "speeds the reference up", minimum=1e-9),
        pose("_centre", "parameter", "offset added to the reference"),
        Variable(
            "lead_samples",
            "Integer",
            "parameter",
            0,
            "run the reference L samples ahead for a previewing controller (docs/interfaces.md §2)",
            minimum=0,
            maximum=PREVIEW_MAX,
        ),
        Variable(
            "sample_time",
            "Real",
            "parameter",
            sample_time,
            "the sample the lead counts in; the communication step must equal it when lead_samples > 0",
            unit="s",
            minimum=1e-7,
        ),
        Variable(
            "ramp_in_s",
            "Real",
            "parameter",
            0.0,
            "blend the reference in from home over this time (quintic smoothstep; 0 = off)",
            unit="s",
            minimum=0.0,
        ),
        pose("_ref", "output", "task-space reference", "pose_ref", "reference pose"),
    ),
    variable_step=True,
    adapter=("trajectory", "Trajectory"),
    model_file="s6d_trajectory_fmu.c",
    algorithms=(CONTROLLER_C / "s6d_trajectory.c", CONTROLLER_C / "s6d_csvref.c"),
)
