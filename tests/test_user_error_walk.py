"""The walk over every user error: each expression in the package that builds a user error
(:class:`~nerf_lab.errors.UserInputError` and its subclasses ``DatasetFormatError`` and ``SceneSpecError``) is
reached by some test of the default suite through the command line — the error got to the one-line
``error: …`` of :func:`nerf_lab.cli.exit_on_user_error` (or ``nerf_lab.simulate``'s), which notes its site.
A site no test reaches is a message nobody has seen: the test names each one."""

from __future__ import annotations

import ast
import os
from pathlib import Path

import pytest
from conftest import ROOT, WHOLE_DEFAULT_SUITE

from nerf_lab.errors import REPORTED_ERRORS_ENV

ERROR_CLASSES = {"UserInputError", "DatasetFormatError", "SceneSpecError"}


def construct_sites(package: Path = ROOT / "nerf_lab") -> dict[str, str]:
    """``{"nerf_lab/x.py:line": "its message's first words"}`` for every call of a user-error class."""
    sites = {}
    for path in sorted(package.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            name = getattr(node.func, "id", None) or getattr(node.func, "attr", None)
            if name in ERROR_CLASSES:
                message = ast.unparse(node.args[0]) if node.args else ""
                sites[f"{path.relative_to(ROOT).as_posix()}:{node.lineno}"] = message[:90]
    return sites


def test_the_walk_finds_the_sites_it_should():
    sites = construct_sites()
    assert len(sites) > 150  # the readers, the checks, the report: a walk that finds few has lost its way
    assert any(s.startswith("nerf_lab/config_checks.py:") for s in sites)
    assert any(s.startswith("nerf_lab/data/scene_spec.py:") for s in sites)


def test_every_user_error_is_reached_through_the_command_line(request):
    if not request.config.stash.get(WHOLE_DEFAULT_SUITE, False):
        pytest.skip("judges a whole default run (python -m pytest): the other tests reach the errors")
    reported = set(Path(os.environ[REPORTED_ERRORS_ENV]).read_text(encoding="utf-8").split())
    sites = construct_sites()
    untested = {site: message for site, message in sites.items() if site not in reported}
    assert not untested, f"{len(untested)} of {len(sites)} user errors no test reaches through the command line:\n" + \
        "\n".join(f"  {site}  {message}" for site, message in sorted(untested.items()))
