"""The simulated stage: amplifiers → Bouc-Wen PEAs → creep → linear dynamics → sensors.

Spec docs/model.md §2 (eq 11 about home), §4 (realism); docs/interfaces.md §1 (any positive step,
sub-steps of at most ``max_substep_s``), §4 (seeds).

Per leg the linear structure is driven by the voltage-equivalent deviation from home

    u_i = κ [(V_i − V_b) − (h_i − h_0)]     (hysteresis on; κ, h_0 from :mod:`bouc_wen`)
    u_i = V_i − V_b                           (hysteresis off)

passed through the creep operator ``1 + Σ w_j/(τ_j s + 1)`` (creep on), with V_i the
amplifier's output. ``step(volts, step_s)`` applies ``volts`` (held) over
[t, t + step_s): the step is cut into ``n = ceil(step_s / max_substep_s)`` equal
sub-steps (one when step_s ≤ max_substep_s). In each sub-step:

1. amplifier on: low-pass, slew limit, clip (:mod:`amplifier`) give the PEA voltage at
   the sub-step's end; the voltage moves monotonically from its start value, and
   Bouc-Wen is advanced exactly along that path. Amplifier off: the clipped command
   holds over the whole step, so V (and h) jump at the step's start.
2. **Drive convention**: the drive held over the sub-step is the average of u at the
   sub-step's start and at its end (u evaluated with the PEA voltage and h at each
   instant: a trapezoid on the ramp). With the amplifier off both are the post-jump value,
   so the drive is the held command's u, exactly.
3. the structure and the creep lags (one LTI block, :func:`creep.creep_state_space`) are
   advanced by the exact ZOH of that held drive: one matrix-vector product with the
   fused ``[Ad | Bd]`` (with creep off the ZOH is ``StageDynamics.discrete(dt)``).

The sensor sample at the step's end (misalignment, noise, quantiser: :mod:`sensors`) is
fused into the last sub-step's product as six extra rows. The noise is one sample of six
normals per step (σ per output sample whatever the step), taken in order from the plant's
seeded generator through a ring of ``NOISE_BLOCK`` samples filled once at reset: each
step takes the next row and refills it with the next six draws, so every step draws
the same six normals' worth (no block refill every NOISE_BLOCK steps, docs/worst-case.md
§3) and the rows come out in the stream's order (the ring and its index are part of the
snapshot).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .amplifier import Amplifier
from .bouc_wen import BoucWenCoefficients, advance_h, initial_state, loop_gain
from .conventions import POSE_AXES
from .creep import with_creep
from .dynamics import StageDynamics, zoh
from .kinematics import leg_matrix
from .parameters import StageParameters
from .sensors import Sensors

__all__ = ["StagePlant", "substep_count"]

_CACHE_MAX = 64
NOISE_BLOCK = 256
# The most internal sub-steps one step may take (docs/interfaces.md §1): bounded work per call.
MAX_SUBSTEPS_PER_STEP = 1_000_000


_MASK64 = (1 << 64) - 1


def _pcg64_words(state: dict[str, Any]) -> np.ndarray:
    """numpy's PCG64 state as six uint64 words: state hi/lo, inc hi/lo, has_uint32, uinteger."""
    st, inc = int(state["state"]["state"]), int(state["state"]["inc"])
    words = (st >> 64, st & _MASK64, inc >> 64, inc & _MASK64, state["has_uint32"], state["uinteger"])
    return np.array(words, dtype=np.uint64)


def _pcg64_state(words: Any) -> dict[str, Any]:
    """The inverse of :func:`_pcg64_words`."""
    w = [int(x) for x in np.asarray(words, dtype=np.uint64)]
    return {
        "bit_generator": "PCG64",
        "state": {"state": (w[0] << 64) | w[1], "inc": (w[2] << 64) | w[3]},
        "has_uint32": w[4],
        "uinteger": w[5],
    }


def substep_count(step_s: float, max_substep_s: float) -> int:
    """Internal sub-steps of one step: ``ceil(step_s / max_substep_s)``, at least 1 (docs/interfaces.md §1)."""
    n_float = step_s / max_substep_s * (1.0 - 1e-12)
    if n_float > MAX_SUBSTEPS_PER_STEP:
        raise ValueError(
            f"a step of {step_s!r} s needs {math.ceil(n_float):.3g} sub-steps of max_substep_s = "
            f"{max_substep_s!r} s, more than the limit of {MAX_SUBSTEPS_PER_STEP} per step"
        )
    return max(1, math.ceil(n_float))


class _StepPlan:
    """Everything a step of one length needs, precomputed (sub-steps, fused matrices)."""

    __slots__ = ("n", "dt", "F", "F_out", "a", "ds")

    def __init__(self, n: int, dt: float, F: np.ndarray, F_out: np.ndarray, a: float, ds: tuple[float, ...]):
        self.n, self.dt, self.F, self.F_out, self.a, self.ds = n, dt, F, F_out, a, ds


class _Buffer:
    """``z = [x (ns); u (6); n (6)]`` and its views (a product's output lands in [x; u])."""

    __slots__ = ("z", "zs", "zx", "zu", "zn", "q")

    def __init__(self, ns: int) -> None:
        self.z = np.zeros(ns + 12)
        self.zs = self.z[: ns + 6]
        self.zx = self.z[:ns]
        self.zu = self.z[ns : ns + 6]
        self.zn = self.z[ns + 6 :]
        self.q = self.z[:6]


class StagePlant:
    """The stage as a real one behaves (docs/model.md §4), seeded (docs/interfaces.md §4).

    ``step(volts, step_s) -> (q_true, q_meas)``; ``pose_true``, ``pose_measured``,
    ``leg_elongations`` at the current time; ``snapshot()`` / ``restore()``;
    ``reset(seed=None)``. Before the first step the outputs are home (0) and its
    measurement at t0.
    """

    def __init__(self, params: StageParameters, seed: int = 0) -> None:
        self.params = p = params
        self.dynamics = StageDynamics(p, with_peas=True)
        self.T = leg_matrix(p)
        self._pose_legs = np.vstack([np.eye(6), self.T])  # [q; T q] in one product (outputs())
        self._out_buf = np.empty(18)
        self.sensors = Sensors(p)
        act, on = p.actuator, p.realism
        self.v_min, self.v_max, self.v_bias = float(act.V_min), float(act.V_max), float(act.V_bias)
        self.hysteresis, self.creep, self.amplifier = bool(on.hysteresis), bool(on.creep), bool(on.amplifier)
        self.bw = BoucWenCoefficients.from_params(p)
        if self.hysteresis:
            self.kappa = loop_gain(self.bw, self.v_min, self.v_max)
            self.h0 = initial_state(self.bw, self.v_min, self.v_bias)
        else:
            self.kappa, self.h0 = 1.0, 0.0
        self.amp = Amplifier(p)
        # continuous LTI block: structure (12) + creep lags (6·n_lags), input: drive u (6)
        A_c, B_c = self.dynamics.continuous
        self._A, self._B = with_creep(A_c, B_c, p) if self.creep else (A_c, B_c)
        self.n_states = self._A.shape[0]
        self._noise = bool(on.noise)
        self._plans: dict[float, _StepPlan] = {}
        self._check_discrete_model()
        self.seed = int(seed)
        self.reset(seed)

    def _check_discrete_model(self) -> None:
        """The model discretised at ``max_substep_s`` must be finite and stable (spectral radius < 1)."""
        F = self._plan(float(self.params.realism.max_substep_s)).F
        ns = self.n_states
        radius = float(np.max(np.abs(np.linalg.eigvals(F[:, :ns])))) if np.isfinite(F).all() else math.nan
        if not radius < 1.0:
            raise ValueError(
                f"the discretised plant is {'not finite' if math.isnan(radius) else 'unstable'} "
                f"(spectral radius {radius:.6g} at a sub-step of {self.params.realism.max_substep_s} s)"
            )

    def non_finite(self) -> str | None:
        """The first non-finite quantity of the state or the outputs, named, or None."""
        names = [f"{a} (true pose)" for a in POSE_AXES] + [f"{a}_meas (measured pose)" for a in POSE_AXES]
        values = list(self.pose_true) + list(self._meas)
        names += [f"internal state {i}" for i in range(self.n_states)] + [f"h_{i + 1}" for i in range(6)]
        values += list(self._bufs[self._cur].zx) + list(self._h)
        for name, value in zip(names, values, strict=True):
            if not math.isfinite(value):
                return f"{name} = {float(value)!r}"
        return None

    # ---------------------------------------------------------------- set-up
    def _zoh(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        if not self.creep:
            m = self.dynamics.discrete(dt)
            return m.Ad, m.Bd
        return zoh(self._A, self._B, dt)

    def _plan(self, step_s: float) -> _StepPlan:
        plan = self._plans.get(step_s)
        if plan is not None:
            return plan
        if not (step_s > 0 and math.isfinite(step_s)):
            raise ValueError(f"step_s must be a finite positive number, got {step_s!r}")
        n_sub = substep_count(step_s, self.params.realism.max_substep_s)
        dt = step_s / n_sub
        Ad, Bd = self._zoh(dt)
        ns = self.n_states
        F = np.ascontiguousarray(np.hstack([Ad, Bd]))  # ns × (ns + 6)
        meas_rows, noise_cols = self.sensors.plan_rows(F[:6])  # the sample at the sub-step's end
        F_out = np.zeros((ns + 6, ns + 12))
        F_out[:ns, : ns + 6] = F
        F_out[ns:, : ns + 6] = meas_rows
        F_out[ns:, ns + 6 :] = noise_cols
        a, ds = self.amp.coefficients(dt)
        plan = _StepPlan(n_sub, dt, F, np.ascontiguousarray(F_out), a, ds)
        if len(self._plans) >= _CACHE_MAX:
            self._plans.clear()
        self._plans[step_s] = plan
        return plan

    # ---------------------------------------------------------------- state
    def reset(self, seed: int | None = None) -> None:
        """Back to home at t = 0 (every PEA at V_b, h = h_0, creep settled); draws the t0 sample."""
        if seed is not None:
            self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self._nblock = np.zeros((NOISE_BLOCK, 6))
        self._nk = NOISE_BLOCK  # next unused row (block empty)
        # two buffers [state; drive u; noise normals], swapped every product (np.dot(..., out=))
        self._bufs = (_Buffer(self.n_states), _Buffer(self.n_states))
        self._cur = 0
        vb = self.v_bias
        self._lp = [vb] * 6
        self._v = [vb] * 6
        self._h = [self.h0] * 6
        self._u = [0.0] * 6
        self.time = 0.0
        y = np.zeros(6)  # (I + E) q at home
        if self._noise:
            y = y + self.sensors.sigma * self._next_noise()
        self._meas = self.sensors.quantise(y * self.sensors.scale)

    def _next_noise(self) -> np.ndarray:
        """The next six normals of the stream: ring row ``_nk``, refilled after use (module docstring)."""
        k = self._nk
        if k == NOISE_BLOCK:  # empty: the first sample after a reset
            self.rng.standard_normal(out=self._nblock)
            k = 0
        row = self._nblock[k]
        n = row.copy()
        self.rng.standard_normal(out=row)
        self._nk = (k + 1) % NOISE_BLOCK
        return n

    def snapshot(self) -> dict[str, Any]:
        """Deep copy of every state (structure + creep, h, amplifier, noise stream, measurement, time)."""
        return {
            "n_states": self.n_states,
            "seed": self.seed,
            "x": self._bufs[self._cur].zx.copy(),
            "lp": list(self._lp),
            "v": list(self._v),
            "h": list(self._h),
            "u": list(self._u),
            "time": self.time,
            "meas": self._meas.copy(),
            "rng": _pcg64_words(self.rng.bit_generator.state),
            "noise_block": self._nblock.copy(),
            "noise_index": self._nk,
        }

    def check_snapshot(self, snap: dict[str, Any]) -> None:
        """Refuse a snapshot this plant cannot continue from (docs/interfaces.md §5), before anything changes."""
        if snap.get("n_states") != self.n_states:
            raise ValueError(
                f"snapshot has {snap.get('n_states')!r} linear states, this plant {self.n_states} "
                "(different realism switches?)"
            )
        k = int(snap["noise_index"])
        if not 0 <= k <= NOISE_BLOCK:  # the next unused row of the noise block (NOISE_BLOCK: empty)
            raise ValueError(f"plant state: noise_index must lie in 0 … {NOISE_BLOCK}, got {k}")

    def restore(self, snap: dict[str, Any]) -> None:
        """Restore a :meth:`snapshot` (also one taken from another instance of the same parameters)."""
        self.check_snapshot(snap)
        self.seed = int(snap["seed"])
        for b in self._bufs:
            b.z[:] = 0.0
        self._cur = 0
        self._bufs[0].zx[...] = snap["x"]
        self._lp = [float(v) for v in snap["lp"]]
        self._v = [float(v) for v in snap["v"]]
        self._h = [float(v) for v in snap["h"]]
        self._u = [float(v) for v in snap["u"]]
        self.time = float(snap["time"])
        self._meas = np.array(snap["meas"], dtype=float)
        self.rng = np.random.default_rng()
        self.rng.bit_generator.state = _pcg64_state(snap["rng"])
        self._nblock = np.array(snap["noise_block"], dtype=float)
        self._nk = int(snap["noise_index"])

    # ---------------------------------------------------------------- outputs
    @property
    def pose_true(self) -> np.ndarray:
        """True pose q = [x, y, α, θx, θy, z] about home (the structure's states)."""
        return self._bufs[self._cur].q.copy()

    @property
    def pose_measured(self) -> np.ndarray:
        """The sensors' sample of the pose at the current time."""
        return self._meas.copy()

    @property
    def leg_elongations(self) -> np.ndarray:
        """Leg elongations δ = T q (docs/model.md §1)."""
        return np.dot(self._pose_legs, self._bufs[self._cur].q)[6:]  # the product outputs() uses

    def outputs(self) -> list[float]:
        """Measured pose, true pose and leg elongations as 18 Python floats (the FMU's outputs)."""
        out = self._out_buf
        out[:6] = self._meas
        np.dot(self._pose_legs, self._bufs[self._cur].q, out=out[6:])  # [q; T q]
        return out.tolist()

    @property
    def pea_voltages(self) -> np.ndarray:
        """The amplifiers' output voltages (V) at the current time."""
        return np.array(self._v)

    @property
    def hysteresis_state(self) -> np.ndarray:
        """Bouc-Wen h per leg (V)."""
        return np.array(self._h)

    # ---------------------------------------------------------------- step
    @staticmethod
    def _check_volts(volts: list[float]) -> None:
        if len(volts) != 6:
            raise ValueError(f"expected 6 leg voltages, got {len(volts)}")
        for i, v in enumerate(volts):
            if not math.isfinite(v):
                raise ValueError(f"leg {i + 1} voltage is not finite: {v!r}")

    def step(self, volts: Sequence[float] | np.ndarray, step_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Apply ``volts`` (six, held) over [t, t + step_s); returns (q_true, q_meas) at t + step_s."""
        if type(volts) is list:  # the FMU's hot path hands a list of floats: read it as is
            cmd = volts
        else:
            cmd = volts.tolist() if isinstance(volts, np.ndarray) else [float(v) for v in volts]
        if len(cmd) != 6:
            self._check_volts(cmd)
        s = cmd[0] + cmd[1] + cmd[2] + cmd[3] + cmd[4] + cmd[5]
        if s - s != 0.0:  # NaN or ±inf somewhere (or an overflowing sum): find and name the leg
            self._check_volts(cmd)
        plan = self._plans.get(step_s)
        if plan is None:
            plan = self._plan(step_s)
        if self.amplifier:
            self._substeps_amplified(plan, cmd)
        else:
            self._substeps_held(plan, cmd)
        meas = self._sample(plan)
        self.time += step_s
        return self._bufs[self._cur].q.copy(), meas.copy()

    def _substeps_held(self, plan: _StepPlan, cmd: list[float]) -> None:
        """Amplifier off: the clipped command holds over the whole step (V and h jump at its start)."""
        lo, hi, vb, hyst, kappa, h0, bw = (
            self.v_min,
            self.v_max,
            self.v_bias,
            self.hysteresis,
            self.kappa,
            self.h0,
            self.bw,
        )
        lp, vv, hh, uu = self._lp, self._v, self._h, self._u
        for i in range(6):
            v1 = cmd[i]
            if v1 < lo:  # the command is clipped to the amplifier's input range
                v1 = lo
            elif v1 > hi:
                v1 = hi
            if hyst:
                h = advance_h(hh[i], v1 - vv[i], bw)
                hh[i] = h
                uu[i] = kappa * ((v1 - vb) - (h - h0))
            else:
                uu[i] = v1 - vb
            vv[i] = lp[i] = v1
        bufs, cur, F = self._bufs, self._cur, plan.F
        for _ in range(plan.n - 1):
            b = bufs[cur]
            b.zu[...] = uu
            cur ^= 1
            np.dot(F, b.zs, out=bufs[cur].zx)
        bufs[cur].zu[...] = uu
        self._cur = cur

    def _substeps_amplified(self, plan: _StepPlan, cmd: list[float]) -> None:
        """Per sub-step: the amplifier law with the plan's coefficients (:mod:`.amplifier`: low-pass,
        slew limit, clip; the voltage moves monotonically), Bouc-Wen along it, the trapezoid drive,
        the fused ZOH product (all but the last sub-step's, which :meth:`_sample` does)."""
        lo, hi, vb, a, ds = self.v_min, self.v_max, self.v_bias, plan.a, plan.ds
        hyst, kappa, h0, bw = self.hysteresis, self.kappa, self.h0, self.bw
        lp, vv, hh, uu = self._lp, self._v, self._h, self._u
        bufs, cur, F = self._bufs, self._cur, plan.F
        drive = [0.0] * 6
        last = plan.n - 1
        for k in range(plan.n):
            for i in range(6):
                c = cmd[i]
                if c < lo:  # the command is clipped to the amplifier's input range first
                    c = lo
                elif c > hi:
                    c = hi
                target = c + (lp[i] - c) * a  # low-pass, exact for the held command
                lp[i] = target
                v0 = vv[i]
                d = ds[i]
                dv = target - v0
                if dv > d:  # slew limit
                    dv = d
                elif dv < -d:
                    dv = -d
                v1 = v0 + dv
                if v1 < lo:  # clip (a no-op for a clipped command; kept as the spec's last stage)
                    v1 = lo
                elif v1 > hi:
                    v1 = hi
                vv[i] = v1
                if hyst:
                    h = advance_h(hh[i], v1 - v0, bw)
                    hh[i] = h
                    un = kappa * ((v1 - vb) - (h - h0))
                else:
                    un = v1 - vb
                drive[i] = 0.5 * (uu[i] + un)  # drive held over the sub-step: start/end average
                uu[i] = un
            b = bufs[cur]
            b.zu[...] = drive
            if k < last:
                cur ^= 1
                np.dot(F, b.zs, out=bufs[cur].zx)
        self._cur = cur

    def _sample(self, plan: _StepPlan) -> np.ndarray:
        """The last sub-step's product with the sensors' rows fused in: the state at the step's end
        and its measured sample (misalignment, one noise sample, the quantiser: :mod:`.sensors`)."""
        b = self._bufs[self._cur]
        if self._noise:
            b.zn[...] = self._next_noise()
        self._cur ^= 1
        nb = self._bufs[self._cur]
        np.dot(plan.F_out, b.z, out=nb.zs)  # [x at t + step_s; the scaled measurement in the u slot]
        self._meas = self.sensors.quantise(nb.zu)
        return self._meas
