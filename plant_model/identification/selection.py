"""What the fit may fit, and whether the data can fix it (identifiability before any fitting).

Volts-to-pose data identify (masses, inertias and geometry taken as given):

- the structure, through its modes and the shape of its static response: k_a = k_ja + k_s,in
  (in-plane legs), k_z = k_jz + k_s,out (out-of-plane legs), k_t and ζ. k_ja and k_c_in enter
  only through k_a (and k_amp absorbs k_s,in in the gains), so only one of them can be
  fitted; the default is k_c_in (k_ja is a flexure hinge's stiffness from CAD/FEA), k_jz and
  the PEAs' k_pzt stay as given;
- the per-channel gains k_amp_1 … k_amp_6 (each needs its leg excited);
- the Bouc-Wen entries (reversals of the voltage of at least :data:`MIN_REVERSAL_V`);
- the creep weights (records long against their time constants);
- the input delay (always).

*Required* entries (the per-channel gains, the Bouc-Wen entries when the prior has
hysteresis on, and everything named with ``fit=``) are refused when the data cannot fix
them, naming what is missing. *Optional* ones (the default stiffness entries, ζ, the
creep weights) are fitted where the data fix them and otherwise keep their prior values;
the report says why. A stiffness entry is fixed by the data when a mode below the data's
Nyquist frequency moves by at least :data:`MIN_MODE_SENSITIVITY` per unit relative
change of it (∂ln f/∂ln θ) and the Jacobian of the fit at the prior fixes it to
:data:`MAX_REL_STD` (1σ); ζ needs a mode below Nyquist and the same Jacobian test.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..conventions import VOLTAGES
from ..dynamics import StageDynamics
from ..parameters import StageParameters
from .records import Record

__all__ = [
    "FitError",
    "Selection",
    "select",
    "check_excitation",
    "mode_sensitivity",
    "STRUCTURE",
    "BOUC_WEN",
    "MIN_LEG_PTP_V",
    "MIN_REVERSAL_V",
    "MIN_MODE_SENSITIVITY",
    "MAX_REL_STD",
    "NYQUIST_FRACTION",
]

STRUCTURE = ("k_t", "k_ja", "k_c_in", "k_c_out", "zeta")
BOUC_WEN = ("bw_alpha", "bw_beta", "bw_gamma")
GAINS = tuple(f"k_amp_{i}" for i in range(1, 7))
MIN_LEG_PTP_V = 1.0
MIN_REVERSAL_V = 10.0
MIN_MODE_SENSITIVITY = 0.05
MAX_REL_STD = 0.05  # structure, gains, Bouc-Wen (1σ, relative)
MAX_CREEP_REL_STD = 0.25  # creep weights (1σ, relative to the prior weight)
NYQUIST_FRACTION = 0.95  # a mode counts as below Nyquist under this fraction of it


class FitError(ValueError):
    """The data cannot identify what is asked, or the request is inconsistent; names what is missing."""


@dataclass
class Selection:
    """The entries to fit: ``required`` (refused if not identified) and ``optional`` (kept if not)."""

    required: list[str] = field(default_factory=list)
    optional: list[str] = field(default_factory=list)
    kept: dict[str, str] = field(default_factory=dict)  # name → why it keeps its prior value

    @property
    def names(self) -> list[str]:
        return self.required + self.optional

    def structure(self) -> list[str]:
        return [n for n in STRUCTURE if n in self.names]

    def bouc_wen(self) -> bool:
        return any(n in self.names for n in BOUC_WEN)

    def gains(self) -> list[int]:
        return [i for i in range(6) if GAINS[i] in self.names]

    def creep(self) -> list[int]:
        return [int(n.rsplit("_", 1)[1]) - 1 for n in self.names if n.startswith("creep_weight_")]

    def drop(self, name: str, why: str) -> None:
        """Keep an optional entry at its prior value; a required one is refused."""
        if name in self.required:
            raise FitError(f"{name}: {why}")
        if name in self.optional:
            self.optional.remove(name)
            self.kept[name] = why


def fittable(prior: StageParameters) -> list[str]:
    v = prior.value_dict()
    return [*STRUCTURE, *BOUC_WEN, *GAINS, *(f"creep_weight_{i + 1}" for i in range(len(v["creep_weight"])))]


def _expand(names: Iterable[str], allowed: Sequence[str], option: str) -> list[str]:
    out: list[str] = []
    for raw in names:
        name = raw.strip()
        group = [a for a in allowed if a.startswith(name + "_")] if name in ("k_amp", "creep_weight") else []
        if name not in allowed and not group:
            hint = difflib.get_close_matches(name, allowed, n=1)
            did = f" (did you mean {hint[0]!r}?)" if hint else ""
            raise FitError(f"{option} {name!r}: not an entry the fit can fit{did}; fittable: {', '.join(allowed)}")
        out += [g for g in (group or [name]) if g not in out]
    return out


def select(prior: StageParameters, fit: Iterable[str] | None = None, fix: Iterable[str] = ()) -> Selection:
    """The entries to fit (module docstring); ``fit`` None: the default set."""
    v = prior.value_dict()
    allowed = fittable(prior)
    fixed = set(_expand(fix, allowed, "--fix"))
    sel = Selection()
    if fit is not None:
        sel.required = [n for n in _expand(fit, allowed, "--fit") if n not in fixed]
    else:
        sel.required = [n for n in GAINS + (BOUC_WEN if v["hysteresis"] else ()) if n not in fixed]
        default_optional = ["k_t", "k_c_in", "k_c_out", "zeta"]
        if v["creep"]:
            default_optional += [n for n in allowed if n.startswith("creep_weight_")]
        sel.optional = [n for n in default_optional if n not in fixed]
    if "k_ja" in sel.names and "k_c_in" in sel.names:
        raise FitError(
            "k_ja and k_c_in cannot both be fitted: volts-to-pose data fix only k_a = k_ja + k_s,in "
            "(k_amp absorbs k_s,in in the gains); fit one of them (--fit … or --fix k_ja / --fix k_c_in)"
        )
    if sel.bouc_wen() and not v["hysteresis"]:
        raise FitError("the Bouc-Wen entries cannot be fitted: the prior parameter file switches hysteresis off")
    if sel.creep() and not v["creep"]:
        raise FitError("the creep weights cannot be fitted: the prior parameter file switches creep off")
    if not sel.names:
        raise FitError("nothing to fit: every fittable entry is fixed")
    return sel


def _reversals(volts: np.ndarray) -> float:
    """The largest voltage excursion between two turning points of one leg's command (V)."""
    v = volts[np.concatenate([[True], np.diff(volts) != 0])]
    if v.size < 3:
        return float(np.ptp(v)) if v.size > 1 else 0.0
    d = np.sign(np.diff(v))
    turns = np.concatenate([[0], np.flatnonzero(d[1:] != d[:-1]) + 1, [v.size - 1]])
    return float(np.abs(np.diff(v[turns])).max())


def check_excitation(records: Sequence[Record], sel: Selection) -> dict[str, float]:
    """Refuse data that cannot fix a required entry (a leg never driven, no reversal); per-leg ptp (V)."""
    names = ", ".join(r.name for r in records)
    ptp = {VOLTAGES[i]: max(float(np.ptp(r.volts[:, i])) for r in records) for i in range(6)}
    quiet = [i for i in range(6) if ptp[VOLTAGES[i]] < MIN_LEG_PTP_V]
    for i in quiet:
        name = GAINS[i]
        why = (
            f"leg {i + 1} ({VOLTAGES[i]}) is not excited in {names} (peak-to-peak {ptp[VOLTAGES[i]]:.3g} V, "
            f"at least {MIN_LEG_PTP_V:g} V needed): {name} cannot be identified; excite it "
            f"(stage6dof model excite --legs {i + 1}) or keep its prior value with --fix {name}"
        )
        if name in sel.required:
            raise FitError(why)
        sel.drop(name, why)
    for name, legs in (("k_c_in", (0, 1, 2)), ("k_ja", (0, 1, 2)), ("k_c_out", (3, 4, 5))):
        if name in sel.names and all(i in quiet for i in legs):
            sel.drop(name, f"no leg of its stage ({', '.join(VOLTAGES[i] for i in legs)}) is excited")
    if sel.bouc_wen():
        excursion = max(_reversals(r.volts[:, i]) for r in records for i in range(6))
        if excursion < MIN_REVERSAL_V:
            for name in BOUC_WEN:
                sel.drop(
                    name,
                    f"the Bouc-Wen entries need voltage reversals of at least {MIN_REVERSAL_V:g} V; the largest "
                    f"in {names} is {excursion:.3g} V: record a steps excitation (stage6dof model excite "
                    "--kind steps) or keep their prior values with --fix bw_alpha,bw_beta,bw_gamma",
                )
    return ptp


def mode_sensitivity(prior: StageParameters, names: Sequence[str], rel: float = 1e-3) -> dict[str, np.ndarray]:
    """∂ln f_m / ∂ln θ for each structure entry θ of ``names`` and each mode m (ascending)."""
    v = prior.value_dict()
    f0 = StageDynamics(prior).mode_frequencies_hz
    out = {}
    for name in names:
        if name == "zeta":
            continue
        f = StageDynamics(prior.with_values(**{name: v[name] * (1 + rel)})).mode_frequencies_hz
        out[name] = np.log(f / f0) / np.log1p(rel)
    return out
