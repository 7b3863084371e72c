"""The PID's margins-rule gains of the nominal loop, computed at build time (both FMU kinds ship them).

The margins search (python-control on the loop's frequency response, docs/model.md §5)
takes seconds; the build runs it once per parameter file and writes the result into the
FMU's resources, keyed on the file's SHA-256 (fmus/adapters/controllers.py reads it).
"""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

from ..plant_model.parameters import file_sha256, load_parameters

__all__ = ["pid_gains_file"]


@cache
def _margins_gains(parameter_file: Path, sha256: str) -> tuple[float, ...]:
    """The search's result for one parameter file's content (once per build process)."""
    from ..controller.pid import PID
    from ..controller.settings import PIDSettings

    params = load_parameters(parameter_file)
    return tuple(float(k) for k in PID(params, PIDSettings.from_parameters(params)).k_i)


def pid_gains_file(folder: Path, parameter_file: Path) -> Path:
    """The margins-rule PID gains of the nominal loop (delay 0), computed once per parameter file at build time."""
    from ..controller.defaults import DMPCDefaults
    from .interfaces.pid import PID_GAINS_FILE

    params = load_parameters(parameter_file)
    k_i = _margins_gains(Path(parameter_file).resolve(), file_sha256(parameter_file))
    path = folder / PID_GAINS_FILE
    record = {
        "parameter_file_sha256": file_sha256(parameter_file),
        "sample_time": DMPCDefaults.of(params).sample_time,
        "loop_delay_samples": 0,
        "tuning": "margins",
        "k_i": list(k_i),
    }
    path.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return path
