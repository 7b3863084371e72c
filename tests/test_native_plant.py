"""The native plant (plant_model/c/s6d_plant.c) against plant_model.plant.StagePlant, step by step.

docs/model.md §1, §2, §4; docs/interfaces.md §1, §4, §5. Every output after every step agrees with
the Python plant to 1e-12·max(|value|, the axis' range) (range: quant_half_range for the
measured and true pose, d_e·(V_max − V_min) for the leg elongations), noise on, same seed;
the amplifier voltages, Bouc-Wen states, drives, low-pass states and the noise stream
(generator state, block, index) are bit-identical to the Python's. The header of constants
comes from plant_model.codegen, generated into the test's tmp folder.
"""

from __future__ import annotations

import ctypes
import itertools
import math
import re
from pathlib import Path

import numpy as np
import pytest

from stage6dof.plant_model.codegen import plant_header, write_plant_header
from stage6dof.plant_model.parameters import PLANT_SECTIONS, ParameterError, load_parameters
from stage6dof.plant_model.plant import NOISE_BLOCK, StagePlant
from tests.cbuild import ROOT, compile_shared

C_DIR = ROOT / "plant_model" / "c"
SOURCES = [C_DIR / name for name in ("s6d_linalg.c", "s6d_plant.c", "s6d_plant_params.c", "s6d_rng.c")]
BENCH = ROOT / "tests" / "c_host" / "plant_bench.c"
SWITCHES = ("hysteresis", "creep", "amplifier", "noise", "quantisation", "misalignment")
FIELDS = ("x", "lp", "v", "h", "u", "time", "outputs", "seed", "rng", "noise_block", "noise_index")
TOL = 1e-12
STEPS = (1e-4, 1e-4, 3.3e-4, 1e-4, 2.5e-5, 1e-4, 1e-4, 5e-3)  # 1, 4, 1 and 50 sub-steps
_D = ctypes.POINTER(ctypes.c_double)
OBSERVED: dict[str, float] = {}


class _Err(ctypes.Structure):
    _fields_ = [("msg", ctypes.c_char * 512)]


class _Field(ctypes.Structure):
    _fields_ = [
        ("name", ctypes.c_char_p),
        ("type", ctypes.c_int),
        ("count", ctypes.c_size_t),
        ("data", ctypes.c_void_p),
    ]


class NativeError(ValueError):
    """An S6D_ERROR of the native plant, with its message."""


def _load(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    vp, err = ctypes.c_void_p, ctypes.POINTER(_Err)
    sigs = {
        "s6d_plant_size": (ctypes.c_size_t, []),
        "s6d_plant_params_size": (ctypes.c_size_t, []),
        "s6d_plant_params_default": (None, [vp]),
        "s6d_plant_params_check": (ctypes.c_int, [vp, err]),
        "s6d_plant_apply_overrides": (ctypes.c_int, [vp, ctypes.c_char_p, err]),
        "s6d_plant_param_get": (ctypes.c_size_t, [vp, ctypes.c_char_p, _D, ctypes.c_size_t]),
        "s6d_plant_init": (ctypes.c_int, [vp, vp, ctypes.c_uint64, err]),
        "s6d_plant_reset": (None, [vp, ctypes.c_uint64]),
        "s6d_plant_step": (ctypes.c_int, [vp, _D, ctypes.c_double, err]),
        "s6d_plant_outputs": (_D, [vp]),
        "s6d_plant_fields": (ctypes.c_size_t, [vp, ctypes.POINTER(_Field), ctypes.c_size_t]),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    if hasattr(lib, "plantt_bench"):
        lib.plantt_bench.restype = ctypes.c_double
        lib.plantt_bench.argtypes = [vp, _D, ctypes.c_long, ctypes.c_long, ctypes.c_double, err]
    return lib


class Params:
    """An s6d_plant_params buffer: defaults, then overrides."""

    def __init__(self, lib: ctypes.CDLL, overrides: str = "") -> None:
        self.lib, self.err = lib, _Err()
        self.buf = ctypes.create_string_buffer(lib.s6d_plant_params_size())
        lib.s6d_plant_params_default(self.buf)
        self.apply(overrides)

    def apply(self, text: str) -> None:
        if self.lib.s6d_plant_apply_overrides(self.buf, text.encode(), ctypes.byref(self.err)) != 0:
            raise NativeError(self.err.msg.decode())

    def get(self, name: str) -> list[float]:
        out = (ctypes.c_double * 16)()
        n = self.lib.s6d_plant_param_get(self.buf, name.encode(), out, 16)
        return list(out[:n])


class NativePlant:
    """ctypes shell over s6d_plant (init, step, outputs, state fields)."""

    def __init__(self, lib: ctypes.CDLL, overrides: str = "", seed: int = 0, params: Params | None = None) -> None:
        self.lib, self.err = lib, _Err()
        self.params = params if params is not None else Params(lib, overrides)
        self.buf = ctypes.create_string_buffer(lib.s6d_plant_size())
        if lib.s6d_plant_init(self.buf, self.params.buf, seed, ctypes.byref(self.err)) != 0:
            raise NativeError(self.err.msg.decode())
        self._v = (ctypes.c_double * 6)()
        self.out = np.ctypeslib.as_array(lib.s6d_plant_outputs(self.buf), (18,))

    def step(self, volts, h: float) -> np.ndarray:
        self._v[:] = [float(v) for v in volts]
        if self.lib.s6d_plant_step(self.buf, self._v, h, ctypes.byref(self.err)) != 0:
            raise NativeError(self.err.msg.decode())
        return self.out.copy()

    def fields(self) -> dict[str, np.ndarray]:
        arr = (_Field * 32)()
        n = self.lib.s6d_plant_fields(self.buf, arr, 32)
        dtypes = {1: np.float64, 2: np.int64, 3: np.uint64, 4: np.uint8}
        out = {}
        for f in arr[:n]:
            ctype = {1: ctypes.c_double, 2: ctypes.c_int64, 3: ctypes.c_uint64, 4: ctypes.c_uint8}[f.type]
            raw = (ctype * f.count).from_address(f.data)
            out[f.name.decode()] = np.ctypeslib.as_array(raw).view(dtypes[f.type])
        return out

    def save(self) -> dict[str, bytes]:
        return {k: v.tobytes() for k, v in self.fields().items()}

    def restore(self, saved: dict[str, bytes]) -> None:
        for k, v in self.fields().items():
            v[...] = np.frombuffer(saved[k], dtype=v.dtype)


@pytest.fixture(scope="module")
def lib(tmp_path_factory) -> ctypes.CDLL:
    out = tmp_path_factory.mktemp("native_plant")
    write_plant_header(out, load_parameters())
    return _load(compile_shared([*SOURCES, BENCH], out, include=[C_DIR, out], flags=["-pedantic"]))


def _ranges(p) -> np.ndarray:
    half = np.asarray(p.sensor.quant_half_range, dtype=float)
    return np.concatenate([half, half, np.full(6, p.actuator.d_e * (p.actuator.V_max - p.actuator.V_min))])


def _volts(rng: np.random.Generator, n: int) -> list[list[float]]:
    """Random commands: drifts, jumps far beyond the slew limits, excursions beyond 0…100 V, the rails."""
    v, out = np.full(6, 50.0), []
    for _ in range(n):
        v = v + rng.normal(0.0, 6.0, 6) + (rng.random(6) < 0.03) * rng.normal(0.0, 80.0, 6)
        v = np.clip(v, -40.0, 140.0)
        cmd = v.copy()
        cmd[rng.random(6) < 0.02] = 0.0
        cmd[rng.random(6) < 0.02] = 100.0
        out.append([float(x) for x in cmd])
    return out


def _exact_state(native: NativePlant, py: StagePlant) -> None:
    """Amplifier, Bouc-Wen, drives and the noise stream: bit for bit the Python's."""
    f, snap = native.fields(), py.snapshot()
    for name in ("lp", "v", "h", "u"):
        assert np.array_equal(f[name], np.asarray(snap[name])), name
    # the Python snapshot's words: state hi, lo, inc hi, lo (then has_uint32, uinteger: 0 for doubles)
    assert f["rng"].tolist() == snap["rng"][:4].tolist() and snap["rng"][4:].tolist() == [0, 0]
    assert int(f["noise_index"][0]) == snap["noise_index"]
    assert np.array_equal(f["noise_block"], snap["noise_block"].ravel())


def _compare(lib, overrides: str, n: int, seed: int = 5, steps=STEPS, exact_every: int = 25) -> np.ndarray:
    """Run both plants over the same commands; max over steps of |C − Py| / max(|Py|, range), per output."""
    params = load_parameters(overrides=overrides or None)
    py, native = StagePlant(params, seed=seed), NativePlant(lib, overrides, seed)
    scale = _ranges(params)
    worst = np.abs(native.out - np.array(py.outputs())) / scale
    for k, cmd in enumerate(_volts(np.random.default_rng(seed + 100), n)):
        h = steps[k % len(steps)]
        py.step(cmd, h)
        ref = np.array(py.outputs())
        got = native.step(cmd, h)
        worst = np.maximum(worst, np.abs(got - ref) / np.maximum(np.abs(ref), scale))
        assert np.array_equal(native.fields()["v"], py.pea_voltages)
        assert np.array_equal(native.fields()["h"], py.hysteresis_state)
        if k % exact_every == 0:
            _exact_state(native, py)
    assert native.fields()["time"][0] == py.time
    _exact_state(native, py)
    return worst


# ---------------------------------------------------------------- generated constants


def test_header_defaults_and_name_table_are_the_parameter_file(lib):
    p = load_parameters()
    params = Params(lib)
    plant = [n for n, s in p.sections.items() if s in PLANT_SECTIONS]
    assert "max_substep_s" in plant and "k_t" in plant and "Np" not in plant
    for name, value in p.value_dict().items():
        expected = [float(x) for x in (value if isinstance(value, tuple) else (value,))]
        assert params.get(name) == (expected if name in plant else []), name
    text = plant_header(p)
    assert text == plant_header(load_parameters())  # deterministic
    assert "#define S6D_PLANT_NOISE_BLOCK 256" in text and f"S6D_PLANT_PARAM_COUNT {len(p.value_dict())}" in text
    changed = plant_header(p.with_values(k_t=2.5e6, creep_weight=(0.02, 0.0, 0.01, 0.005), noise=False))
    assert ".k_t = 2500000.0," in changed and ".creep_weight = {0.02, 0.0, 0.01, 0.005}," in changed
    assert ".noise = 0," in changed


# ---------------------------------------------------------------- agreement with the Python plant


def test_numpy_block_fill_equals_sequential_draws():
    block = np.empty((NOISE_BLOCK, 6))
    a = np.random.default_rng(9)
    a.standard_normal(out=block)
    b = np.random.default_rng(9)
    assert np.array_equal(block.ravel(), [b.standard_normal() for _ in range(NOISE_BLOCK * 6)])
    assert a.bit_generator.state == b.bit_generator.state


@pytest.mark.parametrize(
    "combo", list(itertools.product((False, True), repeat=6)), ids=lambda c: "".join("01"[x] for x in c)
)
def test_every_switch_combination_agrees(lib, combo):
    overrides = "\n".join(f"{name} = {str(on).lower()}" for name, on in zip(SWITCHES, combo, strict=True))
    worst = _compare(lib, overrides, 120)
    OBSERVED["switches"] = max(OBSERVED.get("switches", 0.0), float(worst.max()))
    assert worst.max() <= TOL


OVERRIDES = {
    "k_t": "k_t = 2.5e6",
    "zeta": "zeta = 0.01",
    "bw_all": "bw_alpha = 0.4\nbw_beta = 0.05\nbw_gamma = 0.02",
    "bw_gamma>beta": "bw_gamma = 0.05",  # λ(+,−) = β − γ < 0
    "bw_lambda0": "bw_beta = 0.02\nbw_gamma = 0.02",  # λ(+,−) = 0: h + α dV
    "bw_alpha0": "bw_alpha = 0.0",
    "creep_weight": "creep_weight = [0.02, 0.0, 0.01, 0.005]",
    "amplifier_off": "amplifier = false",
    "max_substep": "max_substep_s = 2.5e-5",
    "sensors": (
        "misalignment_seed = 7\nmisalignment_max = 0.05\nquant_bits = 12\n"
        "noise_sigma = [5e-8, 4e-8, 1e-6, 3e-8, 4e-8, 1e-8]"
    ),
    "amplifier_fast": "amp_cutoff_hz = 500.0\nslew_rate_in = 1.0e5\nslew_rate_out = 5.0e3",
    "bias": "V_bias = 30.0",
}


@pytest.mark.parametrize("name", list(OVERRIDES))
def test_overrides_agree(lib, name):
    worst = _compare(lib, OVERRIDES[name], 600)
    OBSERVED[f"override {name}"] = float(worst.max())
    assert worst.max() <= TOL


def test_long_run_all_effects_on(lib):
    """20 000 steps of 1e-4 s (78 noise blocks), then every step length, and a fifth length (plan slots recycled)."""
    worst = _compare(lib, "", 20000, seed=11, steps=(1e-4,), exact_every=997)
    worst = np.maximum(worst, _compare(lib, "", 400, seed=12, steps=(*STEPS, 7.5e-5, 2e-4), exact_every=13))
    OBSERVED["long run, every effect"] = float(worst.max())
    print("max |C − Python| / max(|value|, range):", {k: f"{v:.2e}" for k, v in OBSERVED.items()})
    print(
        f"  per output of the long run: meas {worst[:6].max():.2e}, pose {worst[6:12].max():.2e},"
        f" delta {worst[12:].max():.2e}"
    )
    assert worst.max() <= TOL


def test_initial_outputs_and_reset(lib):
    native = NativePlant(lib, seed=3)
    py = StagePlant(load_parameters(), seed=3)
    assert np.array_equal(native.out, py.outputs())  # home, and the t0 sample: same draw, same code
    first = native.out.copy()
    native.step([60.0] * 6, 1e-4)
    lib.s6d_plant_reset(native.buf, 3)
    assert np.array_equal(native.out, first)
    assert native.fields()["time"][0] == 0.0


# ---------------------------------------------------------------- refused steps and parameters


@pytest.mark.parametrize("h", [0.0, -1e-4, float("nan"), float("inf"), -float("inf")])
def test_refuses_bad_step_lengths(lib, h):
    native = NativePlant(lib)
    before = native.save()
    with pytest.raises(NativeError, match=r"step h = .* s must be finite and > 0"):
        native.step([50.0] * 6, h)
    assert native.save() == before


def test_refuses_too_many_substeps(lib):
    native = NativePlant(lib)
    before = native.save()
    with pytest.raises(NativeError) as exc:
        native.step([50.0] * 6, 1e9)
    n = math.ceil(1e9 / 1e-4 * (1.0 - 1e-12))  # StagePlant._plan's count
    assert str(exc.value) == (
        f"step h = 1e+09 s needs {n} sub-steps of at most max_substep_s = 0.0001 s: more than "
        "S6D_PLANT_MAX_SUBSTEPS = 1000000"
    )
    with pytest.raises(NativeError, match=r"step h = 100.0001 s needs 1000001 sub-steps"):
        native.step([50.0] * 6, 100.0001)
    assert native.save() == before
    native.step([50.0] * 6, 100.0)  # exactly the limit: 10^6 sub-steps
    assert native.fields()["time"][0] == 100.0


def test_refuses_non_finite_voltage(lib):
    native = NativePlant(lib)
    with pytest.raises(NativeError, match=r"^leg 3 voltage is not finite: nan$"):
        native.step([50.0, 50.0, float("nan"), 50.0, 50.0, 50.0], 1e-4)


def test_max_substep_minimum(lib):
    with pytest.raises(NativeError, match=r"'max_substep_s' = 1e-12 s must be >= 1e-07 s"):
        Params(lib, "max_substep_s = 1e-12")
    params = Params(lib)  # written past the override parser: init checks again
    offset = _offset(lib, "max_substep_s")
    ctypes.c_double.from_buffer(params.buf, offset).value = 1e-12
    with pytest.raises(NativeError, match=r"'max_substep_s' = 1e-12 s must be >= 1e-07 s"):
        NativePlant(lib, params=params)
    NativePlant(lib, "max_substep_s = 1e-7")


def _offset(lib, name: str) -> int:
    class Entry(ctypes.Structure):
        _fields_ = [
            ("name", ctypes.c_char_p),
            ("kind", ctypes.c_int),
            ("rule", ctypes.c_int),
            ("length", ctypes.c_size_t),
            ("offset", ctypes.c_long),
        ]

    lib.s6d_plant_param_table.restype = ctypes.POINTER(Entry)
    table = lib.s6d_plant_param_table()
    for i in range(len(load_parameters().value_dict())):
        if table[i].name.decode() == name:
            return table[i].offset
    raise KeyError(name)


@pytest.mark.parametrize(
    ("overrides", "quantity"),
    [
        ("m_p = 1e-300", "m_p = 1e-300"),
        ("I_x = 1e-300\nzeta = 0.5", "I_x = 1e-300, zeta = 0.5"),
        ("creep_tau = [1e-300, 1.0, 10.0, 100.0]", "creep_tau = [1e-300, 1, 10, 100]"),
    ],
)
def test_refuses_parameters_with_a_non_finite_model(lib, overrides, quantity):
    load_parameters(overrides=overrides)  # valid entries for the parameter file ...
    with pytest.raises(NativeError) as exc:  # ... but the discrete model is not finite
        NativePlant(lib, overrides)
    msg = str(exc.value)
    assert msg.startswith("plant: exact ZOH for the sub-step dt = 0.0001 s: expm: the powers of the matrix overflow")
    assert msg.endswith(f"; parameter overrides: {quantity}")


def test_non_finite_state_is_named(lib):
    native = NativePlant(lib)
    native.fields()["h"][1] = float("nan")  # e.g. a corrupted restored state
    with pytest.raises(NativeError, match=r"^pose x = nan; no parameter overrides$"):
        native.step([55.0] * 6, 1e-4)
    native = NativePlant(lib, "creep = false\nzeta = 0.03")
    native.fields()["x"][9] = float("inf")  # velocity of θx: reaches every coupled pose in one step
    with pytest.raises(NativeError, match=r"^pose x = (-?inf|nan); parameter overrides: zeta = 0.03, creep = 0$"):
        native.step([50.0] * 6, 1e-4)


# ---------------------------------------------------------------- parameter_overrides


ACCEPTED = [
    "",
    "# only a comment\n\n",
    "k_t = 3.5e6",
    "  k_t=+3.5E6   # trailing comment # with a hash\r\nzeta = 0.02\r\n",
    "k_amp = [1, 1, 0.5, 1.0, 1e0, 1]",
    "creep_weight = [0.02, 0, 0.01, 0.005, ]",
    "quant_bits = +12\nmisalignment_seed = 0",
    "hysteresis = false\ncreep = true",
    "k_t = -0.0",
    "Np = 20\nsample_time = 2e-4",  # entries the plant does not use: validated, then ignored
    "V_max = 150\nV_bias = 100",
]

REFUSED = [
    ("k_t = abc", "line 1: not a number: k_t = abc"),
    ("zeta = 0.02\nk_tt = 1", "line 2: unknown parameter 'k_tt' (did you mean 'k_t'?): k_tt = 1"),
    ("k_amp = [1, 2]", "line 1: parameter 'k_amp' must be a list of 6 numbers: k_amp = [1, 2]"),
    ("k_amp = []", "must be a list of 6 numbers"),
    ("k_amp = [1, 1, 1, 1, 1, 1,,]", "not a number"),
    ("creep = 1", "parameter 'creep' must be true or false"),
    ("hysteresis = True", "not a number"),
    ("quant_bits = 16.5", "parameter 'quant_bits' must be an integer"),
    ("quant_bits = 16.0", "parameter 'quant_bits' must be an integer"),
    ('R = "0.05"', "a string is not a parameter value"),
    ("zeta = 1.5", "parameter 'zeta' must lie in (0, 1), got 1.5"),
    ("k_t = -1", "parameter 'k_t' must be >= 0, got -1"),
    ("creep_tau = [0.1, 0, 10, 100]", "parameter 'creep_tau' must be > 0, got (0.1, 0, 10, 100)"),
    ("V_bias = 200", "parameter 'V_bias' = 200 lies outside V_min..V_max = 0..100"),
    ("V_min = 100", "voltage range V_min=100 .. V_max=100 is empty or reversed"),
    ("quant_bits = 53", "parameter 'quant_bits' = 53 must be at most 52"),
    ("k_t = 1\nk_t = 2", "line 2: parameter 'k_t' given twice (first on line 1): k_t = 2"),
    ("k_t 3", "line 1: expected '=' after the name: k_t 3"),
    ("k t = 3", "expected '=' after the name"),
    ("k_t = 3 4", "unexpected text after the value"),
    ("k_t = 3; zeta = 0.02", "unexpected text after the value"),
    ("k_t =", "no value after '='"),
    ("= 3", "expected `name = value`"),
    ("[stiffness]\nk_t = 3", "line 1: table headers are not accepted"),
    ("stiffness.k_t = 3", "dotted names are not accepted"),
    ("k_t = 1e999", "parameter 'k_t' must be finite, got inf"),
    ("k_t = nan", "parameter 'k_t' must be finite, got nan"),
    ("k_t = inf", "parameter 'k_t' must be finite, got inf"),
    ("k_t = 01", "not a number"),
    ("k_t = 1.", "not a number"),
    ("k_t = .5", "not a number"),
    ("k_t = [1]", "parameter 'k_t' must be a number, not a list"),
    ("misalignment_seed = -1", "parameter 'misalignment_seed' must be >= 0, got -1"),
    ("Np = 0", "parameter 'Np' must be > 0, got 0"),
    ("e3_steps = [1, 2, 3]", "parameter 'e3_steps' must be a list of 6 numbers"),
    ("unknown_thing = 1", "unknown parameter 'unknown_thing': unknown_thing = 1"),
    # magnitudes no stage has (docs/limits.md §3): refused before a matrix is built
    ("k_t = 1e300", "parameter 'k_t' must lie within"),
    ("m_p = 1e300", "parameter 'm_p' must lie within"),
    ("I_x = 1e300", "parameter 'I_x' must lie within"),
    ("k_t = 3000000000000000000000000", "parameter 'k_t' must lie within"),
]

# Valid TOML outside the one grammar (docs/limits.md §4): refused by Python in one line
# naming it, and by the C parser with its own reason.
OUTSIDE_THE_GRAMMAR = [
    ("k_t = 3_390_730", "unexpected text after the value"),
    ("quant_bits = 0x10", "unexpected text after the value"),
    ('"k_t" = 3e6', "quoted names are not accepted"),
    ("k_t = { value = 3e6 }", "an inline table is not accepted here"),
    ("k_amp = [1, 1, 1,\n 1, 1, 1]", "the list has no closing ']' (one line per entry)"),
    ("misalignment_seed = 18446744073709551616", "parameter 'misalignment_seed' must be an integer"),
]


@pytest.mark.parametrize("text", ACCEPTED)
def test_overrides_accepted_like_python(lib, text):
    p = load_parameters(overrides=text or None)
    params = Params(lib, text)
    for name, value in p.value_dict().items():
        if params.get(name):
            assert params.get(name) == [float(x) for x in (value if isinstance(value, tuple) else (value,))], name


@pytest.mark.parametrize(("text", "message"), REFUSED)
def test_overrides_refused_like_python(lib, text, message):
    with pytest.raises(ParameterError):
        load_parameters(overrides=text)
    params = Params(lib)
    before = params.buf.raw
    with pytest.raises(NativeError) as exc:
        params.apply(text)
    assert message in str(exc.value)
    assert str(exc.value).startswith("parameter_overrides")
    assert params.buf.raw == before  # nothing applied


@pytest.mark.parametrize(("text", "message"), OUTSIDE_THE_GRAMMAR)
def test_valid_toml_outside_the_grammar_is_refused_by_both(lib, text, message):
    with pytest.raises(ParameterError, match=r"^parameter_overrides line 1: |^parameter 'misalignment_seed'"):
        load_parameters(overrides=text)
    with pytest.raises(NativeError, match=re.escape(message)):
        Params(lib, text)


def test_nc_above_np_is_a_python_only_check(lib):
    """The C validates entries the plant does not use one by one; Python's Nc <= Np cross check is not the plant's."""
    with pytest.raises(ParameterError, match="'Nc' = 50 must not exceed 'Np'"):
        load_parameters(overrides="Nc = 50")
    Params(lib, "Nc = 50")


# ---------------------------------------------------------------- state fields


def test_fields_list_every_state(lib):
    for overrides, ns in (("", 36), ("creep = false", 12)):
        f = NativePlant(lib, overrides, seed=4).fields()
        assert tuple(f) == FIELDS
        counts = {"x": ns, "outputs": 18, "rng": 4, "noise_block": NOISE_BLOCK * 6, "time": 1, "seed": 1}
        for name, v in f.items():
            assert v.size == counts.get(name, 6 if name in ("lp", "v", "h", "u") else 1), name
        assert f["seed"][0] == 4


def test_fields_round_trip_bit_identical(lib):
    cmds = _volts(np.random.default_rng(21), 500)
    native = NativePlant(lib, seed=8)
    for k in range(137):
        native.step(cmds[k], STEPS[k % len(STEPS)])
    saved = native.save()
    first = [native.step(cmds[k], STEPS[k % len(STEPS)]) for k in range(137, 500)]
    end = native.save()
    native.restore(saved)
    again = [native.step(cmds[k], STEPS[k % len(STEPS)]) for k in range(137, 500)]
    assert all(np.array_equal(a, b) for a, b in zip(first, again, strict=True))
    assert native.save() == end
    other = NativePlant(lib, seed=99)  # another instance of the same parameters
    other.restore(saved)
    resumed = [other.step(cmds[k], STEPS[k % len(STEPS)]) for k in range(137, 500)]
    assert all(np.array_equal(a, b) for a, b in zip(first, resumed, strict=True))
    assert other.save() == end


# ---------------------------------------------------------------- speed (measured, not asserted)


def test_ns_per_step_every_effect_on(lib):
    table = np.ascontiguousarray(_volts(np.random.default_rng(31), 4096), dtype=float)
    timed, driven = NativePlant(lib, seed=2), NativePlant(lib, seed=2)
    err = _Err()
    ptr = table.ctypes.data_as(_D)
    runs = [lib.plantt_bench(timed.buf, ptr, 4096, 100_000, 1e-4, ctypes.byref(err)) for _ in range(3)]
    assert min(runs) > 0.0, err.msg.decode()
    for k in range(8192):  # the same steps through the API: the timed loop did the real work
        driven.step(table[k % 4096], 1e-4)
    check = NativePlant(lib, seed=2)
    lib.plantt_bench(check.buf, ptr, 4096, 8192, 1e-4, ctypes.byref(err))
    assert np.array_equal(check.out, driven.out)
    print(f"native plant, every effect on: {min(runs):.0f} ns per 1e-4 s step (best of 3 × 100 000; {runs})")
