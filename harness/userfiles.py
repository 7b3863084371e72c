"""Reading the user's TOML files strictly: one-line errors naming the file, the item, the problem.

Shared by system descriptions (:mod:`harness.system_file`) and sweep files
(:mod:`harness.sweep.spec`): a file that cannot be read (missing, a folder, no
permission), is not UTF-8 (the line and the byte), is empty, or is not valid TOML; an
unknown key or section, refused with a "did you mean" (difflib) and the allowed names;
an output folder that is a file (or an output file that is a folder).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ..plant_model.inputfiles import loads_toml, read_regular
from .errors import HarnessError

__all__ = ["read_toml", "decode_utf8", "suggestion", "check_keys", "output_folder", "output_file"]


def _reason(exc: OSError) -> str:
    if isinstance(exc, IsADirectoryError):
        return "is a folder, not a file"
    if isinstance(exc, FileNotFoundError):
        return "does not exist"
    if isinstance(exc, PermissionError):
        return "cannot be read (permission denied)"
    return f"cannot be read ({exc.strerror or exc})"


def decode_utf8(data: bytes, name: str, error: type[Exception]) -> str:
    """``data`` as UTF-8 text (a leading BOM dropped), or ``error`` naming the line and the byte."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        byte = data[exc.start : exc.start + 1].hex()
        raise error(f"{name}: line {line}: not UTF-8 text (byte 0x{byte}); save the file as UTF-8") from None


def read_toml(path: str | Path, what: str, error: type[Exception]) -> dict[str, Any]:
    """Parse the TOML file ``path`` (``what`` names it in messages, e.g. "system description").

    A regular file of at most ``MAX_BYTES["toml"]`` bytes, nesting at most
    ``MAX_TOML_DEPTH`` levels (:mod:`plant_model.inputfiles`, docs/limits.md §1).
    """
    file = Path(path)
    try:
        data = read_regular(file, what, "toml", error)
    except OSError as exc:
        raise error(f"{what} {str(file)!r} {_reason(exc)}") from None
    text = decode_utf8(data, str(file), error)
    if not text.strip():
        raise error(f"{file}: empty file (not a {what})")
    return loads_toml(text, str(file), error)


def suggestion(name: str, choices: Iterable[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices``, or an empty string."""
    hint = difflib.get_close_matches(str(name), sorted(choices), n=1)
    return f" (did you mean {hint[0]!r}?)" if hint else ""


def check_keys(where: str, table: Mapping[str, Any], allowed: Iterable[str], error: type[Exception]) -> None:
    """Refuse the first key (or section: a table is a key too) of ``table`` not in ``allowed``,
    naming it with a suggestion; ``where`` ("" at a file's top level) prefixes the message.
    """
    names = sorted(allowed)
    prefix = f"{where}: " if where else ""
    for key in table:
        if key not in names:
            raise error(f"{prefix}unknown key {key!r}{suggestion(key, names)}; allowed: {', '.join(names)}")


def output_folder(path: str | Path, option: str = "--out") -> Path:
    """The folder ``path`` (created if missing); refused naming ``option`` if it is a file."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise HarnessError(f"{option} {str(out)!r} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise HarnessError(f"{option} {str(out)!r}: cannot create the folder ({exc.strerror or exc})") from None
    return out


def output_file(path: str | Path, option: str = "--out") -> Path:
    """The file ``path`` to write (its folder created); refused naming ``option`` if it is a folder."""
    out = Path(path)
    if out.is_dir():
        raise HarnessError(f"{option} {str(out)!r} is a folder, not a file")
    output_folder(out.parent, f"{option} {str(out)!r}: its folder")
    return out
