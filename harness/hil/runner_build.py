"""Building the native HIL runner (``harness/hil/c/``; docs/hil-realtime.md §2) for this machine.

The runner is one C program, compiled with gcc on first use (or by ``make fmus``) into the
user cache folder, named by the hash of its sources and flags, so a changed source is
rebuilt and concurrent processes see a whole executable or none. The FMI headers come from
the pinned fmpy package's ``c-code/`` folder.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import fmpy

from ..errors import HarnessError

__all__ = ["SOURCE_DIR", "FLAGS", "runner_path", "build_runner", "ensure_runner", "fmi_headers"]

SOURCE_DIR = Path(__file__).resolve().parent / "c"
FLAGS = ("-std=c11", "-D_GNU_SOURCE", "-O2", "-Wall", "-Wextra", "-Werror")
LIBS = ("-ldl", "-lm")


def fmi_headers() -> Path:
    """fmpy's ``c-code/`` folder: the FMI 2.0 and 3.0 headers the runner includes."""
    return Path(fmpy.__file__).resolve().parent / "c-code"


def _sources() -> list[Path]:
    return sorted(SOURCE_DIR.glob("*.c"))


def runner_path() -> Path:
    """Where the compiled runner lives: the user cache folder, named by the hash of sources and flags."""
    from platformdirs import user_cache_dir

    h = hashlib.sha256("\0".join(FLAGS + LIBS).encode())
    for p in sorted(SOURCE_DIR.glob("*.[ch]")):
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return Path(user_cache_dir("stage6dof")) / f"s6d_runner-{h.hexdigest()[:16]}"


def build_runner(target: Path | None = None) -> Path:
    """Compile the runner (``-Wall -Wextra -Werror``) to ``target`` (default :func:`runner_path`)."""
    target = runner_path() if target is None else Path(target)
    gcc = shutil.which("gcc")
    if gcc is None:
        raise HarnessError("the native HIL runner needs gcc (apt-get install gcc), or use --runner python")
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=target.name + ".", dir=target.parent)
    os.close(fd)
    cmd = [gcc, *FLAGS, f"-I{fmi_headers()}", "-o", tmp, *map(str, _sources()), *LIBS]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise HarnessError(f"the native HIL runner does not compile: {' '.join(proc.stderr.split())[:600]}")
    os.chmod(tmp, 0o755)
    os.replace(tmp, target)
    return target


def ensure_runner() -> Path:
    """The runner's executable, compiled first if this source version has none yet."""
    path = runner_path()
    return path if path.is_file() else build_runner(path)


if __name__ == "__main__":  # make fmus: python -m stage6dof.harness.hil.runner_build
    print(f"native HIL runner: {ensure_runner()}")
