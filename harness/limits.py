"""The harness's bounds on work: how many macro steps one run may take (INTERFACES.md §1).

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
    "RAISE_HINT",
    "step_limit_problem",
    "max_steps_value",
    "max_steps_option",
    "MAX_STEPS_HELP",
    "MAX_RECORD_EVERY",
    "record_every_problem",
]

DEFAULT_MAX_STEPS = 10**8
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


def max_steps_value(value: object) -> str | None:
    """Why ``value`` is not a usable step limit (a positive integer), or None."""
    if isinstance(value, bool) or not isinstance(value, int):
        return f"max_steps = {value!r} must be a positive integer"
    if value < 1:
        return f"max_steps = {value!r} must be >= 1"
    return None


# The largest --record-every: the C stepping loop's long long (harness/cosim_c.py), so both
# loops see the same number (no narrowing: the same rows, or the same refusal).
MAX_RECORD_EVERY = 2**63 - 1


def record_every_problem(value: object, what: str = "--record-every") -> str | None:
    """Why ``value`` is not a usable row interval (an integer in 1 … MAX_RECORD_EVERY), or None."""
    if isinstance(value, bool) or not isinstance(value, int):
        return f"{what} {value!r} must be an integer"
    if not 1 <= value <= MAX_RECORD_EVERY:
        return f"{what} {value} must lie in 1 … {MAX_RECORD_EVERY} (2**63 - 1)"
    return None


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
