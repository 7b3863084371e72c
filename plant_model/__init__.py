"""plant_model: the 6-DOF piezo stage as a real stage behaves (spec MODEL.md §1-§4)."""

from plant_model.parameters import ParameterError, StageParameters, load_parameters

__all__ = ["ParameterError", "StageParameters", "load_parameters"]
