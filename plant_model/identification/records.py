"""Recorded data sets: ``time, V_1 … V_6, x_meas … z_meas`` (SI), one record per file.

Row k holds the voltages applied over [t_k, t_k+1) and the pose measured at t_k (the
plant's and the harness's convention, docs/interfaces.md §1; a link's delay shows up as the
fit's input delay). Checks, each refused naming the file, the row and the column
(:class:`~plant_model.recordfile.DataFileError`): the header, finite numbers, uniform
time, a first row at rest at the bias (the model starts at home, settled), no pose at
the sensors' range limit (saturated).

The *rest* rows — those before the first voltage change (the pose of row k depends on
the voltages of rows < k, so rows 0 … r are at rest when row r is the first to change) —
give each record's sensor offset (subtracted) and noise σ per axis (the fit's weights).
With fewer than :data:`MIN_REST_ROWS` of them the offset is taken as 0 and σ as the
parameter file's ``noise_sigma``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..conventions import POSE_MEAS, VOLTAGES
from ..parameters import StageParameters
from ..recordfile import DataFileError, check_volts, read_numeric_csv, uniform_step
from ..sensors import Sensors

__all__ = ["Record", "load_record", "make_record", "RECORD_COLUMNS", "MIN_REST_ROWS"]

RECORD_COLUMNS = ("time", *VOLTAGES, *POSE_MEAS)
MIN_REST_ROWS = 20
BIAS_TOLERANCE_V = 1e-6
SATURATION = 0.999  # of the sensors' half range


@dataclass(frozen=True)
class Record:
    """One record: voltages (N × 6, V), measured pose about home (N × 6, offset removed)."""

    name: str
    step_s: float
    volts: np.ndarray
    pose: np.ndarray
    offset: np.ndarray
    sigma: np.ndarray
    rest_rows: int
    sigma_from_data: bool

    @property
    def n(self) -> int:
        return int(self.volts.shape[0])

    @property
    def duration_s(self) -> float:
        return self.n * self.step_s


def _first_change(volts: np.ndarray) -> int:
    moved = np.flatnonzero(np.any(volts != volts[0], axis=1))
    return int(moved[0]) if moved.size else volts.shape[0]


def _checks(name: str, volts: np.ndarray, pose: np.ndarray, params: StageParameters) -> None:
    off = np.flatnonzero(np.abs(volts[0] - params.actuator.V_bias) > BIAS_TOLERANCE_V)
    if off.size:
        i = int(off[0])
        raise DataFileError(
            f"{name}: row 2, {VOLTAGES[i]} = {float(volts[0, i])!r} V: a record must start at rest at the bias "
            f"V_bias = {params.actuator.V_bias:g} V (record a lead-in at the bias; stage6dof model excite does)"
        )
    limit = SATURATION * np.asarray(params.sensor.quant_half_range, dtype=float)
    sat = np.argwhere(np.abs(pose) >= limit)
    if sat.size:
        r, c = (int(x) for x in sat[0])
        raise DataFileError(
            f"{name}: row {r + 2}, {POSE_MEAS[c]} = {float(pose[r, c])!r}: at the sensors' range limit "
            f"±{params.sensor.quant_half_range[c]:g} (saturated): record with a lower amplitude"
        )


def make_record(name: str, step_s: float, volts: np.ndarray, pose: np.ndarray, params: StageParameters) -> Record:
    """A checked :class:`Record` from arrays (``pose`` as measured, with its offset)."""
    volts = np.ascontiguousarray(volts, dtype=float)
    pose = np.ascontiguousarray(pose, dtype=float)
    if volts.shape != pose.shape or volts.ndim != 2 or volts.shape[1] != 6:
        raise DataFileError(f"{name}: volts {volts.shape} and pose {pose.shape} must both be N × 6")
    _checks(name, volts, pose, params)
    rest = min(_first_change(volts) + 1, volts.shape[0])
    sensors = Sensors(params)
    floor = sensors.lsb / np.sqrt(12.0) if sensors.quantisation else np.full(6, 1e-15)
    if rest >= MIN_REST_ROWS:
        offset = pose[:rest].mean(axis=0)
        sigma = np.maximum(pose[:rest].std(axis=0, ddof=1), floor)
    else:
        offset = np.zeros(6)
        sigma = np.maximum(np.asarray(params.sensor.noise_sigma, dtype=float), floor)
    return Record(name, float(step_s), volts, pose - offset, offset, sigma, rest, rest >= MIN_REST_ROWS)


def load_record(path: str | Path, params: StageParameters) -> Record:
    """A record from its CSV file (module docstring)."""
    p = Path(path)
    columns, data = read_numeric_csv(p, required=RECORD_COLUMNS)
    h = uniform_step(p, data[:, columns.index("time")])
    volts = data[:, [columns.index(v) for v in VOLTAGES]]
    check_volts(p, VOLTAGES, volts, params.actuator.V_min, params.actuator.V_max)
    pose = data[:, [columns.index(v) for v in POSE_MEAS]]
    return make_record(str(p), h, volts, pose, params)
