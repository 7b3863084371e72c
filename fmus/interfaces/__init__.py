"""The FMUs' interfaces, one module per FMU (docs/fmus/README.md §1).

:func:`interfaces` gives every FMU's :class:`~.spec.Interface` in the order of
``plant_model.conventions.FMU_NAMES`` (the one list of our FMUs); each lives in the module
named after its FMU in snake case (``StagePlant`` → ``stage_plant.py``, ``DMPC`` → ``dmpc.py``).
"""

from __future__ import annotations

import re
from functools import cache
from importlib import import_module

from ...plant_model.conventions import FMU_NAMES
from .spec import Context, FmuInputError, Group, Interface, Variable

__all__ = ["Context", "FmuInputError", "Group", "Interface", "Variable", "interface", "interfaces", "module_name"]


def module_name(fmu: str) -> str:
    """``StagePlant`` → ``stage_plant``, ``DMPC`` → ``dmpc``: the module holding an FMU's interface."""
    return re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", fmu).lower()


@cache
def interface(fmu: str) -> Interface:
    """The interface of FMU ``fmu`` (its module's ``INTERFACE``)."""
    return import_module(f"{__package__}.{module_name(fmu)}").INTERFACE


def interfaces() -> tuple[Interface, ...]:
    """Every FMU's interface, in FMU_NAMES order."""
    return tuple(interface(name) for name in FMU_NAMES)
