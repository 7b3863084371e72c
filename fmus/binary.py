"""Build our own FMI 2.0 binary for pythonfmu FMUs and put it into an FMU.

pythonfmu 0.7.0's linux64 binary corrupts the heap at process exit in C hosts (see
shared/spec/TOOLCHAIN.md, section "pythonfmu").  ``fmus/c/pyfmi2.c`` is a small C
implementation of the FMI 2.0 co-simulation API that drives the same Python slave class
and never finalizes Python.  This module compiles it and swaps it into a built ``.fmu``;
the model description, ``resources/`` and the win64 binary (still pythonfmu's) are kept
byte-identical.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from collections.abc import Sequence
from pathlib import Path

C_DIR = Path(__file__).resolve().parent / "c"
SOURCE = C_DIR / "pyfmi2.c"
CFLAGS = ["-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared"]


def build_binary(out_path: Path, *, extra_flags: Sequence[str] = ()) -> Path:
    """Compile ``fmus/c/pyfmi2.c`` into the shared object ``out_path``.

    ``extra_flags`` are appended to gcc's command line (tests use
    ``-DPYFMI2_EXPECT_MINOR=99`` to provoke the interpreter-version check).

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
    include = sysconfig.get_paths()["include"]
    cmd = [gcc, *CFLAGS, f"-I{include}", f"-I{C_DIR}", *extra_flags, str(SOURCE), "-o", str(out_path)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(
            f"building {SOURCE.name} failed (exit {proc.returncode}):\n"
            f"{' '.join(cmd)}\n{proc.stderr}"
        )
    return out_path


def replace_binary(fmu_path: Path, model_identifier: str) -> None:
    """Replace ``binaries/linux64/<model_identifier>.so`` in ``fmu_path`` with ours.

    Every other zip member (model description, resources, win64 binary) is copied with
    its bytes and metadata unchanged; the archive is rewritten in place (atomically).
    Raises ``FileNotFoundError`` if the FMU has no such linux64 binary.
    """
    fmu_path = Path(fmu_path)
    member = f"binaries/linux64/{model_identifier}.so"
    with zipfile.ZipFile(fmu_path) as src:
        names = src.namelist()
        if member not in names:
            raise FileNotFoundError(f"{fmu_path} has no member {member}")
        with tempfile.TemporaryDirectory() as tmp:
            so_path = build_binary(Path(tmp) / f"{model_identifier}.so")
            so_bytes = so_path.read_bytes()
            fd, tmp_fmu = tempfile.mkstemp(suffix=".fmu", dir=fmu_path.parent)
            os.close(fd)
            try:
                with zipfile.ZipFile(tmp_fmu, "w") as dst:
                    for info in src.infolist():
                        if info.filename == member:
                            new_info = zipfile.ZipInfo(info.filename, date_time=info.date_time)
                            new_info.compress_type = zipfile.ZIP_DEFLATED
                            new_info.external_attr = info.external_attr
                            dst.writestr(new_info, so_bytes)
                        else:
                            dst.writestr(info, src.read(info.filename))
                os.replace(tmp_fmu, fmu_path)
            except BaseException:
                Path(tmp_fmu).unlink(missing_ok=True)
                raise


def libpython_path() -> Path:
    """Path of the shared libpython of the running interpreter (``LIBDIR/LDLIBRARY``)."""
    libdir = sysconfig.get_config_var("LIBDIR") or ""
    ldlibrary = sysconfig.get_config_var("LDLIBRARY") or ""
    path = Path(libdir) / ldlibrary
    if ".so" not in ldlibrary or not path.is_file():
        raise RuntimeError(
            f"no shared libpython found ({path}); a C host needs a Python built with "
            "--enable-shared"
        )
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
