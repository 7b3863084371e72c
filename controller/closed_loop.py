"""The direct (no-FMI) reference loop: plant and controller stepped in plain Python.

Timing is docs/interfaces.md §1 exactly (docs/model.md §5's loop): at sample k, t_k = k·h from
the integer k, the controller receives (r(t_k + L·h), measured pose at t_k) and returns
u(k). Gauss-Seidel: the plant applies u(k) over [t_k, t_k+1). Jacobi: the plant applies
u(k−1), with u(−1) = ``controller.initial_output`` (6 × V_bias), i.e. one sample of delay
on u only. The co-simulation master is compared with this loop to 1e-12.

Recorded row k (every ``record_every``-th sample): t_k, r(t_k) (never the led one,
docs/interfaces.md §2), the true and measured pose at t_k, the voltages applied over
[t_k, t_k+1), the leg elongations at t_k, and the controller's status after step k when
it has ``.status`` (DMPC: solver_status, qp_iterations, bound_active).

The plant is reset to home with ``seed`` before step 0 when a seed is given; with
``seed=None`` it runs from whatever state it holds (e.g. a restored snapshot). The
controller is always reset.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..plant_model.conventions import COUPLINGS, GAUSS_SEIDEL, JACOBI
from .references import Reference

__all__ = ["LoopResult", "simulate", "open_loop"]


class Plant(Protocol):
    pose_true: np.ndarray
    pose_measured: np.ndarray
    leg_elongations: np.ndarray

    def reset(self, seed: int | None = None) -> None: ...
    def step(self, volts: np.ndarray, step_s: float) -> tuple[np.ndarray, np.ndarray]: ...


class Controller(Protocol):
    initial_output: np.ndarray

    def reset(self) -> None: ...
    def step(self, reference_pose: np.ndarray, measured_pose: np.ndarray) -> np.ndarray: ...


@dataclass
class LoopResult:
    """Recorded arrays of one run (SI, pose order); row k belongs to sample t_k."""

    t: np.ndarray
    reference: np.ndarray
    pose_true: np.ndarray
    pose_measured: np.ndarray
    volts: np.ndarray
    legs: np.ndarray
    solver_status: np.ndarray | None = None
    qp_iterations: np.ndarray | None = None
    bound_active: np.ndarray | None = None
    step_s: float = 0.0
    coupling: str = GAUSS_SEIDEL
    lead_samples: int = 0

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded arrays by name (what :func:`harness.metrics.score` reads)."""
        out = {k: getattr(self, k) for k in ("t", "reference", "pose_true", "pose_measured", "volts", "legs")}
        for k in ("solver_status", "qp_iterations", "bound_active"):
            if getattr(self, k) is not None:
                out[k] = getattr(self, k)
        return out


def _steps(duration_s: float, step_s: float) -> int:
    if not step_s > 0:
        raise ValueError(f"step_s must be > 0, got {step_s!r}")
    n = round(duration_s / step_s)
    if n < 1:
        raise ValueError(f"duration_s={duration_s!r} holds no step of {step_s!r} s")
    return n


def _status_fields(status: Any) -> tuple[int, int, bool]:
    """(solver_status, qp_iterations, bound_active) from an object, mapping or tuple."""
    if isinstance(status, Mapping):
        return int(status["solver_status"]), int(status["qp_iterations"]), bool(status["bound_active"])
    if isinstance(status, tuple | list):
        return int(status[0]), int(status[1]), bool(status[2])
    return int(status.solver_status), int(status.qp_iterations), bool(status.bound_active)


def _buffers(n_rec: int, with_status: bool) -> dict[str, np.ndarray]:
    buf = {k: np.empty((n_rec, 6)) for k in ("reference", "pose_true", "pose_measured", "volts", "legs")}
    if with_status:
        buf["solver_status"] = np.zeros(n_rec, dtype=np.int64)
        buf["qp_iterations"] = np.zeros(n_rec, dtype=np.int64)
        buf["bound_active"] = np.zeros(n_rec, dtype=bool)
    return buf


def simulate(
    plant: Plant,
    controller: Controller,
    reference: Reference,
    duration_s: float,
    step_s: float,
    coupling: str = GAUSS_SEIDEL,
    lead_samples: int = 0,
    seed: int | None = None,
    record_every: int = 1,
) -> LoopResult:
    """Run the closed loop for N = round(duration_s / step_s) samples (docs/interfaces.md §1)."""
    if coupling not in COUPLINGS:
        raise ValueError(f"coupling must be one of {COUPLINGS}, got {coupling!r}")
    if lead_samples < 0 or int(lead_samples) != lead_samples:
        raise ValueError(f"lead_samples must be a non-negative integer, got {lead_samples!r}")
    if record_every < 1 or int(record_every) != record_every:
        raise ValueError(f"record_every must be a positive integer, got {record_every!r}")
    n = _steps(duration_s, step_s)
    k_all = np.arange(n, dtype=np.int64)
    r_fed = reference.sample((k_all + int(lead_samples)) * step_s)  # what the controller reads
    k_rec = k_all[::record_every]
    t_rec = k_rec * step_s
    with_status = hasattr(controller, "status")
    buf = _buffers(k_rec.size, with_status)
    buf_ref = buf["reference"]
    buf_ref[:] = reference.sample(t_rec)

    if seed is not None:
        plant.reset(seed)
    controller.reset()
    jacobi = coupling == JACOBI
    u_prev = np.array(controller.initial_output, dtype=float).reshape(6)
    u_now = np.empty(6)
    row = 0
    for k in range(n):
        u_now[:] = controller.step(r_fed[k], plant.pose_measured)
        applied = u_prev if jacobi else u_now
        if k % record_every == 0:
            buf["pose_true"][row] = plant.pose_true
            buf["pose_measured"][row] = plant.pose_measured
            buf["legs"][row] = plant.leg_elongations
            buf["volts"][row] = applied
            if with_status:
                s, it, b = _status_fields(controller.status)
                buf["solver_status"][row], buf["qp_iterations"][row], buf["bound_active"][row] = s, it, b
            row += 1
        plant.step(applied, step_s)
        if jacobi:
            u_prev, u_now = u_now, u_prev
    return LoopResult(
        t=t_rec,
        step_s=float(step_s),
        coupling=coupling,
        lead_samples=int(lead_samples),
        **{k: v for k, v in buf.items()},
    )


def open_loop(
    plant: Plant,
    volts_schedule: np.ndarray | Callable[[np.ndarray], np.ndarray] | Reference,
    duration_s: float,
    step_s: float,
    seed: int | None = None,
    record_every: int = 1,
    reference: Reference | None = None,
) -> LoopResult:
    """Drive the legs with given voltages (E2, docs/model.md §6): no controller.

    ``volts_schedule``: an (N, 6) array (row k applied over [t_k, t_k+1)), a vectorised
    function of the times t_k, or a :class:`Reference` with an open-loop schedule (E2),
    which is then also the recorded reference unless ``reference`` is given.
    """
    if record_every < 1 or int(record_every) != record_every:
        raise ValueError(f"record_every must be a positive integer, got {record_every!r}")
    n = _steps(duration_s, step_s)
    t_all = np.arange(n, dtype=np.int64) * step_s
    if isinstance(volts_schedule, Reference):
        reference = reference if reference is not None else volts_schedule
        volts = volts_schedule.sample_volts(t_all)
    elif callable(volts_schedule):
        volts = np.asarray(volts_schedule(t_all), dtype=float).reshape(n, 6)
    else:
        volts = np.asarray(volts_schedule, dtype=float)
        if volts.shape != (n, 6):
            raise ValueError(f"volts_schedule must have shape ({n}, 6), got {volts.shape}")
    t_rec = t_all[::record_every]
    buf = _buffers(t_rec.size, False)
    buf["reference"][:] = reference.sample(t_rec) if reference is not None else np.nan
    buf["volts"][:] = volts[::record_every]
    if seed is not None:
        plant.reset(seed)
    row = 0
    for k in range(n):
        if k % record_every == 0:
            buf["pose_true"][row] = plant.pose_true
            buf["pose_measured"][row] = plant.pose_measured
            buf["legs"][row] = plant.leg_elongations
            row += 1
        plant.step(volts[k], step_s)
    return LoopResult(t=t_rec, step_s=float(step_s), coupling="open-loop", **buf)
