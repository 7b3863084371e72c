"""Identification: fit the parameter file to a stage's recorded volts and poses (docs/model.md §2-§4).

Modules by job: :mod:`.records` (the data sets), :mod:`.forward` (the plant's response as
per-leg bases), :mod:`.selection` (what can be fitted, identifiability, refusals),
:mod:`.linear_fit` (the structure, frequency domain), :mod:`.time_fit` (hysteresis, creep,
gains and the input delay, time domain), :mod:`.fit` (the steps in order),
:mod:`.summary` (the report's numbers).
"""

from .fit import FitResult, fit_stage
from .records import Record, load_record, make_record
from .selection import FitError

__all__ = ["FitError", "FitResult", "Record", "fit_stage", "load_record", "make_record"]
