"""The codebase's shape: layers without cycles, short functions, one import name per module.

- The import graph of plant_model, controller, fmus and harness (every import, at module
  level or inside a function) has no cycle and no upward edge: plant_model ← controller ←
  fmus; harness imports fmus only to build FMUs (fmus.build, fmus.native, fmus.binary).
- No function is longer than 120 lines, and few are longer than 60.
- A package imported under its bare folder name (``import plant_model`` from the checkout)
  refuses: every module has one import name, ``stage6dof.<package>…``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plant_model", "controller", "fmus", "harness")
LAYER = {"plant_model": 0, "controller": 1, "fmus": 2, "harness": 3}
HARNESS_MAY_IMPORT_FROM_FMUS = {"stage6dof.fmus.build", "stage6dof.fmus.native", "stage6dof.fmus.binary"}
MAX_LINES, LONG_LINES, MAX_LONG = 120, 60, 8


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out["stage6dof." + ".".join(parts)] = path
    return out


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> list[str]:
    if node.level == 0:
        base = node.module or ""
    else:
        parts = module.split(".")
        keep = len(parts) - node.level + (1 if is_package else 0)
        base = ".".join(parts[:keep] + ([node.module] if node.module else []))
    return [base] + [f"{base}.{a.name}" for a in node.names]


def _edges() -> dict[str, set[str]]:
    mods = _modules()
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for mod, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                targets = _resolve(mod, path.name == "__init__.py", node)
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            edges[mod] |= {t for t in targets if t in mods and t != mod}
    return edges


def _cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(edges[m]):
            if state.get(n) == 1:
                return stack[stack.index(n) :] + [n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state and (found := visit(m)):
            return found
    return None


def _package(mod: str) -> str:
    return mod.split(".")[1]


def test_the_import_graph_has_no_cycle():
    edges = {m: {n for n in targets if not m.startswith(n + ".")} for m, targets in _edges().items()}
    cycle = _cycle(edges)
    assert cycle is None, " → ".join(cycle or [])


def test_no_upward_import():
    bad = []
    for mod, targets in _edges().items():
        for t in targets:
            src, dst = _package(mod), _package(t)
            if LAYER[dst] > LAYER[src]:
                bad.append(f"{mod} imports {t}")
            elif src == "harness" and dst == "fmus" and not any(t.startswith(x) for x in HARNESS_MAY_IMPORT_FROM_FMUS):
                bad.append(f"{mod} imports {t} (harness imports fmus only to build FMUs)")
    assert not bad, "\n".join(bad)


def test_functions_are_short():
    long, too_long = [], []
    for path in _modules().values():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                where = f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)"
                if n > MAX_LINES:
                    too_long.append(where)
                elif n > LONG_LINES:
                    long.append(where)
    assert not too_long, "\n".join(too_long)
    assert len(long) <= MAX_LONG, f"{len(long)} functions over {LONG_LINES} lines:\n" + "\n".join(long)


@pytest.mark.parametrize("package", PACKAGES)
def test_a_package_under_its_bare_name_refuses(package):
    proc = subprocess.run(
        [sys.executable, "-c", f"import {package}"], cwd=ROOT, capture_output=True, text=True, timeout=60, check=False
    )
    assert proc.returncode != 0
    assert f"import this package as stage6dof.{package}" in proc.stderr
