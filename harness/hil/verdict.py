"""A HIL run judges its own data: documented limits, one verdict line, its own exit status (docs/running.md §4).

A run that completed (or whose peer stopped it) is **degraded** when one of these passes
its limit, a share of the run's periods (``hil serve``) or rows (``hil play``):

- deadline misses (a period whose work ended after the next one should have started;
  ``hil play``: a period that started more than one period late) — :data:`LIMITS_PCT`;
- stale periods (no new datagram from the peer in that period);
- saturated rows (a leg voltage, sent by the controller side or received by the plant
  side, within :data:`RAIL_FRACTION` of the amplifier's range from V_min or V_max).

A degraded run exits with :data:`DEGRADED_EXIT`; ``--accept-degraded`` keeps the same
data and statistics and exits 0, the verdict saying so. The other statuses (safe state,
error, interrupted) keep their own exit codes.
"""

from __future__ import annotations

import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ...plant_model.conventions import VOLTAGES

__all__ = [
    "LIMITS_PCT",
    "DEGRADED_EXIT",
    "RAIL_FRACTION",
    "RailCounter",
    "voltage_rails",
    "connect_counts_apart",
    "judge",
]

LIMITS_PCT = {"deadline misses": 1.0, "stale periods": 1.0, "saturated rows": 1.0}
DEGRADED_EXIT = 4
RAIL_FRACTION = 1e-3  # of V_max − V_min
JUDGED = ("completed", "peer stopped")


def voltage_rails(inst: Any) -> tuple[float, float] | None:
    """(V_min, V_max) of the FMU's own parameter file (``resources/stage6dof.toml``), None without one."""
    folder = getattr(inst, "_unzip", None)
    if folder is None:
        return None
    try:
        data = tomllib.loads((Path(folder) / "resources" / "stage6dof.toml").read_text(encoding="utf-8"))
        actuator = data["actuator"]
        lo, hi = (actuator[k]["value"] if isinstance(actuator[k], dict) else actuator[k] for k in ("V_min", "V_max"))
        return float(lo), float(hi)
    except (OSError, KeyError, TypeError, ValueError, tomllib.TOMLDecodeError):
        return None


class RailCounter:
    """Counts the periods in which a voltage of ``names`` lies at a rail (hot path: a few comparisons)."""

    def __init__(self, names: Sequence[str], rails: tuple[float, float] | None) -> None:
        self.slots = [i for i, n in enumerate(names) if n in VOLTAGES]
        self.rails = rails
        self.rows = 0
        self._now = False
        self._all = len(self.slots) == len(names)
        if rails is None or not self.slots:
            self.lo, self.hi = float("-inf"), float("inf")
        else:
            tol = RAIL_FRACTION * (rails[1] - rails[0])
            self.lo, self.hi = rails[0] + tol, rails[1] - tol

    def at_rail(self, values: Sequence[float]) -> bool:
        v = values if self._all else [values[i] for i in self.slots]
        return bool(v) and (min(v) <= self.lo or max(v) >= self.hi)

    def count(self, values: Sequence[float]) -> None:
        """A period with these values (the list ``names`` describes)."""
        if self.at_rail(values):
            self.rows += 1

    def count_received(self, fresh: bool, newest: tuple | None) -> None:
        """A period holding the newest datagram (its values from index 7 on): judged when it is new."""
        if fresh and newest is not None:
            self._now = self.at_rail(newest[7:])
        self.rows += self._now


COUNTS = (
    "sent",
    "send_errors",
    "received",
    "received_unique",
    "lost",
    "late",
    "duplicate",
    "out_of_order",
    "out_of_window",
    "resyncs",
    "malformed",
    "foreign",
)  # the link's counters that both phases add to (first/newest sequence numbers, by-reason tables: as they are)


def connect_counts_apart(total: dict[str, Any], at_connect: dict[str, Any] | None) -> dict[str, Any]:
    """The run's datagram counts: ``total``'s :data:`COUNTS` less the connect phase's; the rest as in ``total``."""
    out = dict(total)
    for key in COUNTS if at_connect is not None else ():
        if key in total and key in at_connect:
            out[key] = total[key] - at_connect[key]
    return out


def _shares(counts: dict[str, int], total: int) -> list[tuple[str, int, float, float]]:
    return [(name, n, 100.0 * n / total if total else 0.0, LIMITS_PCT[name]) for name, n in counts.items()]


def judge(status: str, counts: dict[str, int], total: int, unit: str, accept: bool) -> tuple[bool, str]:
    """(degraded, the one-line verdict) of a run with ``counts`` of :data:`LIMITS_PCT` among ``total`` ``unit``."""
    if status not in JUDGED:
        return False, f"verdict: {status.upper()} (not judged against the limits: the run did not complete)"
    shares = _shares(counts, total)
    failed = [s for s in shares if s[2] > s[3]]
    text = ", ".join(f"{name} {n} of {total} {unit} ({pct:.3g} %, limit {lim:g} %)" for name, n, pct, lim in shares)
    if not failed:
        return False, f"verdict: OK — {text}"
    over = ", ".join(f"{name} {pct:.3g} % > {lim:g} %" for name, _n, pct, lim in failed)
    if accept:
        return True, f"verdict: DEGRADED ({over}), accepted with --accept-degraded: exit 0 — {text}"
    return True, f"verdict: DEGRADED ({over}): exit {DEGRADED_EXIT} (--accept-degraded keeps the data, exit 0) — {text}"
