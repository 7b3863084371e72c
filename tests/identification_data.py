"""Synthetic stages for the identification tests: a perturbed truth, recorded like a real stage.

The truth is the shipped parameter file with the identifiable stiffnesses and ζ moved by up
to ±20 %, the Bouc-Wen entries by up to ±30 %, the gains by up to ±5 % and the two fast
creep weights by up to ±30 % (seeded). Its plant runs with every realism effect on (noise,
quantisation, misalignment, hysteresis, creep, amplifier) and an input delay of
``DELAY`` samples between the recorded command and the plant (a HIL link's), like a real
stage behind a real-time target.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stage6dof.plant_model.conventions import POSE_MEAS, VOLTAGES
from stage6dof.plant_model.parameters import StageParameters, load_parameters
from stage6dof.plant_model.plant import StagePlant

DELAY = 1
HEADER = ",".join(("time", *VOLTAGES, *POSE_MEAS))


def perturbed_truth(seed: int = 11) -> StageParameters:
    prior = load_parameters()
    v = prior.value_dict()
    rng = np.random.default_rng(seed)

    def moved(name: str, span: float) -> float:
        return v[name] * (1.0 + rng.choice([-1.0, 1.0]) * rng.uniform(0.5 * span, span))

    w = list(v["creep_weight"])
    w[0], w[1] = (x * (1.0 + rng.uniform(-0.3, 0.3)) for x in w[:2])
    return prior.with_values(
        k_t=moved("k_t", 0.2),
        k_c_in=moved("k_c_in", 0.2),
        k_c_out=moved("k_c_out", 0.2),
        zeta=moved("zeta", 0.2),
        bw_alpha=moved("bw_alpha", 0.3),
        bw_beta=moved("bw_beta", 0.3),
        bw_gamma=moved("bw_gamma", 0.3),
        k_amp=tuple(k * (1.0 + rng.uniform(-0.05, 0.05)) for k in v["k_amp"]),
        creep_weight=tuple(w),
    )


class DelayedPlant:
    """A plant whose input arrives ``delay`` samples after the command (the controller's view)."""

    def __init__(self, plant: StagePlant, delay: int = DELAY) -> None:
        self.plant, self.delay = plant, delay
        self._queue: list[np.ndarray] = []

    def reset(self, seed: int | None = None) -> None:
        self.plant.reset(seed)
        self._queue = [np.full(6, self.plant.v_bias)] * self.delay

    @property
    def pose_true(self) -> np.ndarray:
        return self.plant.pose_true

    @property
    def pose_measured(self) -> np.ndarray:
        return self.plant.pose_measured

    @property
    def leg_elongations(self) -> np.ndarray:
        return self.plant.leg_elongations

    def step(self, volts, step_s: float):
        self._queue.append(np.array(volts, dtype=float))
        return self.plant.step(self._queue.pop(0), step_s)


def record(params: StageParameters, volts: np.ndarray, step_s: float, seed: int, delay: int = DELAY) -> np.ndarray:
    """The measured pose (row k at t_k) for the commands ``volts`` (row k over [t_k, t_k+1))."""
    plant = DelayedPlant(StagePlant(params, seed=seed), delay)
    plant.reset(seed)
    out = np.empty_like(volts)
    for k, v in enumerate(volts.tolist()):
        out[k] = plant.pose_measured
        plant.step(v, step_s)
    return out


def write_record(path: Path, step_s: float, volts: np.ndarray, pose: np.ndarray) -> Path:
    t = np.arange(len(volts)) * step_s
    np.savetxt(path, np.column_stack([t, volts, pose]), delimiter=",", header=HEADER, comments="", fmt="%.17g")
    return path


def fit_synthetic_stage(out: Path):
    """Record the truth's multisine and steps runs into ``out`` and fit them with ``stage6dof model fit``."""
    import json
    from types import SimpleNamespace

    from stage6dof.harness.cli import main
    from stage6dof.plant_model.excitation import design_excitation

    prior, truth = load_parameters(), perturbed_truth()
    h = prior.value_dict()["sample_time"]
    runs = {
        "multisine": design_excitation(prior, "multisine", duration=0.6, seed=1),
        "steps": design_excitation(prior, "steps", duration=3.6),
    }
    files = [
        write_record(out / f"{name}.csv", h, e.volts, record(truth, e.volts, h, seed=seed))
        for seed, (name, e) in enumerate(runs.items(), start=3)
    ]
    rc = main(["model", "fit", *map(str, files), "--out", str(out / "my-stage.toml"), "--quiet"])
    if rc != 0:
        raise RuntimeError(f"stage6dof model fit failed with exit status {rc}")
    summary = json.loads((out / "fit-summary.json").read_text(encoding="utf-8"))
    fitted = load_parameters(out / "my-stage.toml")
    return SimpleNamespace(
        out=out, file=out / "my-stage.toml", prior=prior, truth=truth, fitted=fitted, summary=summary
    )
