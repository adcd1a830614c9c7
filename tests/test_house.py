"""House rules that CI enforces on the package code (realtime/ and offline/).

- no function longer than :data:`MAX_FUNCTION_LINES` lines of code (blank lines, comment
  lines and the docstring not counted; nested functions count in their parent too);
- every package module can be imported on its own (no import cycles at import time).

The import layering itself is checked by import-linter (``.importlinter``), complexity
and statement counts by ruff (``C901``, ``PLR0915`` in ``pyproject.toml``).
"""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = {"realtime": "learn2dance.realtime", "offline": "learn2dance.offline"}
MAX_FUNCTION_LINES = 80


def function_code_lines(source: str, node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of code of a function: physical lines from ``def`` to its end, less blank
    lines, comment-only lines and the docstring."""
    doc: tuple[int, int] | None = None
    first = node.body[0] if node.body else None
    if (
        isinstance(first, ast.Expr)
        and isinstance(first.value, ast.Constant)
        and isinstance(first.value.value, str)
    ):
        doc = (first.lineno, first.end_lineno or first.lineno)
    lines = source.splitlines()[node.lineno - 1 : node.end_lineno]
    n = 0
    for lineno, line in enumerate(lines, start=node.lineno):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if doc is not None and doc[0] <= lineno <= doc[1]:
            continue
        n += 1
    return n


def long_functions(root: Path, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """``path:line name (N lines)`` for every function under ``root`` over ``limit``."""
    found = []
    for path in sorted(root.rglob("*.py")):
        source = path.read_text(encoding="utf-8")
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = function_code_lines(source, node)
                if n > limit:
                    rel = path.relative_to(REPO)
                    found.append(f"{rel}:{node.lineno} {node.name} ({n} lines)")
    return found


def test_function_length_counter_counts_code_only() -> None:
    src = 'def f():\n    """Doc.\n\n    more doc\n    """\n    # note\n\n    a = 1\n    return a\n'
    node = ast.parse(src).body[0]
    assert function_code_lines(src, node) == 3  # def, a = 1, return


def test_function_length_counter_flags_a_long_function() -> None:
    src = "def f():\n" + "".join(f"    x{i} = {i}\n" for i in range(MAX_FUNCTION_LINES))
    assert function_code_lines(src, ast.parse(src).body[0]) == MAX_FUNCTION_LINES + 1


@pytest.mark.parametrize("folder", sorted(PACKAGES))
def test_no_function_over_the_limit(folder: str) -> None:
    long = long_functions(REPO / folder)
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines of code:\n" + "\n".join(long)


def _modules(folder: str) -> list[str]:
    out = []
    for path in sorted((REPO / folder).rglob("*.py")):
        parts = list(path.relative_to(REPO / folder).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append(".".join([PACKAGES[folder], *parts]))
    return out


@pytest.mark.parametrize("module", _modules("realtime") + _modules("offline"))
def test_every_module_imports_on_its_own(module: str) -> None:
    importlib.import_module(module)
