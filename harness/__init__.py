"""The harness: master, scenarios, metrics, report, CLI, HIL bridge and sweeps (through FMI only).

Importing it pins BLAS/OpenMP to one thread in this process and its children
(:mod:`harness.blas`): a co-simulation's numbers then do not depend on where it runs.
The package comes first in every entry point (``stage6dof``, ``python -m
stage6dof.harness``, the sweep workers), so this happens before numpy loads there.
"""

if __package__.partition(".")[0] != "stage6dof" and not __package__.startswith("stage6dof_v"):
    raise ImportError(f"import this package as stage6dof.{__package__}, not as {__package__} (one name per module)")

from .blas import pin as _pin_blas  # after the import-name check

_pin_blas()
