"""What the DMPC and PID interfaces share (docs/model.md §5; docs/interfaces.md §1, §2).

Both are designed for ``sample_time`` (the communication step must equal it), both read
the task-space reference and the measured pose and write the six voltages, so the PID is
a drop-in for the DMPC.
"""

from __future__ import annotations

from pathlib import Path

from ...plant_model.conventions import VOLTAGES
from .spec import Context, Group, Variable, indexed, pose

CONTROLLER_C = Path(__file__).resolve().parents[2] / "controller" / "c"
PLANT_C = Path(__file__).resolve().parents[2] / "plant_model" / "c"


def sample_time(ctx: Context) -> float:
    """The parameter file's sample time (``[dmpc] sample_time``)."""
    from ...controller.defaults import DMPCDefaults

    return DMPCDefaults.of(ctx.params).sample_time


def v_bias(ctx: Context) -> float:
    return ctx.params.actuator.V_bias


DESIGN = (
    Variable(
        "sample_time",
        "Real",
        "parameter",
        sample_time,
        "the controller's design sample time; the communication step must equal it",
        unit="s",
        minimum=1e-7,
    ),
    Variable(
        "loop_delay_samples",
        "Integer",
        "parameter",
        0,
        "extra loop delay put into the design (0: Gauss-Seidel timing)",
        minimum=0,
        maximum=10,
    ),
    Variable(
        "parameter_overrides",
        "String",
        "parameter",
        "",
        "inline TOML overriding parameter-file entries of the design model (default: nominal)",
    ),
)

SIGNALS: tuple[Group, ...] = (
    pose("_ref", "input", "task-space reference", "pose_ref", "reference pose"),
    pose("_meas", "input", "measured pose", "pose_meas", "measured pose"),
    indexed(
        VOLTAGES,
        lambda i, n: Variable(n, "Real", "output", v_bias, f"voltage command, PEA {i}", unit="V"),
        "V",
        "commanded voltages of the six PEAs",
    ),
)
