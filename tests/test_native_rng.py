"""The native numpy streams (plant_model/c/s6d_rng.c) against numpy 2.4.6, bit for bit.

SeedSequence → PCG64 → raw words, doubles, uniforms and ziggurat normals of
``np.random.default_rng(seed)`` (docs/interfaces.md §4; docs/toolchain.md, "numpy's random streams,
reproduced independently"): every comparison is on the uint64 views (0 mismatches), for
the seeds below; the ziggurat header is regenerated and checked against numpy's own tables
(read from numpy's ``libnpyrandom.a``) and their SHA-256.
"""

from __future__ import annotations

import ctypes
import math
import platform
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from stage6dof.plant_model import rng_tables
from stage6dof.plant_model.parameters import load_parameters
from stage6dof.plant_model.plant import NOISE_BLOCK
from stage6dof.plant_model.sensors import misalignment_matrix
from tests.cbuild import compile_shared

ROOT = Path(__file__).resolve().parents[1]
C_DIR = ROOT / "plant_model" / "c"
SRC = C_DIR / "s6d_rng.c"
LOOPS = ROOT / "tests" / "c_host" / "rng_loops.c"
SEEDS = (0, 1, 7, 2**32 + 5, 20240601, 2**63 + 11)
N = 10**6
U64 = ctypes.c_uint64
PTR = ctypes.c_void_p


class Pcg64(ctypes.Structure):
    _fields_ = [("state_hi", U64), ("state_lo", U64), ("inc_hi", U64), ("inc_lo", U64)]


class Field(ctypes.Structure):
    _fields_ = [("name", ctypes.c_char_p), ("type", ctypes.c_int), ("count", ctypes.c_size_t), ("data", PTR)]


def _load(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    G = ctypes.POINTER(Pcg64)
    sz = ctypes.c_size_t
    sigs = {
        "s6d_rng_seed": (None, [G, U64]),
        "s6d_rng_seed_words": (None, [G, PTR, sz]),
        "s6d_rng_next64": (U64, [G]),
        "s6d_rng_double": (ctypes.c_double, [G]),
        "s6d_rng_uniform": (ctypes.c_double, [G, ctypes.c_double, ctypes.c_double]),
        "s6d_rng_uniform_check": (ctypes.c_int, [ctypes.c_double, ctypes.c_double, PTR]),
        "s6d_rng_standard_normal": (ctypes.c_double, [G]),
        "s6d_rng_fill_normal": (None, [G, PTR, sz]),
        "s6d_rng_fields": (sz, [G, ctypes.c_char_p, ctypes.POINTER(Field)]),
        "rngt_raw": (None, [G, PTR, sz]),
        "rngt_doubles": (None, [G, PTR, sz]),
        "rngt_uniforms": (None, [G, ctypes.c_double, ctypes.c_double, PTR, sz]),
        "rngt_normals_single": (None, [G, PTR, sz]),
        "rngt_fill_blocks": (None, [G, PTR, sz, PTR, sz]),
        "rngt_ops": (None, [G, PTR, PTR, PTR, PTR, sz, PTR]),
    }
    for name, (res, args) in sigs.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = res, args
    return lib


@pytest.fixture(scope="module")
def lib(tmp_path_factory) -> ctypes.CDLL:
    return _load(compile_shared([SRC, LOOPS], tmp_path_factory.mktemp("rng"), include=[C_DIR]))


def seeded(lib, seed: int) -> Pcg64:
    g = Pcg64()
    lib.s6d_rng_seed(ctypes.byref(g), seed)
    return g


def mismatches(ours: np.ndarray, ref: np.ndarray) -> int:
    """Entries whose 64-bit patterns differ (shapes must agree)."""
    assert ours.shape == ref.shape
    return int(np.count_nonzero(ours.view(np.uint64) != ref.view(np.uint64)))


def numpy_state(g: Pcg64) -> dict:
    return {"state": (g.state_hi << 64) | g.state_lo, "inc": (g.inc_hi << 64) | g.inc_lo}


def c_normals(lib, g: Pcg64, n: int, sizes=None) -> np.ndarray:
    out = np.empty(n)
    if sizes is None:
        lib.rngt_normals_single(ctypes.byref(g), out.ctypes.data, n)
    else:
        s = np.asarray(sizes, dtype=np.uintp)
        lib.rngt_fill_blocks(ctypes.byref(g), out.ctypes.data, n, s.ctypes.data, s.size)
    return out


# --------------------------------------------------------------------------------------
# seeding


@pytest.mark.parametrize("seed", (*SEEDS, 2**32 - 1, 2**32, 2**64 - 1))
def test_seed_gives_numpys_pcg64_state(lib, seed):
    g = seeded(lib, seed)
    st = np.random.default_rng(seed).bit_generator.state
    assert st["has_uint32"] == 0 and st["uinteger"] == 0
    assert numpy_state(g) == st["state"]


@pytest.mark.parametrize(
    "words",
    [
        [],
        [0],
        [5, 1],
        [1, 2, 3, 4],
        [0xFFFFFFFF] * 5,
        list(range(1, 10)),
        [int(w) for w in np.random.default_rng(99).integers(0, 2**32, 17)],
    ],
)
def test_seed_words_is_seedsequence(lib, words):
    """Entropy shorter, equal to and longer than the pool (the extra-words mixing loop)."""
    w = np.array(words, dtype=np.uint32)
    g = Pcg64()
    lib.s6d_rng_seed_words(ctypes.byref(g), w.ctypes.data if w.size else None, w.size)
    ref = np.random.PCG64(np.random.SeedSequence(w))
    assert numpy_state(g) == ref.state["state"]
    raw = np.empty(1000, dtype=np.uint64)
    lib.rngt_raw(ctypes.byref(g), raw.ctypes.data, raw.size)
    assert mismatches(raw, ref.random_raw(1000)) == 0


# --------------------------------------------------------------------------------------
# streams


@pytest.mark.parametrize("seed", SEEDS)
def test_raw_words_and_doubles(lib, seed):
    g = seeded(lib, seed)
    rng = np.random.default_rng(seed)
    raw = np.empty(N, dtype=np.uint64)
    lib.rngt_raw(ctypes.byref(g), raw.ctypes.data, N)
    assert mismatches(raw, rng.bit_generator.random_raw(N)) == 0
    d = np.empty(N)
    lib.rngt_doubles(ctypes.byref(g), d.ctypes.data, N)
    assert mismatches(d, rng.random(N)) == 0


@pytest.mark.parametrize("seed", SEEDS)
def test_standard_normals(lib, seed):
    """10⁶ normals: single draws, fill in blocks of 256, fill in odd block sizes."""
    ref = np.random.default_rng(seed).standard_normal(N)
    tail = int(np.count_nonzero(np.abs(ref) > rng_tables.R))
    assert tail > 100  # the tail path (log1p) is exercised, not only the rectangles
    for sizes in (None, [256], [1, 7, 255, 257, 1001, 3, 6]):
        ours = c_normals(lib, seeded(lib, seed), N, sizes)
        assert mismatches(ours, ref) == 0, f"seed {seed}, blocks {sizes}"


@pytest.mark.parametrize("seed", SEEDS)
def test_plant_noise_blocks(lib, seed):
    """The plant's draws: standard_normal(out=(NOISE_BLOCK, 6)) block after block."""
    rng = np.random.default_rng(seed)
    block = np.empty((NOISE_BLOCK, 6))
    g = seeded(lib, seed)
    ours = np.empty_like(block)
    for _ in range(50):
        rng.standard_normal(out=block)
        lib.s6d_rng_fill_normal(ctypes.byref(g), ours.ctypes.data, ours.size)
        assert mismatches(ours, block) == 0


UNIFORM_RANGES = [(0.0, 1.0), (-1.0, 1.0), (-0.01, 0.01), (-5.0, -2.0), (2.5, 1.0e6), (-1e-9, 0.0), (3.0, 3.0)]


@pytest.mark.parametrize("seed", SEEDS)
def test_uniforms(lib, seed):
    """uniform(lo, hi) including all-negative and empty ranges, 2·10⁵ each in sequence."""
    rng = np.random.default_rng(seed)
    g = seeded(lib, seed)
    out = np.empty(200_000)
    for lo, hi in UNIFORM_RANGES:
        lib.rngt_uniforms(ctypes.byref(g), lo, hi, out.ctypes.data, out.size)
        assert mismatches(out, rng.uniform(lo, hi, out.size)) == 0, (lo, hi)
    assert np.all(out == 3.0)
    one = lib.s6d_rng_uniform(ctypes.byref(g), -3.0, 4.0)
    assert one == rng.uniform(-3.0, 4.0)


@pytest.mark.parametrize("seed", SEEDS)
def test_mixed_interleaving(lib, seed):
    """Normals (blocks and single), uniforms and doubles interleaved: 3000 operations."""
    plan = np.random.default_rng(seed + 1)
    n_ops = 3000
    kind = plan.integers(0, 4, n_ops).astype(np.intc)
    count = plan.integers(1, 40, n_ops).astype(np.uintp)
    count[kind == 3] = 1
    lo = plan.uniform(-10.0, 10.0, n_ops)
    hi = lo + plan.uniform(0.0, 5.0, n_ops)
    rng = np.random.default_rng(seed)
    ref = []
    for k, c, a, b in zip(kind, count, lo, hi, strict=True):
        if k == 0:
            ref.append(rng.standard_normal(int(c)))
        elif k == 1:
            ref.append(rng.uniform(a, b, int(c)))
        elif k == 2:
            ref.append(rng.random(int(c)))
        else:
            ref.append(np.array([rng.standard_normal()]))
    ref = np.concatenate(ref)
    out = np.empty(int(count.sum()))
    g = seeded(lib, seed)
    lib.rngt_ops(
        ctypes.byref(g), kind.ctypes.data, count.ctypes.data, lo.ctypes.data, hi.ctypes.data, n_ops, out.ctypes.data
    )
    assert mismatches(out, ref) == 0
    assert numpy_state(g) == rng.bit_generator.state["state"]


def test_misalignment_matches_sensors(lib):
    """The shipped parameter file's I + E (sensors.misalignment_matrix) from 36 C uniforms."""
    p = load_parameters()
    ref = misalignment_matrix(p)
    m = p.sensor.misalignment_max
    g = seeded(lib, p.sensor.misalignment_seed)
    U = np.array([lib.s6d_rng_uniform(ctypes.byref(g), -m, m) for _ in range(36)]).reshape(6, 6)
    off = ref != np.eye(6)
    assert np.count_nonzero(off) == 12  # 3·2 in the translation block, 3·2 in the rotation block
    assert mismatches(np.eye(6) + np.where(off, U, 0.0), ref) == 0


@pytest.mark.parametrize(
    ("lo", "hi"),
    [(0.0, 1.0), (-2.0, -2.0), (1.0, -1.0), (-1.7e308, 1.7e308), (0.0, math.inf), (math.nan, 1.0), (0.0, math.nan)],
)
def test_uniform_check_is_numpys_refusal(lib, lo, hi):
    """s6d_rng_uniform_check accepts exactly the bounds numpy's uniform accepts."""
    try:
        np.random.default_rng(0).uniform(lo, hi)
        numpy_ok = True
    except (ValueError, OverflowError):
        numpy_ok = False
    err = ctypes.create_string_buffer(512)
    rc = lib.s6d_rng_uniform_check(lo, hi, err)
    assert rc == (0 if numpy_ok else 1)
    assert (err.value == b"") == numpy_ok
    if not numpy_ok:
        assert err.value.startswith(b"uniform range hi - lo = ")
    assert lib.s6d_rng_uniform_check(lo, hi, None) == rc


# --------------------------------------------------------------------------------------
# state


@pytest.mark.parametrize("k", [0, 1, 12345])
def test_state_round_trip(lib, k):
    """Fields saved after k normals, restored into a fresh struct and into numpy: same continuation."""
    g = seeded(lib, 2**63 + 11)
    c_normals(lib, g, k)
    fields = (Field * 1)()
    assert lib.s6d_rng_fields(ctypes.byref(g), b"rng", fields) == 1
    f = fields[0]
    assert (f.name, f.type, f.count, f.data) == (b"rng", 3, 4, ctypes.addressof(g))  # S6D_U64, 4 words
    saved = np.ctypeslib.as_array((U64 * 4).from_address(f.data)).copy()
    cont = c_normals(lib, g, 10_000, [256])
    h = Pcg64()
    lib.s6d_rng_fields(ctypes.byref(h), b"rng", fields)
    np.ctypeslib.as_array((U64 * 4).from_address(fields[0].data))[:] = saved
    assert mismatches(c_normals(lib, h, 10_000, [7]), cont) == 0
    bg = np.random.PCG64()
    hi_lo = [int(w) for w in saved]
    bg.state = {
        "bit_generator": "PCG64",
        "has_uint32": 0,
        "uinteger": 0,
        "state": {"state": (hi_lo[0] << 64) | hi_lo[1], "inc": (hi_lo[2] << 64) | hi_lo[3]},
    }
    assert mismatches(np.random.Generator(bg).standard_normal(10_000), cont) == 0


# --------------------------------------------------------------------------------------
# the ziggurat tables


def test_header_regenerates_identically(tmp_path):
    out = rng_tables.write_header(tmp_path / "s6d_ziggurat.h")
    assert out.read_text(encoding="ascii") == (C_DIR / "s6d_ziggurat.h").read_text(encoding="ascii")
    t = rng_tables.ziggurat_tables()
    assert rng_tables.tables_sha256(t.ki, t.wi, t.fi) == rng_tables.TABLES_SHA256
    assert t.inv_r == 0.27366123732975827203338247596  # numpy's literal for 1/r


def _numpy_static_tables() -> dict[str, bytes] | None:
    """ki/wi/fi_double bytes from numpy's shipped libnpyrandom.a (ar of ELF64 objects), or None."""
    lib = Path(np.random.__file__).parent / "lib" / "libnpyrandom.a"
    if not lib.is_file():
        return None
    data = lib.read_bytes()
    pos, found = 8, {}
    while pos + 60 <= len(data) and not found:
        size = int(data[pos + 48 : pos + 58])
        obj = data[pos + 60 : pos + 60 + size]
        pos += 60 + size + (size & 1)
        if obj[:4] == b"\x7fELF" and obj[4] == 2 and obj[5] == 1:
            found = _elf_symbols(obj, ("ki_double", "wi_double", "fi_double"))
    return found or None


def _elf_symbols(obj: bytes, names) -> dict[str, bytes]:
    shoff = struct.unpack_from("<Q", obj, 0x28)[0]
    shentsize, shnum = struct.unpack_from("<HH", obj, 0x3A)
    secs = [struct.unpack_from("<IIQQQQIIQQ", obj, shoff + i * shentsize) for i in range(shnum)]
    out = {}
    for sec in (s for s in secs if s[1] == 2):  # SHT_SYMTAB
        strtab = secs[sec[6]][4]
        for k in range(sec[5] // 24):
            st_name, _, _, shndx, value, size = struct.unpack_from("<IBBHQQ", obj, sec[4] + 24 * k)
            name = obj[strtab + st_name : obj.index(b"\0", strtab + st_name)].decode()
            if name in names and 0 < shndx < len(secs):
                off = secs[shndx][4] + value
                out[name] = obj[off : off + size]
    return out if len(out) == len(names) else {}


def test_tables_are_numpys_own():
    raw = _numpy_static_tables()
    if raw is None:
        pytest.skip("numpy's libnpyrandom.a (with ki/wi/fi_double) not found in this numpy install")
    ki = np.frombuffer(raw["ki_double"], "<u8")
    wi = np.frombuffer(raw["wi_double"], "<f8")
    fi = np.frombuffer(raw["fi_double"], "<f8")
    t = rng_tables.ziggurat_tables()
    assert ki.size == wi.size == fi.size == rng_tables.LAYERS
    assert [int(v) for v in ki] == list(t.ki)
    assert mismatches(np.array(t.wi), wi.copy()) == 0 and mismatches(np.array(t.fi), fi.copy()) == 0
    assert rng_tables.tables_sha256([int(v) for v in ki], wi.tolist(), fi.tolist()) == rng_tables.TABLES_SHA256


def test_without_the_f38_correction_92_entries_differ(monkeypatch, tmp_path):
    good = rng_tables.ziggurat_tables()
    monkeypatch.setattr(rng_tables, "TRAP_VALUE", math.nextafter(rng_tables.TRAP_VALUE, 0.0))
    bad = rng_tables.ziggurat_tables()
    differ = sum(a != b for a, b in zip(good.ki + good.wi + good.fi, bad.ki + bad.wi + bad.fi, strict=True))
    assert differ == 92
    with pytest.raises(RuntimeError, match="SHA-256"):
        rng_tables.write_header(tmp_path / "bad.h")


# --------------------------------------------------------------------------------------
# compilers and flags


@pytest.mark.parametrize("flags", [("-pedantic",), ("-O0",), ("-O3", "-march=native")], ids=" ".join)
def test_other_flags_same_stream(tmp_path, flags):
    lib = _load(compile_shared([SRC, LOOPS], tmp_path, include=[C_DIR], flags=flags))
    rng = np.random.default_rng(7)
    g = seeded(lib, 7)
    assert mismatches(c_normals(lib, g, 200_000, [256]), rng.standard_normal(200_000)) == 0
    out = np.empty(100_000)
    lib.rngt_uniforms(ctypes.byref(g), -0.01, 0.01, out.ctypes.data, out.size)
    assert mismatches(out, rng.uniform(-0.01, 0.01, out.size)) == 0


def test_x87_excess_precision_is_refused(tmp_path):
    if platform.machine() not in ("x86_64", "AMD64") or shutil.which("gcc") is None:
        pytest.skip("needs gcc on x86-64 (-mfpmath=387)")
    proc = subprocess.run(
        ["gcc", "-std=c99", "-mfpmath=387", f"-I{C_DIR}", "-c", str(SRC), "-o", str(tmp_path / "x.o")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode != 0 and "excess precision" in proc.stderr


def test_m32_same_stream(tmp_path):
    """A 32-bit build (i386, SSE2 arithmetic) gives numpy's draws too, where gcc can link -m32."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not installed")
    probe = tmp_path / "probe.c"
    probe.write_text("#include <math.h>\n#include <stdint.h>\nint main(void) { return (int)sqrt(0.0); }\n")
    proc = subprocess.run(
        [gcc, "-m32", str(probe), "-o", str(tmp_path / "probe"), "-lm"], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        first = next((ln for ln in proc.stderr.splitlines() if "error" in ln or "cannot" in ln), proc.stderr.strip())
        pytest.skip(f"gcc -m32 cannot build here (32-bit multilib absent: {first})")
    exe = tmp_path / "rng_loops32"
    cmd = [
        gcc,
        "-m32",
        "-msse2",
        "-mfpmath=sse",
        "-std=c99",
        "-O2",
        "-ffp-contract=off",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-DRNG_LOOPS_MAIN",
        f"-I{C_DIR}",
        str(SRC),
        str(LOOPS),
        "-o",
        str(exe),
        "-lm",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    n = 100_000
    for seed in (7, 2**63 + 11):
        out = np.frombuffer(subprocess.run([str(exe), str(seed), str(n)], capture_output=True, check=True).stdout)
        rng = np.random.default_rng(seed)
        ref = np.concatenate([rng.standard_normal(n), rng.random(n), rng.uniform(-3.0, 1.0, n)])
        assert mismatches(out.copy(), ref) == 0


# --------------------------------------------------------------------------------------
# heavy


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 20240601])
def test_fifty_million_normals(lib, seed):
    rng = np.random.default_rng(seed)
    g = seeded(lib, seed)
    bad = 0
    for _ in range(50):
        bad += mismatches(c_normals(lib, g, N, [4096]), rng.standard_normal(N))
    assert bad == 0
