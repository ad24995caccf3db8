"""Report the code-shape limits of the house (issue 15): functions over 100 lines (outside
planning/batched.py), public functions with more than 10 parameters, modules without an opening
docstring. Exit status 1 when any is found.

    python tools/code_shape.py [src/gpgrasp]
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

MAX_LINES = 100
MAX_PARAMS = 10
EXEMPT = {"planning/batched.py"}


def check(root: Path) -> list[str]:
    problems = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root).as_posix()
        tree = ast.parse(path.read_text())
        if ast.get_docstring(tree) is None:
            problems.append(f"{rel}: no module docstring")
        for node in ast.walk(tree):
            if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                continue
            lines = node.end_lineno - node.lineno + 1
            if lines > MAX_LINES and rel not in EXEMPT:
                problems.append(f"{rel}:{node.lineno}: {node.name} has {lines} lines")
            a = node.args
            params = [p.arg for p in (*a.posonlyargs, *a.args, *a.kwonlyargs) if p.arg not in ("self", "cls")]
            if not node.name.startswith("_") and len(params) > MAX_PARAMS:
                problems.append(f"{rel}:{node.lineno}: {node.name} has {len(params)} parameters")
    return problems


def main(argv: list[str]) -> int:
    root = Path(argv[0] if argv else Path(__file__).resolve().parents[1] / "src" / "gpgrasp")
    problems = check(root)
    for p in problems:
        print(p)
    print(f"{len(problems)} problem(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
