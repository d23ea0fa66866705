"""Shared fixtures and the test selection.

``tests/`` itself is put on ``sys.path`` so that every test module (in its sub-folder)
imports the shared fakes as ``import fakes``; the fakes are not test modules, and no test
module imports another.

The default run (``python -m pytest -q``, the README's line) skips the tests marked
``slow``, ``heavy`` or ``cluster``; ``--full`` runs everything (``--slow`` is the older
spelling of ``--full``). CI (``.ci/run``) runs the default subset, then the rest.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

# numba launches its thread pool once, with NUMBA_NUM_THREADS as it is then, and refuses to
# compile anything later if the variable has changed. Code under test sets it (limit_threads,
# inside a CliRunner call that removes it again on exit), so pin it for the whole session to
# what numba would choose anyway: the CPUs this process may run on.
os.environ.setdefault("NUMBA_NUM_THREADS", str(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                                               else os.cpu_count() or 1))

HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:  # pytest's default import mode does this too; other modes do not
    sys.path.insert(0, HERE)
pytest.register_assert_rewrite("fakes")

import fakes  # noqa: E402

#: markers that the default run skips (registered in pyproject.toml)
OPT_IN = ("slow", "heavy", "cluster")


@pytest.fixture
def tiny_scene():
    """The hand-built grid scene of :func:`fakes.make_grid_scene` (no generator, no numba)."""
    return fakes.make_grid_scene()


@pytest.fixture
def registry_plugin():
    """Register an in-process plugin for one test; unregistered in ``finally``."""
    from avskit.registry import get_registry

    reg = get_registry()
    added = []

    def add(obj, name):
        reg.add_plugin(obj, name)
        added.append(name)
        return reg

    try:
        yield add
    finally:
        for name in added:
            reg.remove_plugin(name)


@pytest.fixture
def fake_plugin():
    """The fake components and scenes of :mod:`fakes`, registered for one test (as
    ``--plugin fakes`` registers them in an eval run) and removed afterwards."""
    fakes.register_fakes()
    try:
        yield fakes
    finally:
        fakes.unregister_fakes()


@pytest.fixture
def tiny_source(registry_plugin):
    """Scene ``tiny`` (:class:`fakes.TinySource`) known to the registry for one test."""
    registry_plugin(fakes.make_plugin(fakes.TinySource, hook="register_scene_sources"), "tiny-source")


def pytest_addoption(parser):
    parser.addoption("--full", action="store_true", default=False,
                     help="also run the tests marked slow, heavy or cluster (the whole suite)")
    parser.addoption("--slow", action="store_true", default=False, help="the same as --full")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--full") or config.getoption("--slow"):
        return
    for item in items:
        marked = [m for m in OPT_IN if item.get_closest_marker(m) is not None]
        if marked:
            item.add_marker(pytest.mark.skip(reason=f"{marked[0]}: run with --full"))
