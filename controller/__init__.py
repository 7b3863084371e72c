"""Controllers of the stage: the DMPC of docs/model.md §5 and the leg-space PI baseline.

Public names only; each lives in its own module (settings, design_model, observer,
preview, qp, dmpc, pid, margins, inverse_kinematics), imported on first use: importing
one module (``controller.reference_csv`` for a CSV check) does not load the others
(python-control and matplotlib through ``margins``).
"""

import importlib

if __package__.partition(".")[0] != "stage6dof" and not __package__.startswith("stage6dof_v"):
    raise ImportError(f"import this package as stage6dof.{__package__}, not as {__package__} (one name per module)")


_HOME = {
    "DMPC": "dmpc",
    "DMPCStatus": "dmpc",
    "LegSpace": "inverse_kinematics",
    "LegMargins": "margins",
    "margins_for": "margins",
    "margins_tuning": "margins",
    "PID": "pid",
    "PreviewBuffer": "preview",
    "DMPCSettings": "settings",
    "PIDSettings": "settings",
    "SettingsError": "settings",
}


def __getattr__(name: str) -> object:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{_HOME[name]}", __name__), name)
    globals()[name] = value
    return value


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
