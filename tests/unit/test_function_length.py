"""Every function in shared/ reads at once: at most 60 lines from its `def` to its last line."""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCOPE = ("shared", "agent", "worldsim", "coordinator")
MAX_LINES = 60


def _long_functions(source: str, name: str) -> list[str]:
    """`name:line function (n lines)` for each function or method longer than MAX_LINES."""
    out = []
    for n in ast.walk(ast.parse(source, name)):
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = n.end_lineno - n.lineno + 1
            if length > MAX_LINES:
                out.append(f"{name}:{n.lineno} {n.name} ({length} lines)")
    return out


def test_no_function_is_longer_than_60_lines():
    files = sorted(p for pkg in SCOPE for p in (ROOT / pkg).rglob("*.py"))
    assert files
    bad = [f for p in files
           for f in _long_functions(p.read_text(encoding="utf-8"), str(p.relative_to(ROOT)))]
    assert not bad, f"functions over {MAX_LINES} lines:\n" + "\n".join(bad)


def test_the_checker_counts_from_def_to_last_line_and_sees_nested_functions():
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_LINES - 1))
    assert _long_functions("def f():\n" + body, "probe.py") == []
    nested = "def outer():\n    def inner():\n" + textwrap.indent(body, "    ")
    assert _long_functions(nested, "probe.py") == [f"probe.py:1 outer ({MAX_LINES + 1} lines)"]
