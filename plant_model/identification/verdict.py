"""Whether a record can be fitted, and whether a fit can be trusted (docs/running.md §5).

``stage6dof model fit`` judges its own data and refuses, naming why:

- **a stale record** — more than :data:`STALE_LIMIT` of its rows after the rest rows repeat
  the previous pose exactly on every axis (a measured pose carries sensor noise: an exact
  repeat is a period in which no new sample came, e.g. ``hil play``'s stale periods);
- **a saturated record** — more than :data:`SATURATED_LIMIT` of its rows drive a leg within
  :data:`RAIL_FRACTION` of the amplifier's range from V_min or V_max (the amplifier clips
  there: the model of the record is not the stage's);
- **a residual far above the noise** — the time-domain fit's RMS weighted residual above
  :data:`RESIDUAL_LIMIT` × the sensor noise (the model does not describe the data);
- **entries on their bounds** — an entry that ended on a bound of the search.

``--force`` writes the file anyway, its header and the fitted entries' notes saying so.
"""

from __future__ import annotations

import numpy as np

from ..parameters import StageParameters
from .records import Record

__all__ = [
    "STALE_LIMIT",
    "SATURATED_LIMIT",
    "RAIL_FRACTION",
    "RESIDUAL_LIMIT",
    "record_problems",
    "fit_problems",
    "stale_fraction",
    "saturated_fraction",
]

STALE_LIMIT = 0.01  # of the rows after the rest rows
SATURATED_LIMIT = 0.01  # of the rows
RAIL_FRACTION = 1e-3  # of V_max − V_min
RESIDUAL_LIMIT = 3.0  # × the sensor noise (a good fit: ≈ 1)


def stale_fraction(record: Record) -> tuple[int, int]:
    """(rows repeating the previous pose exactly, rows judged): the rows after the rest rows."""
    pose = record.pose[max(record.rest_rows, 1) - 1 :]
    if pose.shape[0] < 2:
        return 0, 0
    repeats = np.all(pose[1:] == pose[:-1], axis=1)
    return int(repeats.sum()), int(repeats.size)


def saturated_fraction(record: Record, params: StageParameters) -> tuple[int, int]:
    """(rows with a leg voltage at a rail, rows)."""
    a = params.actuator
    tol = RAIL_FRACTION * (a.V_max - a.V_min)
    at_rail = (record.volts <= a.V_min + tol) | (record.volts >= a.V_max - tol)
    return int(np.any(at_rail, axis=1).sum()), record.n


def record_problems(record: Record, params: StageParameters) -> list[str]:
    """Why ``record`` cannot be fitted (empty: it can)."""
    out = []
    stale, judged = stale_fraction(record)
    if judged and stale > STALE_LIMIT * judged:
        out.append(
            f"{record.name}: stale: {stale} of {judged} rows ({100 * stale / judged:.1f} %) repeat the previous "
            f"pose exactly (no new sample in that period; limit {100 * STALE_LIMIT:g} %)"
        )
    sat, rows = saturated_fraction(record, params)
    if rows and sat > SATURATED_LIMIT * rows:
        out.append(
            f"{record.name}: saturated: {sat} of {rows} rows ({100 * sat / rows:.1f} %) drive a leg at "
            f"V_min = {params.actuator.V_min:g} V or V_max = {params.actuator.V_max:g} V (limit "
            f"{100 * SATURATED_LIMIT:g} %): excite with a lower amplitude"
        )
    return out


def fit_problems(noise_ratio: float | None, at_bound: list[str]) -> list[str]:
    """Why a fit with this residual and these entries on their bounds cannot be trusted."""
    out = []
    if noise_ratio is not None and not noise_ratio <= RESIDUAL_LIMIT:
        out.append(
            f"the RMS residual is {noise_ratio:.3g} × the sensor noise (limit {RESIDUAL_LIMIT:g} ×): the model "
            "does not describe these data"
        )
    if at_bound:
        out.append(f"{', '.join(sorted(set(at_bound)))} ended on a bound of the search")
    return out
