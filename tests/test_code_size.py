"""Size limits that keep the code easy to change (issue 13): no class with more than 15 methods and no function
longer than 80 lines in ``smartweldd/``. ``KNOWN`` would hold one still over, with its size (it may shrink,
never grow, and nothing new may join it); today it is empty, so the limits hold everywhere."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "smartweldd"
MAX_METHODS = 15
MAX_LINES = 80

#: "path:qualified name" -> methods (classes) or lines (functions), as measured when the limit came in
KNOWN: dict[str, int] = {}


def measure() -> dict[str, int]:
    """Every class over MAX_METHODS and function over MAX_LINES, as ``KNOWN`` spells them."""
    over: dict[str, int] = {}
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG).as_posix()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef):
                n = sum(isinstance(b, ast.FunctionDef | ast.AsyncFunctionDef) for b in node.body)
                if n > MAX_METHODS:
                    over[f"{rel}:{node.name}"] = n
            elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > MAX_LINES:
                    over[f"{rel}:{node.name}"] = n
    return over


def test_no_class_or_function_grows_past_the_limits() -> None:
    over = measure()
    new = {k: v for k, v in over.items() if k not in KNOWN}
    assert not new, f"over {MAX_METHODS} methods / {MAX_LINES} lines: {new}"
    grown = {k: (KNOWN[k], v) for k, v in over.items() if v > KNOWN[k]}
    assert not grown, f"grew (known, now): {grown}"


def test_the_daemon_parts_are_within_the_limits() -> None:
    assert not {k for k in measure() if k.startswith("daemon/")}
