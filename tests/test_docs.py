"""The documentation is the project's own and holds together (docs/README.md).

- every ``docs/<page>.md §N`` that code, tests and pages cite names a page that exists and a
  numbered section ``## N. …`` in it;
- every relative link of README.md and docs/ reaches a file, and every ``#anchor`` a heading
  of that file (GitHub's anchor rule);
- no tracked file points at notes outside the repository;
- docs/README.md and the README's table index every page of docs/;
- the README's fmpy example is examples/fmpy_loop.py, verbatim.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
CITATION = re.compile(r"docs/([\w/-]+\.md) §(\d+)")
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
HEADING = re.compile(r"^(#{1,6}) (.+?)\s*$", re.M)
SECTION = re.compile(r"^#{2,3} (\d+)\. ", re.M)
# the team's notes live beside the repository, never in it: nothing may point there
OUTSIDE = re.compile(r"\.\./shared|\b(?:MODEL|INTERFACES|TOOLCHAIN|STYLE)(?:\.md| §)")


def tracked() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        pytest.skip("not a git checkout: the tracked files are unknown")
    return [ROOT / n for n in out.stdout.splitlines() if (ROOT / n).is_file()]


def texts() -> dict[Path, str]:
    out = {}
    for p in tracked():
        if p.suffix in {".py", ".c", ".h", ".md", ".toml", ".txt", ".csv", ".cfg"} or p.name in {"Makefile", "run"}:
            try:
                out[p] = p.read_text(encoding="utf-8")
            except UnicodeDecodeError:
                continue
    return out


def anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]", "", heading).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    body = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    for _, title in HEADING.findall(body):
        a = anchor(title)
        n = seen.get(a, 0)
        seen[a] = n + 1
        out.add(a if n == 0 else f"{a}-{n}")
    return out


def test_every_cited_section_exists():
    sections = {p.relative_to(DOCS).as_posix(): set(SECTION.findall(p.read_text())) for p in DOCS.rglob("*.md")}
    missing = []
    for path, text in texts().items():
        for page, number in CITATION.findall(text):
            if number not in sections.get(page, set()):
                missing.append(f"{path.relative_to(ROOT)}: docs/{page} §{number}")
    assert not missing, "\n".join(sorted(set(missing)))


def test_nothing_points_outside_the_repository():
    hits = [
        f"{p.relative_to(ROOT)}:{i}: {line.strip()}"
        for p, text in texts().items()
        if p.name != "test_docs.py"
        for i, line in enumerate(text.splitlines(), 1)
        if OUTSIDE.search(line)
    ]
    assert not hits, "\n".join(hits)


def _pages() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.rglob("*.md"))]


@pytest.mark.parametrize("page", _pages(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_links_reach_files_and_headings(page):
    bad = []
    body = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    for target in LINK.findall(body):
        if re.match(r"[a-z]+:", target):
            continue  # an address outside the repository
        file_part, _, fragment = target.partition("#")
        dest = (page.parent / file_part).resolve() if file_part else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
            bad.append(f"{target}: no heading #{fragment} in {dest.relative_to(ROOT)}")
    assert not bad, "\n".join(bad)


def test_every_page_is_indexed():
    pages = {p.name for p in DOCS.glob("*.md")} - {"README.md"}
    index = (DOCS / "README.md").read_text(encoding="utf-8")
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert {p for p in pages if f"]({p})" not in index} == set()
    assert {p for p in pages if f"](docs/{p})" not in readme} == set()


def test_readme_fmpy_example_is_the_example_file():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    example = (ROOT / "examples" / "fmpy_loop.py").read_text(encoding="utf-8")
    assert example in blocks


def test_license_is_shipped_and_declared():
    text = (ROOT / "LICENSE").read_text(encoding="utf-8")
    pyproject = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    assert "Permission is hereby granted" in text or "Apache License" in text
    declared = re.search(r"^license\s*=\s*(.+)$", pyproject, flags=re.M)
    assert declared is not None and ("MIT" in declared.group(1)) == ("Permission is hereby granted" in text)
