"""Controllers of the stage: the DMPC of spec MODEL.md §5 and the leg-space PI baseline.

Public names only; each lives in its own module (settings, design_model, observer,
preview, qp, dmpc, pid, margins, inverse_kinematics).
"""

from controller.dmpc import DMPC, DMPCStatus
from controller.inverse_kinematics import LegSpace
from controller.margins import LegMargins, margins_for, margins_tuning
from controller.pid import PID
from controller.preview import PreviewBuffer
from controller.settings import DMPCSettings, PIDSettings, SettingsError

__all__ = [
    "DMPC",
    "DMPCStatus",
    "DMPCSettings",
    "PID",
    "PIDSettings",
    "PreviewBuffer",
    "LegSpace",
    "LegMargins",
    "margins_for",
    "margins_tuning",
    "SettingsError",
]
