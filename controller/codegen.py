"""Generated C sources of the native DMPC, the C twin of :class:`controller.dmpc.DMPC`.

Spec docs/model.md §5 (design model, eqs 15-20, observer, constraints); docs/interfaces.md §2
(preview), §3 (``output_scale``), §5 (solver_status codes, FMU state).

At build time this module computes the design with the Python library and writes

- ``s6d_dmpc_config.h``: dimensions and compile-time maxima (Np, Nc, the largest preview
  L_max, loop_delay_samples), the runtime defaults (r_w, bounds, preview), V_bias and the
  size of the per-instance OSQP memory; included by ``controller/c/s6d_dmpc.h``;
- ``s6d_dmpc_data.h``: ``static const`` tables — the observer (M_ξ, M_u, L·sT), C_m, the
  leg transform sT (``output_scale`` · T), the prediction matrices F and Φ, ΦᵀΦ as numpy
  computes it (so P = 2(ΦᵀΦ + r_w I) is the Python's bit for bit) and A's values;
  included by ``s6d_dmpc.c`` only;
- ``osqp/``: OSQP 1.1.3's embedded C of the DMPC's move QP, ``codegen(parameters=
  'matrices')`` (embedded mode 2), generated from a fresh, never-solved
  :class:`controller.qp.MoveQP` with the generation settings (r_w > 0 keeps P's diagonal in
  the sparsity pattern, docs/toolchain.md). Its globals are a template that every C instance
  deep-copies at initialisation (``controller/c/s6d_dmpc_osqp.c``).

Compile the OSQP library and workspace with :data:`OSQP_WARNING_FLAGS` (and
``-fvisibility=hidden``), our own sources with the project's full ``-Werror`` flags and
the OSQP include folders as ``-isystem``.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..plant_model.parameters import StageParameters
from .defaults import TrackingDefaults
from .dmpc import DMPC
from .learning import LEARN_M_MAX
from .settings import DMPCSettings

__all__ = [
    "C_DIR",
    "COMMON_DIR",
    "OSQP_PREFIX",
    "OSQP_WARNING_FLAGS",
    "DMPCDesign",
    "DMPCSources",
    "dmpc_design",
    "dmpc_config_header",
    "dmpc_data_header",
    "workspace_globals",
    "write_dmpc_sources",
]

C_DIR = Path(__file__).resolve().parent / "c"
COMMON_DIR = Path(__file__).resolve().parents[1] / "plant_model" / "c"
OSQP_PREFIX = "s6d_dmpc_ws_"  # the generated workspace's globals: s6d_dmpc_ws_solver, …
# docs/toolchain.md §10: what -Wall -Wextra -Werror needs on the generated library only.
OSQP_WARNING_FLAGS = (
    "-Wno-unused-parameter",
    "-Wno-unused-function",
    "-Wno-empty-body",
    "-Wno-parentheses",
    "-Wno-missing-field-initializers",
)

# Upper bounds (bytes) of the OSQP structs a workspace defines; s6d_dmpc_osqp.c checks
# sizeof(type) <= bound at compile time, so the arena size below is a true bound.
_STRUCT_BOUNDS = {
    "OSQPSolver": 64,
    "OSQPSettings": 320,
    "OSQPSolution": 64,
    "OSQPInfo": 256,
    "OSQPData": 64,
    "OSQPMatrix": 32,
    "OSQPCscMatrix": 64,
    "OSQPVectorf": 16,
    "OSQPVectori": 16,
    "qdldl_solver": 320,
    "OSQPScaling": 64,
    "OSQPWorkspace": 384,
}
_ARRAY_TYPES = ("OSQPFloat", "OSQPInt", "QDLDL_int", "QDLDL_bool", "QDLDL_float")
_ALIGN = 16  # every block of the arena starts on this boundary (s6d_dmpc_osqp.c uses the same)


@dataclass(frozen=True)
class DMPCDesign:
    """What the C twin needs from the Python design (one DMPC built with the generation settings)."""

    settings: DMPCSettings
    M_xi: np.ndarray
    M_u: np.ndarray
    xi_bias: np.ndarray
    L_q: np.ndarray
    C_m: np.ndarray
    sT: np.ndarray
    F: np.ndarray
    QPhi: np.ndarray
    PhiTQPhi: np.ndarray
    PhiTQPhi_full: np.ndarray
    Gi_sT: np.ndarray
    A_x: np.ndarray
    dmpc: DMPC
    learning_period_max: int

    @property
    def n_m(self) -> int:
        return self.C_m.shape[1]


@dataclass(frozen=True)
class DMPCSources:
    """The files :func:`write_dmpc_sources` wrote and what compiles them."""

    out_dir: Path
    config_header: Path
    data_header: Path
    osqp_dir: Path
    own_sources: tuple[Path, ...]
    osqp_sources: tuple[Path, ...]
    include_dirs: tuple[Path, ...]
    osqp_include_dirs: tuple[Path, ...]
    workspace: Path


def dmpc_design(params: StageParameters, settings: DMPCSettings | None = None) -> DMPCDesign:
    """The design of ``DMPC(params, settings)`` (defaults: the parameter file's).

    The tracking weights are fixed here (the weighted tables Q̄Φ, ΦᵀQ̄Φ, ΦᵀQ̄Φ_full,
    docs/tracking.md §2); the feedforward switch, the learning period, gain and Q-filter
    half-width are run-time settings whose defaults are these settings'.
    """
    st = settings if settings is not None else DMPCSettings.from_parameters(params)
    if st.force_qp:
        raise ValueError("generate with force_qp=False; force_qp is a runtime option of the C DMPC")
    if st.polish:
        # OSQP's embedded code has no polishing: the C twin could not reproduce the Python's solves
        raise ValueError("polish=True cannot be generated: OSQP's embedded C compiles polishing out")
    d = DMPC(params, st)
    kf, trk = d.observer, d.tracking
    n_max = TrackingDefaults.of(params).learning_period_max
    if st.learning_period > n_max:
        raise ValueError(f"learning_period = {st.learning_period} exceeds learning_period_max = {n_max}")
    sT = d.legs.matrix
    A_x = np.asarray(sp.csc_matrix(d.qp.A).data, dtype=float)  # as MoveQP handed it to OSQP
    return DMPCDesign(
        settings=st,
        M_xi=kf.M_xi,
        M_u=kf.M_u,
        xi_bias=-kf.M_u @ np.full(6, st.V_bias),
        L_q=kf.L @ sT,
        C_m=d.design.C,
        sT=sT,
        F=d.F,
        QPhi=trk.QPhi,
        PhiTQPhi=trk.PhiTQPhi,
        PhiTQPhi_full=trk.PhiTQPhi_full,
        Gi_sT=trk.Gi_sT,
        A_x=A_x,
        dmpc=d,
        learning_period_max=n_max,
    )


# ------------------------------------------------------------------------ C text helpers
def _num(x: float) -> str:
    v = float(x)
    if not np.isfinite(v):
        raise ValueError(f"non-finite design value {v!r}")
    return repr(v)


def _row(v: np.ndarray, indent: str, per_line: int = 4) -> str:
    flat = [_num(x) for x in v]
    return f",\n{indent}".join(", ".join(flat[i : i + per_line]) for i in range(0, len(flat), per_line))


def _array(name: str, a: np.ndarray) -> str:
    """A ``static const double`` table, one brace pair per row (1-D or 2-D, row-major)."""
    a = np.asarray(a, dtype=float)
    dims = "".join(f"[{n}]" for n in a.shape)
    if a.ndim == 1:
        return f"static const double {name}{dims} = {{\n    {_row(a, '    ')}\n}};\n"
    rows = ",\n".join(f"    {{{_row(r, '     ')}}}" for r in a)
    return f"static const double {name}{dims} = {{\n{rows}\n}};\n"


def _vec_macro(v) -> str:
    return "{" + ", ".join(_num(x) for x in v) + "}"


def _digest(design: DMPCDesign) -> str:
    h = hashlib.sha256()
    tables = (design.M_xi, design.M_u, design.xi_bias, design.L_q, design.C_m, design.sT, design.F, design.QPhi)
    for a in (*tables, design.PhiTQPhi, design.PhiTQPhi_full, design.Gi_sT, design.A_x):
        h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
    h.update(repr(design.settings).encode())
    return h.hexdigest()


# ------------------------------------------------------------------------ workspace.c
_DEF = re.compile(r"^([A-Za-z_]\w*)\s+([A-Za-z_]\w*)\s*(?:\[(\d+)\])?\s*(=|;)")


def workspace_globals(workspace_c: str) -> list[tuple[str, str, int]]:
    """Every global the generated ``workspace.c`` defines: (type, name, element count; 0 = a struct).

    Raises ValueError on a top-level definition of a type this generator does not know
    (a layout change in another OSQP version must fail here, not at run time).
    """
    out = []
    for line in workspace_c.splitlines():
        if not line or line[0] in " \t/*#}" or line.startswith("extern"):
            continue
        m = _DEF.match(line)
        if m is None:
            raise ValueError(f"unrecognised line in the generated workspace: {line!r}")
        typ, name, count = m.group(1), m.group(2), m.group(3)
        if count is not None:
            if typ not in _ARRAY_TYPES:
                raise ValueError(f"array {name!r} of unknown type {typ!r} in the generated workspace")
            out.append((typ, name, int(count)))
        else:
            if typ not in _STRUCT_BOUNDS:
                raise ValueError(f"struct {name!r} of unknown type {typ!r} in the generated workspace")
            out.append((typ, name, 0))
    if not any(t == "OSQPSolver" for t, _, _ in out):
        raise ValueError("the generated workspace defines no OSQPSolver")
    return out


def _arena_bytes(globals_: list[tuple[str, str, int]]) -> int:
    """An upper bound of the memory one deep copy of the workspace needs (8 bytes per element)."""
    total = 0
    for typ, _, count in globals_:
        size = 8 * count if count else _STRUCT_BOUNDS[typ]
        total += -(-size // _ALIGN) * _ALIGN
    return total


# ------------------------------------------------------------------------ headers
def dmpc_config_header(design: DMPCDesign, prefix: str = OSQP_PREFIX, arena_bytes: int = 0) -> str:
    """``s6d_dmpc_config.h``: dimensions, compile-time maxima, runtime defaults."""
    st = design.settings
    n_du = 6 * st.Nc
    nnz_p = n_du * (n_du + 1) // 2
    lines = [
        "/* Generated by controller.codegen.dmpc_config_header: do not edit.",
        " * The DMPC design's dimensions and compile-time maxima (docs/model.md §5). */",
        "#ifndef S6D_DMPC_CONFIG_H",
        "#define S6D_DMPC_CONFIG_H",
        "",
        f'#define S6D_DMPC_DESIGN_SHA256 "{_digest(design)}"',
        f"#define S6D_DMPC_SAMPLE_TIME {_num(st.sample_time)}",
        f"#define S6D_DMPC_NP {st.Np}",
        f"#define S6D_DMPC_NC {st.Nc}",
        f"#define S6D_DMPC_NDU {n_du}            /* 6 Nc: length of ΔU */",
        f"#define S6D_DMPC_NY {6 * st.Np}           /* 6 Np: predicted outputs */",
        f"#define S6D_DMPC_NM {design.n_m}            /* design-model states x_m */",
        f"#define S6D_DMPC_NXI {design.M_xi.shape[0]}           /* observer states [x_m; d] */",
        f"#define S6D_DMPC_NX {design.F.shape[1]}            /* augmented states [Δx_m; y] (eq 15) */",
        f"#define S6D_DMPC_L_MAX {st.preview_samples}         /* largest preview_samples */",
        f"#define S6D_DMPC_LOOP_DELAY_SAMPLES {st.loop_delay_samples}",
        f"#define S6D_DMPC_OUTPUT_SCALE {_num(st.output_scale)}",
        f"#define S6D_DMPC_V_BIAS {_num(st.V_bias)}",
        f"#define S6D_DMPC_DEFAULT_R_W {_num(st.r_w)}",
        f"#define S6D_DMPC_DEFAULT_U_MIN {_vec_macro(st.u_min)}",
        f"#define S6D_DMPC_DEFAULT_U_MAX {_vec_macro(st.u_max)}",
        f"#define S6D_DMPC_DEFAULT_DU_MAX {_vec_macro(st.du_max)}",
        f"#define S6D_DMPC_DEFAULT_PREVIEW {st.preview_samples}",
        f"#define S6D_DMPC_DEFAULT_MAX_ITER {st.max_iter}   /* OSQP iteration budget per step */",
        "",
        "/* tracking (docs/tracking.md): feedforward, learning across periods */",
        f"#define S6D_DMPC_DEFAULT_FEEDFORWARD {int(st.reference_feedforward)}",
        f"#define S6D_DMPC_DEFAULT_LEARNING_PERIOD {st.learning_period}",
        f"#define S6D_DMPC_DEFAULT_LEARNING_GAIN {_num(st.learning_gain)}",
        f"#define S6D_DMPC_DEFAULT_LEARNING_Q_HALFWIDTH {st.learning_q_halfwidth}",
        f"#define S6D_DMPC_LEARN_N_MAX {design.learning_period_max}   /* largest learning_period */",
        f"#define S6D_DMPC_LEARN_M_MAX {LEARN_M_MAX}   /* largest learning_q_halfwidth */",
        "",
        "/* OSQP: the generated template (embedded mode 2) and its settings */",
        f"#define S6D_DMPC_OSQP_TEMPLATE {prefix}solver",
        f'#define S6D_DMPC_OSQP_WORKSPACE_HEADER "{prefix}workspace.h"',
        f"#define S6D_DMPC_OSQP_GENERATED_R_W {_num(st.r_w)}",
        f"#define S6D_DMPC_OSQP_RHO {_num(st.rho)}",
        f"#define S6D_DMPC_OSQP_N {n_du}",
        f"#define S6D_DMPC_OSQP_M {2 * n_du}",
        f"#define S6D_DMPC_OSQP_P_NNZ_MAX {nnz_p}",
        f"#define S6D_DMPC_OSQP_A_NNZ {design.A_x.size}",
        f"#define S6D_DMPC_OSQP_ARENA_BYTES {arena_bytes}",
        f"#define S6D_DMPC_OSQP_ALIGN {_ALIGN}",
    ]
    lines += [f"#define S6D_DMPC_OSQP_SIZEOF_{t} {b}" for t, b in _STRUCT_BOUNDS.items()]
    lines += ["", "#endif /* S6D_DMPC_CONFIG_H */", ""]
    return "\n".join(lines)


def dmpc_data_header(design: DMPCDesign) -> str:
    """``s6d_dmpc_data.h``: the design's constant tables (row-major, SI in, µm inside)."""
    parts = [
        "/* Generated by controller.codegen.dmpc_data_header: do not edit.",
        " * Constant tables of the DMPC design (docs/model.md §5), computed by the Python",
        " * library (controller.dmpc.DMPC); included by s6d_dmpc.c only. */",
        "#ifndef S6D_DMPC_DATA_H",
        "#define S6D_DMPC_DATA_H",
        "",
        "/* observer: xi(k|k) = M_xi xi(k-1|k-1) + M_u u(k-1) + xi_bias + L_q q_meas(k),",
        " * xi_bias = -M_u V_bias (the constant column of the Python DMPC's fused gain) */",
        _array("s6d_dmpc_M_xi", design.M_xi),
        _array("s6d_dmpc_M_u", design.M_u),
        _array("s6d_dmpc_xi_bias", design.xi_bias),
        _array("s6d_dmpc_L_q", design.L_q),
        "/* leg-space output of the design model, y = C_m x_m (µm) */",
        _array("s6d_dmpc_C_m", design.C_m),
        "/* pose (SI) -> scaled leg space: output_scale * T */",
        _array("s6d_dmpc_sT", design.sT),
        "/* prediction (eq 15-16): Y = F x(k) + Phi dU; QPhi = (I_Np kron Q) Phi (docs/tracking.md §2) */",
        _array("s6d_dmpc_F", design.F),
        _array("s6d_dmpc_QPhi", design.QPhi),
        "/* Phi^T Qbar Phi as numpy computed it (P = 2 (Phi^T Qbar Phi + r_w I), eq 18) */",
        _array("s6d_dmpc_PhiTQPhi", design.PhiTQPhi),
        "/* feedforward (docs/tracking.md §1): Phi^T Qbar Phi_full and G^-1 sT */",
        _array("s6d_dmpc_PhiTQPhi_full", design.PhiTQPhi_full),
        _array("s6d_dmpc_Gi_sT", design.Gi_sT),
        "/* A = [L_sum; I] of eq 18: its CSC values in the template's order (unscaled) */",
        _array("s6d_dmpc_A_x", design.A_x),
        "#endif /* S6D_DMPC_DATA_H */",
        "",
    ]
    return "\n".join(parts)


# ------------------------------------------------------------------------ all sources
def write_dmpc_sources(
    out_dir: str | Path,
    params: StageParameters,
    settings: DMPCSettings | None = None,
    prefix: str = OSQP_PREFIX,
) -> DMPCSources:
    """Write the generated headers and OSQP's embedded C into ``out_dir`` (see module docstring).

    ``settings.preview_samples`` is the largest preview the C accepts (L_max); Np, Nc and
    loop_delay_samples are fixed here; r_w, the bounds and the preview are runtime values
    whose defaults are these settings'.
    """
    if not re.fullmatch(r"[A-Za-z_]\w*", prefix):
        raise ValueError(f"prefix must be a C identifier prefix, got {prefix!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    design = dmpc_design(params, settings)
    osqp_dir = out / "osqp"
    design.dmpc.qp.prob.codegen(
        str(osqp_dir), parameters="matrices", prefix=prefix, extension_name=None, force_rewrite=True, compile=False
    )
    (osqp_dir / "emosqp.c").unlink(missing_ok=True)  # the sample main; not ours to build
    workspace = osqp_dir / f"{prefix}workspace.c"
    arena = _arena_bytes(workspace_globals(workspace.read_text(encoding="utf-8")))
    config = out / "s6d_dmpc_config.h"
    config.write_text(dmpc_config_header(design, prefix, arena), encoding="utf-8")
    data = out / "s6d_dmpc_data.h"
    data.write_text(dmpc_data_header(design), encoding="utf-8")
    return DMPCSources(
        out_dir=out,
        config_header=config,
        data_header=data,
        osqp_dir=osqp_dir,
        own_sources=(C_DIR / "s6d_dmpc.c", C_DIR / "s6d_dmpc_osqp.c", COMMON_DIR / "s6d_linalg.c"),
        osqp_sources=(*sorted((osqp_dir / "src").glob("*.c")), workspace),
        include_dirs=(out, C_DIR, COMMON_DIR),
        osqp_include_dirs=(osqp_dir / "inc" / "public", osqp_dir / "inc" / "private", osqp_dir),
        workspace=workspace,
    )
