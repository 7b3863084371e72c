"""Controllers of the stage: the DMPC of spec MODEL.md §5 and the leg-space PI baseline.

Public names only; each lives in its own module (settings, design_model, observer,
preview, qp, dmpc, pid, margins, inverse_kinematics).
"""

if __package__.partition(".")[0] != "stage6dof" and not __package__.startswith("stage6dof_v"):
    raise ImportError(f"import this package as stage6dof.{__package__}, not as {__package__} (one name per module)")


from .dmpc import DMPC, DMPCStatus
from .inverse_kinematics import LegSpace
from .margins import LegMargins, margins_for, margins_tuning
from .pid import PID
from .preview import PreviewBuffer
from .settings import DMPCSettings, PIDSettings, SettingsError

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
