"""House rules that CI enforces on the package code (realtime/ and offline/) and on the
benchmark scripts (tests/benchmarks/).

- no function longer than :data:`MAX_FUNCTION_LINES` physical lines, counted from its
  ``def`` line to its last line, docstring, comments and blank lines included (decorators
  not counted; a nested function counts in its parent too);
- every package module can be imported on its own (no import cycles at import time).

The import layering itself is checked by import-linter (``.importlinter``), complexity
and statement counts by ruff (``C901``, ``PLR0915`` in ``pyproject.toml``).
"""

from __future__ import annotations

import ast
import importlib
import warnings
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = {"realtime": "learn2dance.realtime", "offline": "learn2dance.offline"}
CHECKED = ("realtime", "offline", "tests/benchmarks")
MAX_FUNCTION_LINES = 80

#: functions still over the limit, ``"path::name"``, while their split is under way on
#: another branch. The length test only reports them; the stale-entry test fails once one
#: is short enough (or gone), so remove each entry when its split is merged.
PENDING_SPLIT: frozenset[str] = frozenset()


def function_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Physical lines of a function: from its ``def`` line to its last line, inclusive
    (docstring, comments and blank lines inside it count; decorators do not)."""
    return (node.end_lineno or node.lineno) - node.lineno + 1


def long_functions(
    root: Path, limit: int = MAX_FUNCTION_LINES, base: Path = REPO
) -> dict[str, int]:
    """``{"path::name": lines}`` for every function under ``root`` over ``limit`` lines
    (path relative to ``base``, the repository)."""
    found = {}
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = function_lines(node)
                if n > limit:
                    found[f"{path.relative_to(base).as_posix()}::{node.name}"] = n
    return found


def test_function_length_counts_physical_lines() -> None:
    src = (
        "@decorator\n"
        'def f():\n    """Doc.\n\n    more doc\n    """\n    # note\n\n    a = 1\n    return a\n'
        "\n\nx = 2\n"
    )
    node = ast.parse(src).body[0]
    assert function_lines(node) == 9  # def .. return a: docstring, comment, blank included


def test_function_length_flags_a_long_function_with_a_long_docstring(tmp_path: Path) -> None:
    body = "    pass\n"
    doc = '    """' + "\n" * (MAX_FUNCTION_LINES - 2) + '    """\n'  # def + doc = the limit
    ok = "def ok():\n" + doc
    over = "def over():\n" + doc + body
    (tmp_path / "m.py").write_text(ok + "\n\n" + over, encoding="utf-8")
    assert function_lines(ast.parse(ok).body[0]) == MAX_FUNCTION_LINES
    assert long_functions(tmp_path, base=tmp_path) == {"m.py::over": MAX_FUNCTION_LINES + 1}


@pytest.mark.parametrize("folder", CHECKED)
def test_no_function_over_the_limit(folder: str) -> None:
    found = long_functions(REPO / folder)
    pending = {k: n for k, n in found.items() if k in PENDING_SPLIT}
    long = [f"{k} ({n} lines)" for k, n in found.items() if k not in PENDING_SPLIT]
    if pending:
        warnings.warn(
            f"PENDING_SPLIT: still over {MAX_FUNCTION_LINES} lines: "
            + ", ".join(f"{k} ({n})" for k, n in pending.items()),
            stacklevel=1,
        )
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(long)


def test_pending_split_has_no_stale_entry() -> None:
    found: dict[str, int] = {}
    for folder in CHECKED:
        found.update(long_functions(REPO / folder))
    stale = sorted(PENDING_SPLIT - set(found))
    assert not stale, (
        f"now within {MAX_FUNCTION_LINES} lines (or gone): remove from PENDING_SPLIT: {stale}"
    )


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
