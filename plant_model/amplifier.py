"""Voltage amplifiers: first-order low-pass, then slew limit, then clip (spec MODEL.md §4, §5).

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
from collections.abc import Sequence

from .parameters import StageParameters

__all__ = ["Amplifier", "clip_command"]


def clip_command(volts: Sequence[float], v_min: float, v_max: float) -> list[float]:
    """Clip six commanded voltages to the amplifier range (plain floats)."""
    return [v_min if v < v_min else (v_max if v > v_max else v) for v in volts]


class Amplifier:
    """Six amplifier channels; state: low-pass states ``lp`` and outputs ``out`` (V)."""

    __slots__ = ("enabled", "v_min", "v_max", "cutoff_hz", "slew", "lp", "out", "_cache")

    def __init__(self, p: StageParameters) -> None:
        self.enabled = bool(p.amplifier)
        self.v_min, self.v_max = float(p.V_min), float(p.V_max)
        self.cutoff_hz = float(p.amp_cutoff_hz)
        self.slew = tuple(float(s) for s in p.slew_rates)
        self.lp = [float(p.V_bias)] * 6
        self.out = [float(p.V_bias)] * 6
        self._cache: dict[float, tuple[float, tuple[float, ...]]] = {}

    def coefficients(self, dt: float) -> tuple[float, tuple[float, ...]]:
        """(e^(−2π f_c dt), per-leg slew step slew_i·dt) for step dt, cached."""
        co = self._cache.get(dt)
        if co is None:
            co = (math.exp(-2.0 * math.pi * self.cutoff_hz * dt), tuple(s * dt for s in self.slew))
            self._cache[dt] = co
        return co

    def step(self, command: Sequence[float], dt: float) -> list[float]:
        """Advance by ``dt`` with ``command`` held; returns (and stores) the new outputs."""
        lo, hi = self.v_min, self.v_max
        cmd = clip_command(command, lo, hi)
        if not self.enabled:
            self.lp = list(cmd)
            self.out = cmd
            return cmd
        a, ds = self.coefficients(dt)
        lp = [c + (l_ - c) * a for c, l_ in zip(cmd, self.lp, strict=True)]
        out = []
        for v, target, d in zip(self.out, lp, ds, strict=True):
            dv = target - v
            if dv > d:
                dv = d
            elif dv < -d:
                dv = -d
            v = v + dv
            out.append(lo if v < lo else (hi if v > hi else v))
        self.lp = lp
        self.out = out
        return out
