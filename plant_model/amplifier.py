"""Voltage amplifiers: first-order low-pass, then slew limit, then clip (docs/model.md §4, §5).

Per leg and per (sub-)step of length dt with the command ``c`` held:

1. low-pass at ``amp_cutoff_hz``, exact for the held command:
   ``l ← c + (l − c) e^(−2π f_c dt)``;
2. slew limit: the output ``v`` moves towards ``l`` by at most ``slew_i · dt``;
3. clip to ``V_min … V_max``.

The command itself is clipped to ``V_min … V_max`` first (the amplifier's input range),
so the low-pass state never winds up beyond the rails. The clip always applies; the
low-pass and the slew limit only with the ``amplifier`` switch on (otherwise the output
is the clipped command, held over the step). Within a step the output moves
monotonically from its start to its end value (the plant's Bouc-Wen relies on it).
"""

from __future__ import annotations

import math

from .parameters import StageParameters

__all__ = ["Amplifier"]


class Amplifier:
    """Six amplifier channels: their constants, per-step coefficients and the channel law.

    The plant keeps the channel state (low-pass states, outputs) and applies the law of
    this module in its fused step; :meth:`coefficients` supplies the sub-step's low-pass
    factor and slew steps to the plant's step plan.
    """

    __slots__ = ("enabled", "v_min", "v_max", "cutoff_hz", "slew")

    def __init__(self, p: StageParameters) -> None:
        self.enabled = bool(p.realism.amplifier)
        self.v_min, self.v_max = float(p.actuator.V_min), float(p.actuator.V_max)
        self.cutoff_hz = float(p.amplifier.amp_cutoff_hz)
        self.slew = tuple(float(s) for s in p.amplifier.slew_rates)

    def coefficients(self, dt: float) -> tuple[float, tuple[float, ...]]:
        """(e^(−2π f_c dt), per-leg slew step slew_i·dt) for a sub-step dt."""
        return math.exp(-2.0 * math.pi * self.cutoff_hz * dt), tuple(s * dt for s in self.slew)
