"""The harness's bounds on work: how many macro steps one run may take (docs/interfaces.md §1).

A run of ``stop / step`` steps above :data:`DEFAULT_MAX_STEPS` (10^8: ~2.8 h of
simulated time at 10 kHz, hours of wall time) is refused before any FMU is loaded,
unless the user raises the limit: ``--max-steps N`` on ``stage6dof run`` and
``simulate``, ``max_steps = N`` in a system file's ``[system]`` or a sweep file's
``[sweep]``, ``max_steps=`` in Python. A CSV reference is bounded the same way: its last
time may not exceed ``max_steps × step``.
"""

from __future__ import annotations

import argparse
import math

__all__ = [
    "DEFAULT_MAX_STEPS",
    "MAX_COUNT",
    "count_problem",
    "RAISE_HINT",
    "step_limit_problem",
    "max_steps_value",
    "max_steps_option",
    "MAX_STEPS_HELP",
]

DEFAULT_MAX_STEPS = 10**8
# The largest count the stepping loops take (steps, record_every, max_steps): 2^53, so that
# every step index k and k + 1 is a double exactly and Python's int and C's long long agree;
# one rule for both loops (c/s6d_cosim.c refuses a plan beyond it too).
MAX_COUNT = 2**53
RAISE_HINT = "raise the limit with --max-steps N (max_steps = N in a system or sweep file)"


def step_limit_problem(stop_s: float, step_s: float, max_steps: int, what: str = "stop =") -> str | None:
    """Why ``stop_s / step_s`` steps cannot run (too many, or not even one), or None.

    ``what`` names the stop time in the message (``stop =``, ``--duration``, ``duration_s =``).
    """
    n = stop_s / step_s
    if not math.isfinite(n) or n > max_steps + 0.5:
        return (
            f"{what} {stop_s!r} s at a step of {step_s!r} s is {n:.3g} steps, above the limit of "
            f"{max_steps} steps (~{max_steps * step_s:.4g} s); {RAISE_HINT}"
        )
    if round(n) < 1:
        return f"{what} {stop_s!r} s is shorter than one step of {step_s!r} s"
    return None


def count_problem(what: str, value: object) -> str | None:
    """Why ``value`` is not a count the loops take (an integer from 1 to :data:`MAX_COUNT`), or
    None; checked before it is narrowed to C. ``what`` names it (``record_every =``)."""
    if isinstance(value, bool) or not isinstance(value, int):
        return f"{what} {value!r} must be a positive integer"
    if value < 1:
        return f"{what} {value!r} must be >= 1"
    if value > MAX_COUNT:
        return f"{what} {value!r} is above the largest count the loops take, 2^53 = {MAX_COUNT}"
    return None


def max_steps_value(value: object) -> str | None:
    """Why ``value`` is not a usable step limit (a positive integer up to 2^53), or None."""
    return count_problem("max_steps =", value)


MAX_STEPS_HELP = f"refuse a run of more steps (default {DEFAULT_MAX_STEPS}: ~2.8 h at 10 kHz)"


def max_steps_option(text: str) -> int:
    """argparse type of ``--max-steps``: a positive integer (``1e9`` is accepted when integral)."""
    try:
        n = int(text)
    except ValueError:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not (math.isfinite(x) and x == int(x)):
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        n = int(x)
    if n < 1:
        raise argparse.ArgumentTypeError(f"{n} must be >= 1")
    return n
