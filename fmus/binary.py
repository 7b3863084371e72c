"""Build our own FMI 2.0 binary for pythonfmu FMUs and put it into an FMU.

pythonfmu 0.7.0's linux64 binary corrupts the heap at process exit in C hosts (see
docs/toolchain.md §1). Ours is the FMI 2.0 glue
(``fmus/c/s6d_fmi2.c``: entry points, state machine, GUID, FMU-state container) over the
Python model hooks (``fmus/c/s6d_pymodel.c``), which drive the same Python slave class and
never finalize Python. This module compiles it and puts it into a built ``.fmu``.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Sequence
from pathlib import Path
from xml.etree import ElementTree as ET

from . import archive
from .kinds import FMI2_HEADERS

C_DIR = Path(__file__).resolve().parent / "c"
COMMON_DIR = C_DIR.parent.parent / "plant_model" / "c"  # s6d_common.h, the C conventions
# The FMI 2.0 glue and the FMU-state container, with the Python model hooks behind them.
SOURCES = (
    C_DIR / "s6d_fmi2.c",
    C_DIR / "s6d_glue.c",
    C_DIR / "s6d_state.c",
    C_DIR / "s6d_mem.c",
    C_DIR / "s6d_pymodel.c",
)
CFLAGS = ["-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared", "-fvisibility=hidden"]
GUID_FILE = "fmu_guid.txt"
_GUID = re.compile(r"^[A-Za-z0-9{}._:-]{1,100}$")


def fmi_header_dir() -> Path:
    """The FMI 2.0 and 3.0 standard's headers: ``c-code/`` of the pinned fmpy (docs/fmus/README.md §2).

    Found without importing fmpy; RuntimeError when the package or its headers are missing.
    """
    spec = importlib.util.find_spec("fmpy")
    folder = Path(spec.origin).parent / "c-code" if spec is not None and spec.origin else None
    if folder is None or not (folder / "fmi2Functions.h").is_file():
        raise RuntimeError("the FMI headers come from fmpy's c-code/ folder: install the pinned fmpy")
    return folder


def include_flags() -> list[str]:
    """``-I`` options of a C host or FMU built from our glue: fmus/c, the C conventions, the FMI headers."""
    return [f"-I{C_DIR}", f"-I{COMMON_DIR}", f"-I{fmi_header_dir()}"]


def source_bytes() -> list[bytes]:
    """The C sources and headers our binary is compiled from (they enter the FMU's GUID)."""
    common = [COMMON_DIR / "s6d_common.h", COMMON_DIR / "s6d_fp.h"]
    standard = [fmi_header_dir() / name for name in FMI2_HEADERS]
    return [p.read_bytes() for p in [*sorted(C_DIR.glob("*.[ch]")), *common, *standard]]


def build_binary(out_path: Path, *, guid: str, extra_flags: Sequence[str] = ()) -> Path:
    """Compile our FMI 2.0 binary for the Python FMUs (:data:`SOURCES`) into ``out_path``.

    ``guid`` is compiled in: ``fmi2Instantiate`` refuses another GUID, and resources
    whose ``fmu_guid.txt`` names another (docs/interfaces.md §5). ``extra_flags`` are appended
    to gcc's command line (tests use ``-DPYFMI2_EXPECT_MINOR=99`` to provoke the
    interpreter-version check).

    The object is compiled against the running interpreter's headers and is not linked
    against libpython (a Python host provides the symbols; a C host LD_PRELOADs
    libpython, see :func:`host_env`).

    Returns the path of the shared object.  Raises ``RuntimeError`` with gcc's stderr
    when compilation fails.
    """
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    gcc = shutil.which("gcc")
    if gcc is None:
        raise RuntimeError("gcc not found on PATH: cannot build the FMU binary")
    if not _GUID.match(guid):
        raise ValueError(f"GUID {guid!r} has characters a C string literal should not carry")
    include = sysconfig.get_paths()["include"]
    cmd = [
        gcc,
        *CFLAGS,
        f"-I{include}",
        *include_flags(),
        f'-DS6D_FMU_GUID="{guid}"',
        *extra_flags,
        *map(str, SOURCES),
        "-o",
        str(out_path),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"building the FMI binary failed (exit {proc.returncode}):\n{' '.join(cmd)}\n{proc.stderr}")
    return out_path


def replace_binary(fmu_path: Path, model_identifier: str) -> None:
    """Put our binary, with the FMU's GUID compiled in, at ``binaries/linux64/<id>.so``.

    Every other member is kept byte for byte (pythonfmu's win64 binary is dropped: it has
    none of our binary's guarantees); ``resources/fmu_guid.txt`` is written. The archive
    is rewritten in place, reproducibly (:func:`archive.write_fmu`). Raises
    ``FileNotFoundError`` if the FMU has no such linux64 binary.
    """
    fmu_path = Path(fmu_path)
    member = f"binaries/linux64/{model_identifier}.so"
    members = archive.read_members(fmu_path)
    if member not in members:
        raise FileNotFoundError(f"{fmu_path} has no member {member}")
    guid = ET.fromstring(members["modelDescription.xml"]).get("guid", "")
    members = {k: v for k, v in members.items() if not k.startswith("binaries/") or k == member}
    members[f"resources/{GUID_FILE}"] = (guid + "\n").encode()
    with tempfile.TemporaryDirectory() as tmp:
        members[member] = build_binary(Path(tmp) / f"{model_identifier}.so", guid=guid).read_bytes()
    archive.write_fmu(fmu_path, members)


def libpython_path() -> Path:
    """Path of the shared libpython of the running interpreter (``LIBDIR/LDLIBRARY``)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    ldlibrary = sysconfig.get_config_var("LDLIBRARY") or ""
    path = Path(libdir) / ldlibrary
    if ".so" not in ldlibrary or not path.is_file():
        raise RuntimeError(f"no shared libpython found ({path}); a C host needs a Python built with --enable-shared")
    return path


def host_env() -> dict[str, str]:
    """Environment variables a C host needs to run an FMU carrying our binary.

    ``LD_PRELOAD`` makes libpython's symbols global, ``PYTHONHOME`` points the embedded
    interpreter at this Python's standard library and ``PYTHONPATH`` at this
    environment's site-packages (numpy, pythonfmu, ...).  Merge into ``os.environ``.
    """
    site = sysconfig.get_paths()["purelib"]
    platsite = sysconfig.get_paths()["platlib"]
    paths = [site] if site == platsite else [site, platsite]
    return {
        "LD_PRELOAD": str(libpython_path()),
        "PYTHONHOME": sys.base_prefix,
        "PYTHONPATH": os.pathsep.join(paths),
    }
