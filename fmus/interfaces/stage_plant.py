"""The StagePlant FMU's interface (docs/model.md §2-§4; docs/interfaces.md §5).

Inputs ``V_1 … V_6`` (commanded PEA voltages); outputs the measured pose ``x_meas …
z_meas``, the true pose ``x … z`` and the leg elongations ``delta_1 … delta_6``;
parameters ``seed``, one switch per realism effect and ``parameter_overrides``. Any
positive communication step (docs/interfaces.md §1).
"""

from __future__ import annotations

from pathlib import Path

from ...plant_model.conventions import DELTAS, VOLTAGES
from .spec import Context, Group, Interface, Variable, indexed, pose

SWITCHES = ("hysteresis", "creep", "amplifier", "noise", "quantisation", "misalignment")
PLANT_C = Path(__file__).resolve().parents[2] / "plant_model" / "c"


def _switch(name: str) -> Variable:
    def start(ctx: Context) -> bool:
        return bool(getattr(ctx.params.realism, name))

    return Variable(name, "Boolean", "parameter", start, f"realism switch: {name}")


def _v_bias(ctx: Context) -> float:
    return ctx.params.actuator.V_bias


INTERFACE = Interface(
    name="StagePlant",
    description="6-DOF piezo stage: flexure dynamics, PEA hysteresis/creep, amplifiers, pose sensors",
    members=(
        Variable("seed", "Integer", "parameter", 0, "sensor-noise seed of this run", minimum=0),
        Group(tuple(_switch(name) for name in SWITCHES)),
        Variable("parameter_overrides", "String", "parameter", "", "inline TOML overriding parameter-file entries"),
        indexed(
            VOLTAGES,
            lambda i, n: Variable(n, "Real", "input", _v_bias, f"commanded voltage, PEA {i}", unit="V"),
            "V",
            "commanded voltages of the six PEAs",
        ),
        pose("_meas", "output", "measured pose", "pose_meas", "measured pose"),
        pose("", "output", "true pose", "pose", "true pose"),
        indexed(
            DELTAS,
            lambda i, n: Variable(n, "Real", "output", 0.0, f"elongation of leg {i}", unit="m"),
            "delta",
            "elongations of the six legs",
        ),
    ),
    variable_step=True,
    adapter=("stage_plant", "StagePlant"),
    model_file="s6d_stageplant.c",
    algorithms=tuple(PLANT_C / f for f in ("s6d_plant.c", "s6d_plant_params.c", "s6d_linalg.c", "s6d_rng.c")),
)
