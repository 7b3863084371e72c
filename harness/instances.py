"""Opening an FMU in the instance class of its FMI version (docs/stepping.md §2).

:class:`harness.fmu_base.InstanceBase` is the protocol; :class:`Fmu2Instance` and
:class:`Fmu3Instance` implement it for FMI 2.0 and 3.0. The master, the system checks and
the HIL bridge open every FMU here, so none of them asks which version it holds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .fmu3_instance import Fmu3Instance
from .fmu_instance import Fmu2Instance

__all__ = ["instance_class", "open_instance", "scalar_model"]


def instance_class(model: Any) -> type:
    """The instance class of the model description's FMI version (2.0 or 3.0)."""
    version = str(model.fmiVersion)
    for cls in (Fmu2Instance, Fmu3Instance):
        if version == cls.FMI_VERSION:
            return cls
    raise ValueError(f"fmiVersion {version!r} is not supported (2.0 or 3.0)")


def open_instance(name: str, fmu: str | Path, model: Any) -> Any:
    """An instance of the FMU in the class of its FMI version (``model``: its model description,
    or the :func:`scalar_model` of it)."""
    model = getattr(model, "described", model)
    return instance_class(model)(name, fmu, model)


def scalar_model(model: Any) -> Any:
    """The model description as the callers of the protocol see it: ``modelVariables`` the
    scalars the instance wires (``scalars(model)``: FMI 3.0 arrays' elements with the FMI 2.0
    names), ``described`` the description itself (what :func:`open_instance` opens)."""
    return _ScalarModel(model)


class _ScalarModel:
    """A model description with its variables as scalars; every other attribute the description's."""

    def __init__(self, model: Any) -> None:
        self.described = model
        self.modelVariables = list(instance_class(model).scalars(model).values())

    def __getattr__(self, name: str) -> Any:
        if name == "described":  # not set yet (a copy being made): no recursion
            raise AttributeError(name)
        return getattr(self.described, name)
