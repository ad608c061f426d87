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

#: User errors no command can reach, and why (the walk does not ask a test for them).
_WRITER = ("a capture writer's check of the Blender scene it converts: only nerf_lab.tools.simulate format=... calls "
           "it, on the scene it has just written")
UNREACHABLE: dict[str, str] = {
    "nerf_lab/data/blender.py blender_frames #1": _WRITER,
    "nerf_lab/data/blender.py blender_views #1": _WRITER,
    "nerf_lab/data/colmap.py _read_bytes #1": "find_model returns only model files that exist",
    "nerf_lab/data/colmap.py _suffix #1": "find_model names only .bin and .txt files (the writers call it too)",
    "nerf_lab/data/colmap.py camera_intrinsics #1": "read_cameras reads exactly the model's parameter count "
                                                    "(binary) or refuses another count (text)",
    "nerf_lab/data/captures.py load_capture_split #1": "every reader gives a train, a val and a test split",
    "nerf_lab/data/captures.py load_capture_split #3": "every reader checks that each image exists as it reads "
                                                       "the cameras",
}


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


_TEMP = re.compile(r"/(?:tmp|var/folders)/(?:\S*?pytest-\d+/[^/\s]+|tmp\w+)/")
_TEMP_DIR = re.compile(r"/(?:tmp|var/folders)/(?:\S*?pytest-\d+/[^/\s'\"]+|tmp\w+)")  # a test's dir itself


def _shown(text: str) -> str:
    """A test's temporary dirs dropped (relative paths), pipes escaped, for one markdown cell."""
    text = _TEMP_DIR.sub("DIR", _TEMP.sub("", text))
    return text.replace("|", "\\|").replace("\n", " ")


def table(log_lines: list[str], pre_checked: dict[str, list[str]], unreachable: dict[str, str]) -> str:
    first: dict[str, dict] = {}
    for line in log_lines:
        if line.strip():
            record = json.loads(line)
            first.setdefault(record["site"], record)
    sites = construct_sites()
    rows = ["# Every user error", "",
            "Each expression in nerf_lab that builds a user error (`UserInputError`, `DatasetFormatError`,",
            "`SceneSpecError`): a command from the test suite that triggers it, and the one line it prints",
            "(`error: …`, exit status 2). Paths are the tests' temporary files, shown relative. A constructor's",
            "own check that the config checks reach first is marked *pre-checked* (its command gets the config",
            "check's line); one no command can reach says why. Written by `tests/error_table.py` from a whole",
            "test run (`tests/test_user_error_walk.py` checks that every error is here and that a test reaches",
            "each one through the command line):", "",
            "```bash", "rm -f /tmp/errors.jsonl; NERF_LAB_REPORTED_ERRORS=/tmp/errors.jsonl python -m pytest",
            "python tests/error_table.py /tmp/errors.jsonl > docs/errors.md", "```", "",
            "| error | command | message |", "|---|---|---|"]
    for site, name in site_ids(sites).items():
        record = first.get(site)
        if record:
            command, message = f"`{_shown(record['command'])}`", f"`{_shown(record['message'])}`"
        elif name in pre_checked:
            command, message = f"`python train.py {' '.join(pre_checked[name])}`", "*pre-checked* by the config checks"
        elif name in unreachable:
            command, message = "(none)", f"*unreachable*: {_shown(unreachable[name])}"
        else:
            command, message = "(no test reaches it)", ""
        rows.append(f"| `{name}` | {command} | {message} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    from test_user_errors import PRE_CHECKED

    sys.stdout.write(table(Path(sys.argv[1]).read_text(encoding="utf-8").splitlines(), PRE_CHECKED, UNREACHABLE))
