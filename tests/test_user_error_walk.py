"""The walk over every user error: each expression in the package that builds a user error
(:class:`~nerf_lab.errors.UserInputError` and its subclasses ``DatasetFormatError`` and ``SceneSpecError``) is
reached by some test of the default suite through the command line — the error got to the one-line
``error: …`` of :func:`nerf_lab.tools.user_errors.exit_on_user_error` (or ``nerf_lab.tools.simulate``'s), which notes its site,
the command and the message. A site no test reaches is a message nobody has seen: the test names each one.
The table of every error in ``docs/errors.md`` is written from such a run (``tests/error_table.py``); a test
checks that it lists every site."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from conftest import ROOT, WHOLE_DEFAULT_SUITE
from error_table import DOCS_TABLE, UNREACHABLE, construct_sites, site_ids
from test_user_errors import PRE_CHECKED

from nerf_lab.errors import REPORTED_ERRORS_ENV


def test_the_walk_finds_the_sites_it_should():
    sites = construct_sites()
    assert len(sites) > 150  # the readers, the checks, the report: a walk that finds few has lost its way
    assert any(s.startswith("nerf_lab/training/config_checks.py:") for s in sites)
    assert any(s.startswith("nerf_lab/data/scene_spec.py:") for s in sites)
    ids = site_ids(sites)
    assert len(set(ids.values())) == len(sites)  # one id per site
    # the exceptions name sites that are there (an edit that moved one must move its entry)
    assert not set(PRE_CHECKED) - set(ids.values()) and not set(UNREACHABLE) - set(ids.values())


def test_the_docs_table_lists_every_user_error():
    text = (ROOT / DOCS_TABLE).read_text(encoding="utf-8")
    missing = sorted(i for i in site_ids(construct_sites()).values() if f"| `{i}` |" not in text)
    assert not missing, (f"{DOCS_TABLE} lacks {len(missing)} user errors (regenerate it: see its first lines): "
                         + ", ".join(missing))


def test_every_user_error_is_reached_through_the_command_line(request):
    if not request.config.stash.get(WHOLE_DEFAULT_SUITE, False):
        pytest.skip("judges a whole default run (python -m pytest): the other tests reach the errors")
    log = Path(os.environ[REPORTED_ERRORS_ENV]).read_text(encoding="utf-8").splitlines()
    reported = {json.loads(line)["site"] for line in log if line.strip()}
    sites = construct_sites()
    ids = site_ids(sites)
    excepted = set(PRE_CHECKED) | set(UNREACHABLE)  # each with its own test or reason
    untested = {site: ids[site] for site in sites if site not in reported and ids[site] not in excepted}
    assert not untested, f"{len(untested)} of {len(sites)} user errors no test reaches through the command line:\n" + \
        "\n".join(f"  {site}  {message}" for site, message in sorted(untested.items()))
