"""Compile C sources of the project into a shared object for ctypes tests (gcc)."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared")


def compile_shared(
    sources: Sequence[Path], out_dir: Path, *, include: Sequence[Path] = (), flags: Sequence[str] = ()
) -> Path:
    """gcc ``sources`` into ``out_dir/lib<hash>.so`` with the project's flags; returns its path.

    Skips the calling test (naming gcc) when gcc is not installed; fails it with gcc's
    message when compilation fails.
    """
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not installed: the C algorithm tests need it")
    cmd = [gcc, *CFLAGS, *flags, *(f"-I{p}" for p in include), *map(str, sources)]
    digest = hashlib.sha256("\0".join(cmd).encode()).hexdigest()[:12]
    out = Path(out_dir) / f"lib{digest}.so"
    proc = subprocess.run([*cmd, "-o", str(out), "-lm"], capture_output=True, text=True, check=False)
    assert proc.returncode == 0, f"{' '.join(cmd)}\n{proc.stderr}"
    return out
