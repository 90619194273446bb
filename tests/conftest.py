"""Shared fixtures, and how the suite is spread over pytest-xdist workers.

The README runs the suite with ``-n logical`` and pyproject's ``--dist loadgroup``: each
test goes to whichever worker is free, except that the tests of one ``xdist_group`` run in
one worker, one after the other, as one unit. Two groups are made here:

- ``hal``: every test whose id names ``linuxcnc`` or ``halrun`` (the tests COMMON's
  ``-k "not linuxcnc and not halrun"`` keeps off a machine without HAL). HAL has one
  shared-memory segment per machine; :data:`postproc.linuxcnc.run.LOCK_PATH` keeps two
  runs apart anyway, but a worker waiting on the lock would idle, so they share a worker.
- a module with an expensive module-scoped fixture marks itself ``xdist_group`` so the
  fixture is built once, not once per worker (tests/identify/test_identify_roundtrip.py).

Within a worker the ``slow`` tests go first: a long test started last would run alone at
the end while the other worker is idle.

Each xdist worker runs on its own share of the cores (:func:`share_cores`): the main job's
default ``--jobs`` is the cores this process may run on (``os.sched_getaffinity``), so two
workers each forking a pool of every core would oversubscribe the machine twice over.
"""

import os
from pathlib import Path

import pytest
from hypothesis import settings

from postproc.config import load_machine

# Property tests draw the same examples on every run: CI must not turn red on a new random
# draw. What a draw finds while developing (HYPOTHESIS_PROFILE=explore) becomes a case of its own.
settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

ROOT = Path(__file__).resolve().parents[1]

# A `postproc serve` of the developer's would run the commands the tests start, without the
# tests' patches (their drivers call cli.main): the suite runs every command itself, except
# tests/job/test_serve.py, which starts its own server.
os.environ["POSTPROC_NO_SERVER"] = "1"


def share_cores(worker: str | None, count: int, cpus: list[int]) -> set[int] | None:
    """The cores xdist worker ``worker`` (``"gw<i>"``) of ``count`` runs on; None outside xdist.

    The cores are dealt out in turn (worker i gets cpus[i], cpus[i + count], ...); with more
    workers than cores each gets one, round robin.
    """
    if not worker or not worker.startswith("gw") or not cpus:
        return None
    i = int(worker[2:])
    if count >= len(cpus):
        return {cpus[i % len(cpus)]}
    return set(cpus[i::count])


if hasattr(os, "sched_setaffinity"):
    _mine = share_cores(os.environ.get("PYTEST_XDIST_WORKER"),
                        int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")),
                        sorted(os.sched_getaffinity(0)))
    if _mine is not None:
        os.sched_setaffinity(0, _mine)


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def mill():
    return load_machine(ROOT / "machines" / "mill.yaml")


#: A short part: two reversals on X and Y (a square corner out and back), ~2.5 s.
SHORT_PART = """(short test part)
G21 G90 G94 G17
G64 P0.01
F1200
G1 X10
G1 Y5
G1 X0 Y0
M2
"""


@pytest.fixture(scope="session")
def short_part_text() -> str:
    return SHORT_PART


@pytest.fixture()
def part(tmp_path) -> Path:
    """The short part as ``part.nc`` in the test's folder."""
    p = tmp_path / "part.nc"
    p.write_text(SHORT_PART)
    return p


#: Words of a test id that put it in the ``hal`` group (see the module docstring).
HAL_WORDS = ("linuxcnc", "halrun")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if any(w in item.nodeid.lower() for w in HAL_WORDS):
            # xdist joins all of an item's group names into one: a second group would make
            # a group of its own beside "hal"
            others = {str(m.args[0] if m.args else m.kwargs.get("name"))
                      for m in item.iter_markers("xdist_group")} - {"hal"}
            if others:
                raise pytest.UsageError(f"{item.nodeid}: a HAL test belongs to the xdist "
                                        f"group 'hal' only, not also {sorted(others)}")
            item.add_marker(pytest.mark.xdist_group("hal"))
    if hasattr(config, "workerinput"):
        # only in an xdist worker: run alone, module fixtures stay with their module's order
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)
