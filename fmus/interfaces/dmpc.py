"""The DMPC FMU's interface (docs/model.md §5, eqs 15-20; docs/interfaces.md §1, §2, §5)."""

from __future__ import annotations

from ...controller.learning import LEARN_M_MAX
from ...plant_model.conventions import PREVIEW_MAX
from .controller_signals import CONTROLLER_C, DESIGN, PLANT_C, SIGNALS
from .spec import Context, Interface, Variable


def _defaults(ctx: Context):
    from ...controller.defaults import DMPCDefaults

    return DMPCDefaults.of(ctx.params)


def _tracking(ctx: Context):
    from ...controller.defaults import TrackingDefaults

    return TrackingDefaults.of(ctx.params)


INTERFACE = Interface(
    name="DMPC",
    description="Discrete-time MPC of the 6-DOF stage (OSQP for constrained steps), Kalman observer",
    members=(
        *DESIGN,
        Variable(
            "Np",
            "Integer",
            "parameter",
            lambda c: _defaults(c).Np,
            "prediction horizon",
            minimum=1,
            maximum=PREVIEW_MAX,
        ),
        Variable("Nc", "Integer", "parameter", lambda c: _defaults(c).Nc, "control horizon", minimum=1, maximum=40),
        Variable("r_w", "Real", "parameter", lambda c: _defaults(c).r_w, "move weight r_w (µm/V scaling)", minimum=0.0),
        Variable("u_min", "Real", "parameter", lambda c: c.params.actuator.V_min, "lower voltage bound", unit="V"),
        Variable("u_max", "Real", "parameter", lambda c: c.params.actuator.V_max, "upper voltage bound", unit="V"),
        Variable(
            "du_max_in",
            "Real",
            "parameter",
            lambda c: _defaults(c).du_max_in,
            "|Δu| bound per sample, legs 1-3",
            unit="V",
            minimum=0.0,
        ),
        Variable(
            "du_max_out",
            "Real",
            "parameter",
            lambda c: _defaults(c).du_max_out,
            "|Δu| bound per sample, legs 4-6",
            unit="V",
            minimum=0.0,
        ),
        Variable(
            "preview_samples",
            "Integer",
            "parameter",
            0,
            "reference preview L: the source must run L samples ahead (docs/interfaces.md §2)",
            minimum=0,
            maximum=PREVIEW_MAX,
        ),
        *SIGNALS,
        Variable(
            "solver_status",
            "Integer",
            "output",
            0,
            "0 fast path, 1 OSQP solved, 2 iteration budget qp_max_iter exhausted: the last iterate's "
            "first move, clipped to the bounds (docs/worst-case.md §2), 3 failed (u held)",
        ),
        Variable("qp_iterations", "Integer", "output", 0, "OSQP iterations of this step"),
        Variable("bound_active", "Boolean", "output", False, "a bound shaped this step's move"),
        Variable(
            "qp_max_iter",
            "Integer",
            "parameter",
            lambda c: _defaults(c).qp_max_iter,
            "OSQP iteration budget per step: the step's worst case (docs/worst-case.md §2)",
            minimum=1,
        ),
        Variable(
            "learning_period",
            "Integer",
            "parameter",
            0,
            "learning across periods: the reference's period in samples (0 = off; at most learning_period_max)",
            minimum=0,
        ),
        Variable(
            "learning_gain",
            "Real",
            "parameter",
            lambda c: _tracking(c).learning_gain,
            "learning gain, 0 < γ < 2",
            minimum=0.0,
            maximum=2.0,
        ),
        Variable(
            "learning_q_halfwidth",
            "Integer",
            "parameter",
            lambda c: _tracking(c).learning_q_halfwidth,
            "half-width of the learning's zero-phase Q filter, samples",
            minimum=0,
            maximum=LEARN_M_MAX,
        ),
    ),
    variable_step=False,
    adapter=("controllers", "DMPC"),
    model_file="s6d_dmpc_fmu.c",
    algorithms=(CONTROLLER_C / "s6d_dmpc.c", CONTROLLER_C / "s6d_dmpc_osqp.c", PLANT_C / "s6d_linalg.c"),
)
