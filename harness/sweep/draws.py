"""Monte Carlo distributions of a sweep file and the draws they give.

A distribution is written in ``[monte_carlo]`` for a plant entry (``plant.NAME``) or the
run's noise ``seed``::

    plant.k_t  = "±10 %"                                    # uniform, nominal · (1 ± 0.10)
    plant.zeta = { dist = "uniform", low = 0.02, high = 0.04 }
    plant.m_p  = { dist = "normal", std = "2 %" }           # mean: the nominal; std relative to it
    plant.bw_alpha = { dist = "lognormal", sigma = 0.1 }    # median: the nominal; sigma in log space
    plant.misalignment_seed = { dist = "integers", low = 0, high = 999999 }   # both ends included
    plant.hysteresis = { dist = "choice", values = [true, false] }
    seed = { dist = "integers", low = 0, high = 2147483647 }

Relative forms (``"±X %"``, or ``"X %"`` for ``low``/``high``/``std``/``mean``/``median``)
refer to the parameter file's nominal value. For a vector entry (``k_amp``,
``noise_sigma`` …) every element is drawn independently; a number applies to every
element, a list gives one per element.

Draw ``d`` of a sweep comes from ``SeedSequence([master_seed, d, key(target)])`` with
``key`` a stable hash of the target's name: the same (master seed, draw) gives the same
values whatever else the sweep holds, so an extended or resumed sweep draws the same
plants for the same draws, and adding a distribution leaves the others' values alone.
"""

from __future__ import annotations

import hashlib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..userfiles import suggestion

__all__ = ["Distribution", "DistributionError", "parse_distribution", "draw_rng", "KINDS"]

KINDS = ("uniform", "normal", "lognormal", "integers", "choice")
_KEYS = {
    "uniform": ({"low", "high"}, set()),
    "normal": ({"std"}, {"mean"}),
    "lognormal": ({"sigma"}, {"median"}),
    "integers": ({"low", "high"}, set()),
    "choice": ({"values"}, set()),
}
_PLUS_MINUS = re.compile(r"^\s*(?:±|\+/?-)\s*([0-9.eE+-]+)\s*%\s*$")
_PERCENT = re.compile(r"^\s*([+-]?[0-9.eE+-]+)\s*%\s*$")


class DistributionError(ValueError):
    """A distribution that cannot be drawn from (the message names the field)."""


@dataclass(frozen=True)
class Distribution:
    """One parsed distribution; ``sample(rng)`` gives a value of the target's shape."""

    target: str  # "seed" or "plant.NAME"
    kind: str
    args: tuple[Any, ...]
    length: int | None = None  # elements of a vector entry, None for a scalar

    def sample(self, rng: np.random.Generator) -> Any:
        """One draw: a Python float/int/bool, or a tuple of floats for a vector entry."""
        size = self.length
        if self.kind == "uniform":
            x = rng.uniform(self.args[0], self.args[1], size)
        elif self.kind == "normal":
            x = rng.normal(self.args[0], self.args[1], size)
        elif self.kind == "lognormal":
            x = np.exp(rng.normal(np.log(self.args[0]), self.args[1], size))
        elif self.kind == "integers":
            return int(rng.integers(self.args[0], self.args[1], endpoint=True))
        else:
            return _plain(self.args[int(rng.integers(0, len(self.args)))])
        return tuple(float(v) for v in x) if size is not None else float(x)


def _plain(v: Any) -> Any:
    if isinstance(v, list | tuple):
        return tuple(_plain(x) for x in v)
    return v


def draw_rng(master_seed: int, draw: int, target: str) -> np.random.Generator:
    """The generator of one target in one draw (see the module docstring)."""
    key = int.from_bytes(hashlib.sha256(target.encode()).digest()[:4], "little")
    return np.random.default_rng(np.random.SeedSequence([int(master_seed), int(draw), key]))


def _number(where: str, field: str, v: Any, nominal: Any) -> Any:
    """A number or a ``"X %"`` of the nominal; arrays for vector entries."""
    if isinstance(v, str):
        m = _PERCENT.match(v)
        if not m:
            raise DistributionError(f"{where}: {field} = {v!r} is neither a number nor 'X %'")
        if nominal is None or isinstance(nominal, bool):
            raise DistributionError(f"{where}: {field} = {v!r}: a relative value needs a numeric nominal")
        return np.asarray(nominal, dtype=float) * float(m.group(1)) / 100.0
    if isinstance(v, list):
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
            raise DistributionError(f"{where}: {field} = {v!r} must hold numbers only")
        arr = np.asarray(v, dtype=float)
    elif isinstance(v, int | float) and not isinstance(v, bool):
        arr = np.asarray(float(v))
    else:
        raise DistributionError(f"{where}: {field} = {v!r} must be a number")
    if not np.all(np.isfinite(arr)):
        raise DistributionError(f"{where}: {field} = {v!r} must be finite")
    return arr


def _shape(where: str, field: str, arr: np.ndarray, length: int | None) -> np.ndarray:
    if arr.ndim == 0:
        return arr
    if length is None or arr.shape != (length,):
        want = "a number" if length is None else f"a number or a list of {length}"
        raise DistributionError(f"{where}: {field} = {arr.tolist()!r} must be {want}")
    return arr


def _plus_minus(where: str, target: str, entry: str, nominal: Any, length: int | None) -> Distribution:
    """``"±X %"``: uniform over nominal · (1 ± X/100)."""
    m = _PLUS_MINUS.match(entry)
    if not m:
        raise DistributionError(f"{where} = {entry!r}: a string distribution must read '±X %'")
    rel = float(m.group(1))
    if not (math.isfinite(rel) and 0 < rel < 100):
        raise DistributionError(f"{where} = {entry!r}: the relative half-width must lie in (0, 100) %")
    if nominal is None or isinstance(nominal, bool | int):
        raise DistributionError(f"{where} = {entry!r}: '±X %' needs a real-valued parameter (nominal {nominal!r})")
    nom = np.asarray(nominal, dtype=float)
    low, high = (
        np.minimum(nom * (1 - rel / 100), nom * (1 + rel / 100)),
        np.maximum(nom * (1 - rel / 100), nom * (1 + rel / 100)),
    )
    if np.any(low >= high):
        raise DistributionError(f"{where} = {entry!r}: the nominal {nominal!r} is 0, so ±X % is empty")
    return Distribution(target, "uniform", (low, high), length)


def _kind_of(where: str, entry: Mapping[str, Any]) -> str:
    """The table's ``dist``, its keys checked against that kind's."""
    kind = entry.get("dist")
    if kind not in KINDS:
        hint = suggestion(kind, KINDS) if isinstance(kind, str) else ""
        raise DistributionError(f"{where}: dist = {kind!r} is not one of {', '.join(KINDS)}{hint}")
    required, optional = _KEYS[kind]
    keys = set(entry) - {"dist"}
    if unknown := sorted(keys - required - optional):
        hint = suggestion(unknown[0], required | optional)
        raise DistributionError(
            f"{where}: unknown key {unknown[0]!r}{hint} for a {kind} distribution; "
            f"allowed: {', '.join(sorted(required | optional | {'dist'}))}"
        )
    if missing := required - keys:
        raise DistributionError(f"{where}: a {kind} distribution needs {', '.join(sorted(missing))}")
    return kind


def _centre_spread(
    where: str, target: str, kind: str, entry: Mapping[str, Any], nominal: Any, length: int | None
) -> Distribution:
    """A normal (mean, std) or lognormal (median, sigma) distribution; the centre defaults to the nominal."""
    centre_key = "mean" if kind == "normal" else "median"
    spread_key = "std" if kind == "normal" else "sigma"
    if centre_key in entry:
        centre = _shape(where, centre_key, _number(where, centre_key, entry[centre_key], nominal), length)
    elif nominal is None or isinstance(nominal, bool):
        raise DistributionError(f"{where}: a {kind} distribution needs {centre_key} (no numeric nominal)")
    else:
        centre = np.asarray(nominal, dtype=float)
    if kind == "normal":
        spread = _number(where, "std", entry["std"], np.abs(centre))  # "X %": of the mean
    elif isinstance(entry["sigma"], str):
        raise DistributionError(f"{where}: sigma = {entry['sigma']!r} must be a number (log-space std)")
    else:
        spread = _number(where, "sigma", entry["sigma"], None)
    spread = _shape(where, spread_key, spread, length)
    if np.any(spread < 0):
        raise DistributionError(f"{where}: {spread_key} = {entry[spread_key]!r} must not be negative")
    if kind == "lognormal" and np.any(centre <= 0):
        raise DistributionError(f"{where}: median = {centre.tolist()!r} must be > 0 for a lognormal")
    return Distribution(target, kind, (centre, spread), length)


def parse_distribution(target: str, entry: Any, nominal: Any) -> Distribution:
    """Parse ``entry`` (a table with ``dist`` or a ``"±X %"`` string) for ``target``.

    ``nominal`` is the parameter file's value (None for ``seed``). Impossible
    distributions (low ≥ high, negative std or sigma, an empty choice …) are refused.
    """
    where = f"[monte_carlo] {target}"
    length = len(nominal) if isinstance(nominal, tuple) else None
    if isinstance(entry, str):
        return _plus_minus(where, target, entry, nominal, length)
    if not isinstance(entry, Mapping):
        raise DistributionError(
            f"{where} = {entry!r}: give a table with 'dist' ({', '.join(KINDS)}) or '±X %'; "
            "a fixed value belongs in [plant]"
        )
    kind = _kind_of(where, entry)
    if kind == "choice":
        values = entry["values"]
        if not isinstance(values, list) or not values:
            raise DistributionError(f"{where}: values = {values!r} must be a non-empty list")
        return Distribution(target, kind, tuple(values), length)
    if kind == "integers":
        lo, hi = entry["low"], entry["high"]
        for name, v in (("low", lo), ("high", hi)):
            if isinstance(v, bool) or not isinstance(v, int):
                raise DistributionError(f"{where}: {name} = {v!r} must be an integer")
        if lo > hi:
            raise DistributionError(f"{where}: low = {lo} is above high = {hi}")
        return Distribution(target, kind, (lo, hi), None)
    if kind == "uniform":
        lo = _shape(where, "low", _number(where, "low", entry["low"], nominal), length)
        hi = _shape(where, "high", _number(where, "high", entry["high"], nominal), length)
        if np.any(lo >= hi):
            raise DistributionError(f"{where}: low = {entry['low']!r} is not below high = {entry['high']!r}")
        return Distribution(target, kind, (lo, hi), length)
    return _centre_spread(where, target, kind, entry, nominal, length)
