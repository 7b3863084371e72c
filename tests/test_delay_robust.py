"""The shipped controllers stay robust to one more sample of loop delay (docs/tracking.md §4).

Jacobi coupling applies u(k) one macro step later than Gauss-Seidel (docs/interfaces.md
§1): the loop a HIL rig adds. Every experiment E1–E10 is run on the native FMUs both ways
with the shipped defaults (DMPC, preview 10) and each experiment's own score is compared:

- E1: the 2 % settling time of every stepped axis;
- E2 (open loop, no controller): the strokes, which no coupling can change;
- E3: the jitter (standard deviation) of every held level of the staircase;
- E4–E10: the max error after the first period, measured and true pose.

Every figure is finite (the loop stays bounded) and the Jacobi one is at most twice the
Gauss-Seidel one.
"""

from __future__ import annotations

import math

import pytest

from tests.loops import cli_run

COUPLINGS = ("gauss-seidel", "jacobi")


def _scores(m: dict) -> dict[str, float]:
    """The experiment's own figures of merit, by name."""
    if m.get("settling_time_s"):
        return {f"settle {a}": v for a, v in m["settling_time_s"].items()}
    if m.get("steps_distinguishable"):
        return {
            f"jitter {a} level {i}": s for a, d in m["steps_distinguishable"].items() for i, s in enumerate(d["stds"])
        }
    out = {}
    for a, e in m["axes"].items():
        if e.get("max_error_pct") is not None:
            out[f"{a} measured"] = e["max_error"]
            out[f"{a} true"] = e["max_error_true"]
    return out


@pytest.mark.parametrize("number", range(1, 11), ids=lambda n: f"e{n}")
def test_one_more_sample_of_delay_at_most_doubles_the_error(number, fmu_dir, tmp_path):
    gs, jac = (_scores(cli_run(f"e{number}", tmp_path / c, fmu_dir, "--coupling", c)) for c in COUPLINGS)
    assert gs and gs.keys() == jac.keys()
    for name, value in gs.items():
        assert math.isfinite(value) and math.isfinite(jac[name]), name
        assert jac[name] <= 2.0 * value, f"E{number} {name}: Jacobi {jac[name]:.4g} vs Gauss-Seidel {value:.4g}"
    if number == 2:  # open loop: the plant alone, nothing to delay
        assert jac == gs
