"""Signals during and after the write phase (issue 16, item 7), on a real process.

The subprocess is ``postproc evaluate`` (six files: Markdown, four figures, JSON) run by a
small driver that prints a marker when the write phase begins and slows each rename a
little, so that the sweep also lands inside the rename loop. SIGTERM is sent at many
points from the marker to past the end: every run must exit 0 or 143 with a message, and
leave either the complete set or nothing, and never a hidden staging folder.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytestmark = pytest.mark.slow

DRIVER = r'''
import atexit, os, sys, time
sys.path.insert(0, os.environ["POSTPROC_ROOT"])
import postproc.outputs as outputs

real_write_set = outputs.write_set

def write_set(*a, **k):
    print("WRITE-PHASE", flush=True)
    return real_write_set(*a, **k)

outputs.write_set = write_set
real_replace = os.replace

def slow_replace(a, b):
    time.sleep(0.05)
    real_replace(a, b)

os.replace = slow_replace
late = float(os.environ.get("LATE_S", "0"))
if late:
    atexit.register(time.sleep, late)          # a slow interpreter teardown
from postproc.cli import main
sys.exit(main())
'''

SET = sorted(["ref.report.md", "ref.report.json"] +
             [f"ref.{f}.png" for f in ("tracking", "compensation", "contour", "path")])


@pytest.fixture(scope="module")
def setup(root, tmp_path_factory):
    work = tmp_path_factory.mktemp("signals")
    lines = (root / "samples" / "circle3d_ref.csv").read_text().splitlines()[:401]
    (work / "ref.csv").write_text("\n".join(lines) + "\n")
    (work / "driver.py").write_text(DRIVER)
    return work


def _start(root, work, out_dir, late_s=0.0):
    env = dict(os.environ, POSTPROC_ROOT=str(root), LATE_S=str(late_s),
               PYTHONDONTWRITEBYTECODE="1")
    return subprocess.Popen(
        [sys.executable, str(work / "driver.py"), "evaluate", str(work / "ref.csv"), "--machine",
         str(root / "machines" / "mill.yaml"), "--methods", "none", "-o", str(out_dir)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _wait_marker(proc):
    for line in proc.stdout:
        if line.strip() == "WRITE-PHASE":
            return time.perf_counter()
    raise AssertionError(f"no write phase: {proc.stderr.read()}")


def _left(out_dir):
    """What the run left in its fresh output folder (a failed set removes the folder too)."""
    return sorted(p.name for p in out_dir.iterdir()) if out_dir.exists() else []


def test_sigterm_at_any_point_of_the_write_phase_leaves_the_set_complete_or_absent(root, setup):
    work = setup
    out = work / "calibration"
    proc = _start(root, work, out)
    t0 = _wait_marker(proc)
    proc.wait(timeout=300)
    write_s = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr.read()
    assert _left(out) == SET

    outcomes = []
    for i, delay in enumerate(np.linspace(0.0, 1.2 * write_s, 9)):
        out = work / f"term{i}"
        proc = _start(root, work, out)
        _wait_marker(proc)
        time.sleep(delay)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=300)
        left = _left(out)
        assert "Traceback" not in err, err
        assert left in ([], SET), (delay, left)            # no staging folder, no partial set
        if proc.returncode == 143:
            assert "SIGTERM" in err, err
        else:
            assert proc.returncode == 0 and left == SET, (delay, proc.returncode, err)
        outcomes.append((round(float(delay), 2), proc.returncode, len(left)))
    print("SIGTERM sweep (delay s, exit code, files left):", outcomes)
    # the sweep did land inside the write phase: some runs were stopped with nothing left
    assert any(rc == 143 and n == 0 for _, rc, n in outcomes), outcomes


def test_sigint_in_the_write_phase_exits_130_with_a_message_and_leaves_nothing(root, setup):
    work = setup
    out = work / "int"
    proc = _start(root, work, out)
    _wait_marker(proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert _left(out) == []


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_late_signal_exits_with_a_message_not_minus_2(root, setup, signum, code):
    """After the set is complete, while the interpreter tears down (here: slowly)."""
    work = setup
    out = work / f"late{signum}"
    proc = _start(root, work, out, late_s=30.0)
    _wait_marker(proc)
    for line in proc.stdout:                     # the last line printed: the JSON's
        if line.startswith("wrote") and line.strip().endswith(".json"):
            break
    time.sleep(0.5)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, (proc.returncode, err)
    assert "after the command finished" in err and "Traceback" not in err, err
    assert _left(out) == SET


@pytest.mark.parametrize("signum, code, said", [(signal.SIGTERM, 143, "SIGTERM received"),
                                                (signal.SIGINT, 130, "interrupted")])
def test_a_signal_a_library_turned_into_its_own_error_still_stops_cleanly(
        monkeypatch, capsys, signum, code, said):
    """pybind11 (matplotlib's drawing) reports a signal's exception raised in its argument
    conversion as a TypeError; the command line must still stop as for the signal, with its
    exit code and no traceback, and an error without a signal must still propagate."""
    import postproc.cli as cli
    from postproc.errors import Interrupted

    def swallowed(argv):
        Interrupted.received.append(signum)       # what the handler records
        raise TypeError("affine_transform(): incompatible function arguments")

    monkeypatch.setattr(cli, "_main", swallowed)
    assert cli.main(["evaluate"]) == code
    assert said in capsys.readouterr().err

    def plain(argv):
        raise TypeError("a bug of our own")

    monkeypatch.setattr(cli, "_main", plain)
    with pytest.raises(TypeError, match="a bug of our own"):
        cli.main(["evaluate"])
