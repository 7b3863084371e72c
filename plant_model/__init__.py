"""plant_model: the 6-DOF piezo stage as a real stage behaves (docs/model.md §1-§4)."""

if __package__.partition(".")[0] != "stage6dof" and not __package__.startswith("stage6dof_v"):
    raise ImportError(f"import this package as stage6dof.{__package__}, not as {__package__} (one name per module)")


# linear_model is the function (its module imports only the standard library at load time)
from .linear_model import linear_model
from .parameters import ParameterError, StageParameters, load_parameters

__all__ = ["ParameterError", "StageParameters", "linear_model", "load_parameters"]
