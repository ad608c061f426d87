"""Every user error of the package, found by walking its source, and the table of them in ``docs/errors.md``
written from a test run's log of the errors the command line reported:

    rm -f /tmp/errors.jsonl; NERF_LAB_REPORTED_ERRORS=/tmp/errors.jsonl python -m pytest
    python tests/error_table.py /tmp/errors.jsonl > docs/errors.md
"""

from __future__ import annotations

import ast
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS_TABLE = "docs/errors.md"
ERROR_CLASSES = {"UserInputError", "DatasetFormatError", "SceneSpecError"}


def construct_sites(package: Path = ROOT / "nerf_lab") -> dict[str, str]:
    """``{"nerf_lab/x.py:line": "Class.function"}`` for every call of a user-error class, in source order."""
    sites = {}

    def visit(node: ast.AST, path: str, scope: list[str]) -> None:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            scope = [*scope, node.name]
        if isinstance(node, ast.Call) and (getattr(node.func, "id", None)
                                           or getattr(node.func, "attr", None)) in ERROR_CLASSES:
            sites[f"{path}:{node.lineno}"] = ".".join(scope) or "<module>"
        for child in ast.iter_child_nodes(node):
            visit(child, path, scope)

    for path in sorted(package.rglob("*.py")):
        visit(ast.parse(path.read_text(encoding="utf-8")), path.relative_to(ROOT).as_posix(), [])
    return sites


def site_ids(sites: dict[str, str]) -> dict[str, str]:
    """A name for each site that survives edits elsewhere in its file: ``"nerf_lab/x.py function #k"``, k
    counting the user errors of that function in source order."""
    ids, counts = {}, {}
    for site, function in sites.items():
        key = f"{site.rsplit(':', 1)[0]} {function}"
        counts[key] = counts.get(key, 0) + 1
        ids[site] = f"{key} #{counts[key]}"
    return ids


_TEMP = re.compile(r"/(?:tmp|var/folders)/\S*?pytest-\d+/[^/\s]+/")


def _shown(text: str) -> str:
    """A test's temporary dirs dropped (relative paths), pipes escaped, for one markdown cell."""
    return _TEMP.sub("", text).replace("|", "\\|").replace("\n", " ")


def table(log_lines: list[str]) -> str:
    first: dict[str, dict] = {}
    for line in log_lines:
        if line.strip():
            record = json.loads(line)
            first.setdefault(record["site"], record)
    sites = construct_sites()
    rows = ["# Every user error", "",
            "Each expression in nerf_lab that builds a user error (`UserInputError`, `DatasetFormatError`,",
            "`SceneSpecError`): a command from the test suite that triggers it, and the one line it prints",
            "(`error: …`, exit status 2). Paths are the tests' temporary files, shown relative. Written by",
            "`tests/error_table.py` from a whole test run (`tests/test_user_error_walk.py` checks that every",
            "error is here and that a test reaches each one through the command line):", "",
            "```bash", "rm -f /tmp/errors.jsonl; NERF_LAB_REPORTED_ERRORS=/tmp/errors.jsonl python -m pytest",
            "python tests/error_table.py /tmp/errors.jsonl > docs/errors.md", "```", "",
            "| error | command | message |", "|---|---|---|"]
    for site, name in site_ids(sites).items():
        record = first.get(site)
        command = f"`{_shown(record['command'])}`" if record else "(no test reaches it)"
        message = f"`error: {_shown(record['message'])}`" if record else ""
        rows.append(f"| `{name}` | {command} | {message} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    sys.stdout.write(table(Path(sys.argv[1]).read_text(encoding="utf-8").splitlines()))
