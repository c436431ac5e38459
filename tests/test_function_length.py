"""Every function of the library and the CLI reads on one screen: its body, without its docstring, is at
most :data:`MAX_BODY_LINES` lines."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The longest function body allowed, in lines (the docstring not counted).
MAX_BODY_LINES = 80


def _body_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """The lines from a function's first statement after its docstring to its end."""
    body = node.body
    first = body[0]
    if len(body) > 1 and isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
        if isinstance(first.value.value, str):
            first = body[1]
    assert node.end_lineno is not None
    return node.end_lineno - first.lineno + 1


def test_no_function_body_is_longer_than_the_limit() -> None:
    long = []
    for path in sorted([*(ROOT / "sb3_cpesfa").rglob("*.py"), *(ROOT / "cli").rglob("*.py")]):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = _body_lines(node)
                if lines > MAX_BODY_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines} lines)")
    assert not long, f"functions with a body over {MAX_BODY_LINES} lines: " + ", ".join(long)
