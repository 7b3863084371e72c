"""Closed-loop tracking with every realism effect on (docs/model.md §5, §6).

The DMPC is fed by its observer from the measured pose (never the true state). On E4
(Y sine) and E5 (XY circle) the DMPC with preview is below the margins-tuned PI on
every moving axis and below 1 % of range (measured pose); the paper-tuned PID lands
near the paper's PID (E4 within 1.5-3 %). The table of all four controllers is printed.
"""

from __future__ import annotations

import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.harness.metrics import score
from stage6dof.plant_model.conventions import POSE_AXES
from stage6dof.plant_model.parameters import load_parameters
from tests.loops import direct_run

CONTROLLERS = {  # name: (controller, preview, PID tuning)
    "pid-paper": ("pid", 0, "paper"),
    "pi-margins": ("pid", 0, "margins"),
    "dmpc-paper": ("dmpc", 0, "margins"),
    "dmpc-preview": ("dmpc", 10, "margins"),
}


@pytest.fixture(scope="module")
def table() -> dict[tuple[str, str], dict]:
    p = load_parameters()
    out = {}
    for exp in ("e4", "e5"):
        ref = scenario_reference(exp, p)
        for name, (ctrl, preview, tuning) in CONTROLLERS.items():
            res = direct_run(exp, ctrl, ref.duration_s, preview=preview, tuning=tuning, seed=0)
            out[(exp, name)] = score(ref, res)["axes"]
    print("\nmax error, % of range (measured / true pose), seed 0")
    for (exp, name), axes in out.items():
        cells = [
            f"{a} {e['max_error_pct']:.3f} / {e['max_error_true_pct']:.3f}"
            for a, e in axes.items()
            if e["max_error_pct"] is not None
        ]
        print(f"  {exp} {name:13s} " + "   ".join(cells))
    return out


@pytest.mark.parametrize("exp", ["e4", "e5"])
def test_dmpc_with_preview_beats_fair_pi_and_stays_below_one_percent(table, exp):
    moving = [POSE_AXES[j] for j in scenario_reference(exp).moving_axes]
    for a in moving:
        dmpc = table[(exp, "dmpc-preview")][a]["max_error_pct"]
        pi = table[(exp, "pi-margins")][a]["max_error_pct"]
        assert dmpc < pi, (exp, a, dmpc, pi)
        assert dmpc < 1.0, (exp, a, dmpc)


def test_paper_pid_lands_near_the_papers_pid(table):
    e4 = table[("e4", "pid-paper")]["y"]
    assert 1.5 <= e4["max_error_pct"] <= 3.0
    assert 1.5 <= e4["max_error_true_pct"] <= 3.0
    assert table[("e5", "pid-paper")]["x"]["max_error_pct"] > 2 * table[("e5", "dmpc-paper")]["x"]["max_error_pct"]


def test_every_controller_scores_every_moving_axis(table):
    for (exp, _name), axes in table.items():
        for j in scenario_reference(exp).moving_axes:
            assert axes[POSE_AXES[j]]["max_error_pct"] is not None
            assert axes[POSE_AXES[j]]["rms_error"] < axes[POSE_AXES[j]]["max_error"]
