"""Delay margins of the DMPC and its ``loop_delay_samples`` (docs/model.md §5).

With extra samples of loop delay (as a HIL link or Jacobi coupling adds), r_w = 0.3
survives one and breaks with two, r_w = 1 survives two and breaks with three; putting
the delay into the design model (``loop_delay_samples``) makes each case track again.
The linear plant (realism off) keeps the numbers about the loop, not the stage.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from stage6dof.controller.catalogue import scenario_reference
from stage6dof.controller.closed_loop import simulate
from stage6dof.controller.dmpc import DMPC
from stage6dof.controller.settings import DMPCSettings
from stage6dof.harness.metrics import score
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import StagePlant

OFF = dict(hysteresis=False, creep=False, noise=False, quantisation=False, misalignment=False)


class Delayed:
    """A controller whose output reaches the plant ``d`` samples late."""

    def __init__(self, inner: DMPC, d: int) -> None:
        self.inner, self.d = inner, d
        self.initial_output = inner.initial_output

    def reset(self) -> None:
        self.inner.reset()
        self.queue = deque([self.initial_output.copy()] * self.d)

    def step(self, r: np.ndarray, y: np.ndarray) -> np.ndarray:
        self.queue.append(self.inner.step(r, y))
        return self.queue.popleft()


def x_error_pct(r_w: float, extra: int, model_delay: int) -> float:
    p = load_parameters().with_values(**OFF)
    ref = scenario_reference(5, p)
    ctrl = DMPC(p, DMPCSettings.from_parameters(p, r_w=r_w, loop_delay_samples=model_delay))
    res = simulate(StagePlant(p, seed=0), Delayed(ctrl, extra), ref, 1.3, p.value("sample_time"), seed=0)
    return score(ref, res)["axes"]["x"]["max_error_pct"]


@pytest.mark.parametrize(("r_w", "survives", "breaks"), [(0.3, 1, 2), (1.0, 2, 3)])
def test_delay_margin_and_delay_in_the_design_model(r_w, survives, breaks):
    assert x_error_pct(r_w, survives, 0) < 1.0  # tracks
    assert x_error_pct(r_w, breaks, 0) > 20.0  # limit cycle or divergence
    assert x_error_pct(r_w, breaks, breaks) < 1.0  # the delay in the design model: tracks again
