"""The PID FMU's interface (docs/model.md §5, PID baseline; docs/interfaces.md §1, §5).

The integral gains' start values are the tuning rule's for the FMU's parameter file: the
build ships the margins search's result (``pid_margins_gains.json``, :mod:`..pid_gains`)
beside the parameter file; without it (or for another file) they are computed.
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

from ...plant_model.parameters import file_sha256
from .controller_signals import CONTROLLER_C, DESIGN, SIGNALS
from .spec import Context, Interface, Variable, indexed

PID_GAINS_FILE = "pid_margins_gains.json"  # written by fmus/pid_gains.py
GAINS = tuple(f"k_i_{i}" for i in range(1, 7))


def _shipped_gains(resources: Path, parameter_file: Path) -> tuple[float, ...] | None:
    """The margins-rule gains the build computed for the nominal loop, if they fit this parameter file."""
    path = resources / PID_GAINS_FILE
    if not path.is_file():
        return None
    data = json.loads(path.read_text(encoding="utf-8"))
    if data.get("parameter_file_sha256") != file_sha256(parameter_file):
        return None
    return tuple(float(k) for k in data["k_i"])


@cache
def _rule_gains(resources: Path, parameter_file: Path, sha256: str) -> tuple[float, ...]:
    shipped = _shipped_gains(resources, parameter_file)
    if shipped is not None:
        return shipped
    from ...controller.pid import PID
    from ...controller.settings import PIDSettings
    from ...plant_model.parameters import load_parameters

    nominal = load_parameters(parameter_file)
    return tuple(float(k) for k in PID(nominal, PIDSettings.from_parameters(nominal)).k_i)


def rule_gains(ctx: Context) -> tuple[float, ...]:
    """The margins rule's six integral gains for the nominal loop of ``ctx``'s parameter file."""
    return _rule_gains(ctx.resources, ctx.parameter_file, file_sha256(ctx.parameter_file))


def _gain(i: int, name: str) -> Variable:
    return Variable(
        name,
        "Real",
        "parameter",
        lambda ctx: rule_gains(ctx)[i - 1],
        f"integral gain of leg {i}, V per (m s); defaults from the tuning rule",
        unit="V/(m.s)",
        minimum=0.0,
    )


INTERFACE = Interface(
    name="PID",
    description="Six leg-space integral loops, margins (default) or paper tuning",
    members=(
        *DESIGN,
        Variable(
            "tuning",
            "Integer",
            "parameter",
            1,
            "tuning rule: 1 = margins (highest gains with >= 45 deg, >= 6 dB), 2 = paper (25 Hz)",
            minimum=1,
            maximum=2,
        ),
        indexed(GAINS, _gain),
        *SIGNALS,
    ),
    variable_step=False,
    adapter=("controllers", "PID"),
    model_file="s6d_pid_fmu.c",
    algorithms=(CONTROLLER_C / "s6d_pid.c",),
)
