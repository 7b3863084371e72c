"""The plant's linear model as state-space matrices (docs/model.md §2; §4 amplifier; docs/interfaces.md §1).

``linear_model(params, step_s, with_amplifier, with_creep)`` returns a :class:`LinearModel`:
continuous ``x' = A x + B u, y = C x + D u`` and discrete ``x⁺ = Ad x + Bd u, y = Cd x + Dd u``
for one step, discretised exactly as :class:`~plant_model.plant.StagePlant` steps: the step
cut into ``n = ceil(step / max_substep_s)`` sub-steps, the command held, the exact ZOH of
each sub-step composed n times.

- input ``u``: the six leg voltages about the bias, ``V_i − V_bias`` (V);
- states: the pose q and its rate q' (12); with ``with_creep`` the creep lags (4 per leg,
  leg-major, :func:`~plant_model.creep.creep_state_space`); with ``with_amplifier`` the
  amplifiers' low-pass outputs about the bias (6, V);
- outputs: the true pose (6, m and rad), then the leg displacements δ = T q (6, m).

Hysteresis, the slew limit, the clip and the sensors are not linear and are left out: the
model is the plant with those switched off (the DMPC's design model, docs/model.md §5). The
amplifier, continuous: ``l' = 2π f_c (u − l)``, the structure driven by l. Discrete, as the
plant: per sub-step the exact low-pass ``l⁺ = a l + (1 − a) u`` (a = e^(−2π f_c dt)) and
the structure driven by the average of the sub-step's start and end voltage (the plant's
drive convention), so ``[x; l]⁺ = [[Ad, ½(1 + a) Bd], [0, a I]] [x; l] + [½(1 − a) Bd;
(1 − a) I] u``.

Only the standard library is imported here (the package imports this module, and
``import stage6dof.plant_model`` must stay light); numpy, scipy and python-control are
imported by the functions that need them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

    from .parameters import StageParameters

__all__ = ["Matrices", "LinearModel", "linear_model", "SAVED_NAMES"]

#: The arrays a saved model (``.npz`` or ``.mat``) holds, by name.
SAVED_NAMES = (
    "A",
    "B",
    "C",
    "D",
    "Ad",
    "Bd",
    "Cd",
    "Dd",
    "dt",
    "substeps",
    "state_names",
    "state_units",
    "input_names",
    "input_units",
    "output_names",
    "output_units",
    "V_bias",
    "with_amplifier",
    "with_creep",
    "parameter_file",
    "parameter_file_sha256",
)


@dataclass(frozen=True)
class Matrices:
    """``(A, B, C, D)`` and the sample time ``dt`` (None: continuous)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None = None


@dataclass(frozen=True)
class LinearModel:
    """The continuous and discrete state space with the names and units of states, inputs, outputs."""

    continuous: Matrices
    discrete: Matrices
    state_names: tuple[str, ...]
    state_units: tuple[str, ...]
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    output_names: tuple[str, ...]
    output_units: tuple[str, ...]
    substeps: int
    V_bias: float
    with_amplifier: bool
    with_creep: bool
    parameter_file: str | None = None
    parameter_file_sha256: str | None = None
    notes: dict[str, str] = field(default_factory=dict, compare=False)

    @property
    def step_s(self) -> float:
        return float(self.discrete.dt)

    def eigenfrequencies_hz(self) -> np.ndarray:
        """|λ|/2π of the continuous model's oscillatory eigenvalues (Im λ > 0), ascending."""
        import numpy as np

        lam = np.linalg.eigvals(self.continuous.A)
        osc = lam[lam.imag > 1e-9 * np.abs(lam)]
        return np.sort(np.abs(osc)) / (2 * math.pi)

    def to_control(self, discrete: bool = False) -> Any:
        """The model as a ``control.StateSpace`` (python-control, imported here)."""
        try:
            import control
        except ImportError as exc:  # pragma: no cover - control is a dependency of the project
            raise ImportError("LinearModel.to_control needs python-control (pip install control)") from exc
        m = self.discrete if discrete else self.continuous
        kw = {"dt": m.dt} if discrete else {}
        return control.ss(
            m.A,
            m.B,
            m.C,
            m.D,
            states=list(self.state_names),
            inputs=list(self.input_names),
            outputs=list(self.output_names),
            name="StagePlant",
            **kw,
        )

    def arrays(self) -> dict[str, Any]:
        """Every :data:`SAVED_NAMES` entry as a numpy array (strings as object arrays)."""
        import numpy as np

        def text(values: tuple[str, ...]) -> np.ndarray:
            return np.array(values, dtype=object)

        c, d = self.continuous, self.discrete
        return {
            "A": c.A,
            "B": c.B,
            "C": c.C,
            "D": c.D,
            "Ad": d.A,
            "Bd": d.B,
            "Cd": d.C,
            "Dd": d.D,
            "dt": np.float64(d.dt),
            "substeps": np.int64(self.substeps),
            "state_names": text(self.state_names),
            "state_units": text(self.state_units),
            "input_names": text(self.input_names),
            "input_units": text(self.input_units),
            "output_names": text(self.output_names),
            "output_units": text(self.output_units),
            "V_bias": np.float64(self.V_bias),
            "with_amplifier": np.bool_(self.with_amplifier),
            "with_creep": np.bool_(self.with_creep),
            "parameter_file": self.parameter_file or "",
            "parameter_file_sha256": self.parameter_file_sha256 or "",
        }

    def save(self, path: str | Path) -> Path:
        """Write :meth:`arrays` to ``.npz`` (numpy) or ``.mat`` (MATLAB 5, scipy.io); returns the path."""
        import numpy as np

        p = Path(path)
        data = self.arrays()
        if p.suffix == ".npz":
            texts = {k: v.astype(str) for k, v in data.items() if isinstance(v, np.ndarray) and v.dtype.kind == "O"}
            np.savez(p, **{**data, **texts})
        elif p.suffix == ".mat":
            import scipy.io

            scipy.io.savemat(p, data, oned_as="column")
        else:
            raise ValueError(f"{p}: the model is written as .npz or .mat, not {p.suffix or 'no suffix'!r}")
        return p


def _names(with_creep: bool, with_amplifier: bool, lags: int) -> tuple[tuple[str, ...], tuple[str, ...]]:
    from .conventions import LEGS, POSE_AXES, POSE_UNITS

    names = list(POSE_AXES) + [f"{a}_dot" for a in POSE_AXES]
    units = list(POSE_UNITS) + [f"{u}/s" for u in POSE_UNITS]
    if with_creep:
        names += [f"creep_{leg}_{i + 1}" for leg in LEGS for i in range(lags)]
        units += ["V"] * (6 * lags)
    if with_amplifier:
        names += [f"v_amp_{leg}" for leg in LEGS]
        units += ["V"] * 6
    return tuple(names), tuple(units)


def _continuous(p: StageParameters, with_amplifier: bool, with_creep: bool) -> tuple[np.ndarray, np.ndarray]:
    import numpy as np

    from .creep import with_creep as append_creep
    from .dynamics import StageDynamics

    A, B = StageDynamics(p, with_peas=True).continuous
    if with_creep:
        A, B = append_creep(A, B, p)
    if with_amplifier:
        wc = 2 * math.pi * float(p.value_dict()["amp_cutoff_hz"])
        n = A.shape[0]
        A = np.block([[A, B], [np.zeros((6, n)), -wc * np.eye(6)]])
        B = np.vstack([np.zeros((n, 6)), wc * np.eye(6)])
    return A, B


def _discrete_substep(
    p: StageParameters, dt: float, with_amplifier: bool, with_creep: bool
) -> tuple[np.ndarray, np.ndarray]:
    """One sub-step of length ``dt`` as the plant takes it (module docstring)."""
    import numpy as np

    from .dynamics import zoh

    Ad, Bd = zoh(*_continuous(p, False, with_creep), dt)
    if not with_amplifier:
        return Ad, Bd
    a = math.exp(-2 * math.pi * float(p.value_dict()["amp_cutoff_hz"]) * dt)
    n = Ad.shape[0]
    A = np.block([[Ad, 0.5 * (1 + a) * Bd], [np.zeros((6, n)), a * np.eye(6)]])
    B = np.vstack([0.5 * (1 - a) * Bd, (1 - a) * np.eye(6)])
    return A, B


def _compose(A: np.ndarray, B: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n sub-steps with the input held: ``A^n`` and ``Σ_{k<n} A^k B`` (in the plant's order)."""
    An, Bn = A.copy(), B.copy()
    for _ in range(n - 1):
        An, Bn = A @ An, A @ Bn + B
    return An, Bn


def linear_model(
    params: StageParameters | str | Path | None = None,
    step_s: float | None = None,
    with_amplifier: bool = False,
    with_creep: bool = False,
) -> LinearModel:
    """The plant's linear model (module docstring) for ``params`` (a record, a file, or the shipped file).

    ``step_s``: the discrete model's step (default: the file's ``sample_time``).
    """
    import numpy as np

    from .conventions import DELTAS, POSE_AXES, POSE_UNITS, VOLTAGES
    from .kinematics import leg_matrix
    from .parameters import DEFAULT_PARAMETER_FILE, StageParameters, file_sha256, load_parameters
    from .plant import substep_count

    file = sha = None
    if not isinstance(params, StageParameters):
        path = Path(params) if params is not None else DEFAULT_PARAMETER_FILE
        params = load_parameters(path)
        file, sha = str(path), file_sha256(path)
    p = params
    v = p.value_dict()
    h = float(v["sample_time"] if step_s is None else step_s)
    if not (math.isfinite(h) and h > 0):
        raise ValueError(f"step_s must be a finite positive number of seconds, got {step_s!r}")
    n = substep_count(h, float(v["max_substep_s"]))
    A, B = _continuous(p, with_amplifier, with_creep)
    Ad, Bd = _compose(*_discrete_substep(p, h / n, with_amplifier, with_creep), n)
    ns = A.shape[0]
    C = np.zeros((12, ns))
    C[:6, :6] = np.eye(6)
    C[6:, :6] = leg_matrix(p)
    D = np.zeros((12, 6))
    names, units = _names(with_creep, with_amplifier, len(v["creep_tau"]))
    return LinearModel(
        continuous=Matrices(A, B, C, D),
        discrete=Matrices(Ad, Bd, C.copy(), D.copy(), h),
        state_names=names,
        state_units=units,
        input_names=VOLTAGES,
        input_units=("V",) * 6,
        output_names=POSE_AXES + DELTAS,
        output_units=POSE_UNITS + ("m",) * 6,
        substeps=n,
        V_bias=float(v["V_bias"]),
        with_amplifier=bool(with_amplifier),
        with_creep=bool(with_creep),
        parameter_file=file,
        parameter_file_sha256=sha,
        notes={"input": "V_i - V_bias", "outputs": "pose about home, then leg displacements T q"},
    )
