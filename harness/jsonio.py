"""metrics.json, stats and summaries: JSON without NaN (docs/interfaces.md §6), written atomically."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["clean", "write_json"]


def clean(x: Any) -> Any:
    """NaN/inf → None and numpy scalars → Python numbers, recursively (NaN is not JSON)."""
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [clean(v) for v in x]
    return x


def write_json(path: str | Path, data: dict) -> None:
    """Write ``data`` as JSON next to ``path`` and rename it into place (no torn file on a kill)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(clean(data), indent=2, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(p)
