"""Conventions every part of stage6dof shares (docs/interfaces.md §1, §3, §5).

The bottom of the layers: this module imports nothing of the project and nothing
numerical, so the FMUs (which carry ``plant_model``), the controllers, the harness, the
HIL bridge, the sweeps, the benchmarks and the tests all take their names from here.

- :data:`VERSION` — the project's version; ``pyproject.toml`` reads it from here
  (``[tool.setuptools.dynamic]``), so an FMU's host, which does not have the project
  installed, still knows which version built the FMU.
- pose axes and the FMU variable names built from them (docs/model.md §0);
- the coupling names of the master (docs/interfaces.md §1);
- the largest reference preview (docs/interfaces.md §2);
- the FMI type names and the Python type a value of each travels as (:func:`fmi_value`);
- the one list of our FMUs (:data:`FMU_NAMES`; each one's interface is
  ``fmus/interfaces/<fmu>.py``) and of the FMU kinds (:data:`FMU_KINDS`; what each kind is:
  ``fmus/kinds.py``), and the FMU folder in use (:func:`fmu_dir`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

__all__ = [
    "VERSION",
    "PROJECT",
    "FMU_PACKAGE",
    "POSE_AXES",
    "POSE_UNITS",
    "LEGS",
    "VOLTAGES",
    "POSE_TRUE",
    "POSE_MEAS",
    "POSE_REF",
    "DELTAS",
    "GAUSS_SEIDEL",
    "JACOBI",
    "COUPLINGS",
    "PREVIEW_MAX",
    "FMI_TYPES",
    "FMI_VALUE_TYPES",
    "FMI3_TYPES",
    "fmi_value",
    "FMU_NAMES",
    "FMU_KINDS",
    "MASTER_FMU_KINDS",
    "FMU_DIR_ENV",
    "fmu_dir",
    "fmu_dir_origin",
    "project_root",
]

PROJECT = "stage6dof"
VERSION = "0.1.0"
# The packages as carried inside an FMU: FMUs loaded into one interpreter share one
# ``sys.modules``, so the name carries the project's version (docs/toolchain.md §1).
FMU_PACKAGE = f"{PROJECT}_v" + VERSION.replace(".", "_")

# Pose order everywhere (docs/model.md §0): alpha is the rotation about Z.
POSE_AXES = ("x", "y", "alpha", "theta_x", "theta_y", "z")
POSE_UNITS = ("m", "m", "rad", "rad", "rad", "m")
LEGS = tuple(range(1, 7))
VOLTAGES = tuple(f"V_{i}" for i in LEGS)
POSE_TRUE = POSE_AXES
POSE_MEAS = tuple(f"{a}_meas" for a in POSE_AXES)
POSE_REF = tuple(f"{a}_ref" for a in POSE_AXES)
DELTAS = tuple(f"delta_{i}" for i in LEGS)

GAUSS_SEIDEL = "gauss-seidel"
JACOBI = "jacobi"
COUPLINGS = (GAUSS_SEIDEL, JACOBI)

# The largest preview L (docs/interfaces.md §2): the DMPC FMU's preview_samples and Np, the
# Trajectory FMU's lead_samples, a sweep's preview.
PREVIEW_MAX = 400

# FMI 2.0 scalar variable types and the Python type of their values.
FMI_TYPES: dict[str, type] = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
# An FMI 2.0 variable's type → the type its values are read and written as (an
# Enumeration travels as an Integer).
FMI_VALUE_TYPES: dict[str, str] = {
    "Real": "Real",
    "Integer": "Integer",
    "Enumeration": "Integer",
    "Boolean": "Boolean",
    "String": "String",
}
# Our FMI 2.0 variable types → the FMI 3.0 types of the same variables (docs/interfaces.md §5).
FMI3_TYPES: dict[str, str] = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}


def fmi_value(fmi_type: str, value: Any) -> Any:
    """``value`` as the Python type a variable of FMI 2.0 type ``fmi_type`` takes (float, int, bool, str)."""
    return FMI_TYPES[FMI_VALUE_TYPES[fmi_type]](value)


# Our FMUs, in build order (docs/fmus/README.md §3: adding one).
FMU_NAMES = ("StagePlant", "DMPC", "PID", "Trajectory")
# Kind → sub-folder of the FMU folder (the kinds' profiles: fmus/kinds.py).
FMU_KINDS: dict[str, str] = {"python": "", "native": "native", "fmi3": "fmi3"}
# The kinds our master runs: --fmu-kind of run, reproduce and sweep, a sweep file's fmu_kind.
MASTER_FMU_KINDS = tuple(FMU_KINDS)  # every kind (FMI 3.0 through harness.fmu3_instance)

FMU_DIR_ENV = "STAGE6DOF_FMU_DIR"


def project_root() -> Path | None:
    """The repository checkout this code runs from, or ``None`` when installed."""
    root = Path(__file__).resolve().parent.parent
    pyproject = root / "pyproject.toml"
    if pyproject.is_file() and f'name = "{PROJECT}"' in pyproject.read_text(encoding="utf-8"):
        return root
    return None


def fmu_dir_origin() -> tuple[Path, str]:
    """The default FMU folder and why it is the one (``stage6dof where``).

    ``$STAGE6DOF_FMU_DIR`` when set; inside the repository ``<checkout>/build/fmus``;
    otherwise the per-user cache folder (``platformdirs``, e.g.
    ``~/.cache/stage6dof/<version>/fmus``). Never inside site-packages.
    """
    env = os.environ.get(FMU_DIR_ENV)
    if env:
        return Path(env).expanduser(), f"${FMU_DIR_ENV}"
    root = project_root()
    if root is not None:
        return root / "build" / "fmus", "the repository checkout"
    import platformdirs  # only here: the FMUs carry this module and need no platformdirs

    return Path(platformdirs.user_cache_dir(PROJECT)) / VERSION / "fmus", "the per-user cache"


def fmu_dir(kind: str = "python") -> Path:
    """The folder holding the FMUs of ``kind`` (see :func:`fmu_dir_origin`)."""
    return fmu_dir_origin()[0] / FMU_KINDS[kind]
