"""The variable tables of ``docs/fmus/<FMU>.md``, written from the interfaces (docs/fmus/README.md §1).

``python -m stage6dof.fmus.doc_tables`` rewrites them; ``--check`` exits 1 naming each
stale file (a test runs it). Never edit those files by hand: edit ``fmus/interfaces/``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .interfaces import Interface, interfaces
from .interfaces.spec import Group
from .md_fmi2 import number_text

__all__ = ["table", "doc_path", "stale", "main"]

DOCS = Path(__file__).resolve().parent.parent / "docs" / "fmus"
FROM_FILE = "parameter file"


def doc_path(fmu: Interface, folder: Path = DOCS) -> Path:
    return folder / f"{fmu.name}.md"


def _fmi3_names(fmu: Interface) -> list[str]:
    out: list[str] = []
    for m in fmu.members:
        if isinstance(m, Group) and m.array:
            out += [f"{m.array}[{i}]" for i in range(len(m.variables))]
        else:
            out += [v.name for v in (m.variables if isinstance(m, Group) else (m,))]
    return out


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def table(fmu: Interface) -> str:
    """The Markdown page of one FMU: what it is, its flags, default experiment and variables."""
    lines = [
        f"# {fmu.name}",
        "",
        "<!-- Written by python -m stage6dof.fmus.doc_tables from fmus/interfaces: do not edit. -->",
        "",
        f"{fmu.description}.",
        "",
        f"- Kinds: {', '.join(fmu.kinds)}.",
        f"- canHandleVariableCommunicationStepSize: {'true' if fmu.variable_step else 'false'} in every kind.",
        f"- DefaultExperiment: startTime 0, stopTime {fmu.stop_time_s!r} s, stepSize the FMU's sample time "
        "(its `sample_time` start, else the parameter file's).",
        "- Start values marked *parameter file* come from the parameter file the FMU carries.",
        "",
        "| vr | name | FMI 3.0 | causality | variability | type | unit | start | min | max | description |",
        "|---:|---|---|---|---|---|---|---|---|---|---|",
    ]
    for vr, (var, name3) in enumerate(zip(fmu.variables, _fmi3_names(fmu), strict=True)):
        start = f"*{FROM_FILE}*" if callable(var.start) else "`" + (number_text(var.type, var.start) or '""') + "`"
        limits = ["" if x is None else number_text(var.type, x) for x in (var.minimum, var.maximum)]
        cells = [str(vr), f"`{var.name}`", f"`{name3}`", var.causality, var.variability, var.type]
        cells += [var.unit or "", start, *limits]
        lines.append("| " + " | ".join(_cell(c) for c in [*cells, var.description]) + " |")
    return "\n".join([*lines, ""])


def stale(folder: Path = DOCS) -> list[Path]:
    """The pages whose text is not what the interfaces give."""
    return [doc_path(f, folder) for f in interfaces() if not _same(doc_path(f, folder), table(f))]


def _same(path: Path, text: str) -> bool:
    return path.is_file() and path.read_text(encoding="utf-8") == text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m stage6dof.fmus.doc_tables", description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 naming each stale page, write nothing")
    parser.add_argument("--out", type=Path, default=DOCS, help="the folder of the pages (default docs/fmus)")
    args = parser.parse_args(argv)
    if args.check:
        for path in stale(args.out):
            print(f"{path}: stale; run python -m stage6dof.fmus.doc_tables")
        return 1 if stale(args.out) else 0
    args.out.mkdir(parents=True, exist_ok=True)
    for fmu in interfaces():
        doc_path(fmu, args.out).write_text(table(fmu), encoding="utf-8")
        print(doc_path(fmu, args.out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
