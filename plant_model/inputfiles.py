"""Opening a user's file, bounded: regular files only, a size limit per kind (docs/limits.md §1).

Every reader of a file a user names (CSV references, identification records and
excitations, TOML parameter, system, sweep and signal files) opens it here: the path is
``stat``-ed before it is opened and refused unless it is a regular file (a FIFO would block
the reader forever, ``/dev/zero`` never ends, a folder is not a file), then refused when it
is larger than the limit of its kind (:data:`MAX_BYTES`), opened without blocking and
checked again on the open descriptor (a file swapped for a FIFO between the two). TOML
text is parsed here too: nesting deeper than :data:`MAX_TOML_DEPTH` levels and integers
too long for Python (RecursionError, ValueError inside :mod:`tomllib`) are one-line
refusals like any other TOML error.
"""

from __future__ import annotations

import os
import stat
import tomllib
from typing import Any, BinaryIO

__all__ = ["MAX_BYTES", "MAX_TOML_DEPTH", "open_regular", "read_regular", "loads_toml", "toml_depth_problem"]

# The largest file of each kind, bytes (docs/limits.md §1). A reference or record row is
# at most one line of CSV_MAX_LINE bytes; a TOML file of ours is a few kB.
MAX_BYTES: dict[str, int] = {
    "reference": 256 << 20,
    "record": 256 << 20,
    "toml": 4 << 20,
}
MAX_TOML_DEPTH = 16  # arrays and inline tables inside each other

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _not_regular(mode: int) -> str | None:
    """What a non-regular file is ("a FIFO (named pipe)"), or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    return next((name for test, name in _KINDS if test(mode)), "not a regular file")


def _check(origin: str, what: str, prefix: str, st: os.stat_result, max_bytes: int, error: type[Exception]) -> None:
    kind = _not_regular(st.st_mode)
    if kind is not None:
        raise error(f"{origin}: {prefix}it is {kind}, not a regular file (a {what} must be a file)")
    if st.st_size > max_bytes:
        raise error(
            f"{origin}: {prefix}it is {st.st_size} bytes, more than the limit of {max_bytes} bytes for a {what}"
        )


def open_regular(
    path: str | os.PathLike[str], what: str, kind: str, error: type[Exception], prefix: str = ""
) -> BinaryIO:
    """``path`` opened for binary reading if it is a regular file within ``MAX_BYTES[kind]``.

    ``what`` names the file in messages ("CSV reference"), ``prefix`` starts their text
    after the path; ``error`` is the exception raised (one line naming the path and the
    problem). An OSError (missing, no permission) is the caller's to word.
    """
    origin = os.fsdecode(path)
    limit = MAX_BYTES[kind]
    _check(origin, what, prefix, os.stat(path), limit, error)
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    try:
        _check(origin, what, prefix, os.fstat(fd), limit, error)
    except BaseException:
        os.close(fd)
        raise
    return os.fdopen(fd, "rb")


def read_regular(path: str | os.PathLike[str], what: str, kind: str, error: type[Exception], prefix: str = "") -> bytes:
    """The bytes of ``path`` (see :func:`open_regular`); a file that grew past the limit is refused."""
    limit = MAX_BYTES[kind]
    with open_regular(path, what, kind, error, prefix) as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise error(f"{os.fsdecode(path)}: {prefix}more than the limit of {limit} bytes for a {what}")
    return data


def toml_depth_problem(value: Any, limit: int = MAX_TOML_DEPTH) -> str | None:
    """Why ``value`` (parsed TOML) nests too deeply, or None; iterative (no recursion)."""
    stack: list[tuple[Any, int]] = [(value, 0)]
    while stack:
        item, depth = stack.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else ()
        for child in children:
            if isinstance(child, dict | list):
                if depth + 1 > limit:
                    return f"arrays or tables nested more than {limit} levels deep"
                stack.append((child, depth + 1))
    return None


def loads_toml(text: str, origin: str, error: type[Exception]) -> dict[str, Any]:
    """``tomllib.loads(text)``, every failure one line: ``{origin}: not valid TOML: …``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{origin}: not valid TOML: {exc}") from None
    except RecursionError:
        raise error(f"{origin}: not valid TOML: nested too deeply (at most {MAX_TOML_DEPTH} levels)") from None
    except ValueError as exc:  # an integer of more digits than Python converts
        raise error(f"{origin}: not valid TOML: {str(exc).splitlines()[0]}") from None
    problem = toml_depth_problem(data)
    if problem is not None:
        raise error(f"{origin}: not valid here: {problem}")
    return data
