"""Every HAL command postproc starts runs under its machine-wide lock.

HAL has one shared-memory segment per machine, so two sessions must never overlap
(pytest-xdist workers, two users' jobs): :func:`postproc.linuxcnc.run.run_copy` takes an
exclusive flock on ``LOCK_PATH`` around the headless ``linuxcnc`` and the ``halrun -U``
that cleans up after a killed one. Here the commands are faked (no HAL is touched) and
each records whether the lock was held when it started; the run is made to time out so the
clean-up path runs too.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import types
from pathlib import Path

import pytest

from postproc.config import load_machine
from postproc.linuxcnc import run

ROOT = Path(__file__).resolve().parents[2]


def test_lock_path_is_one_for_the_machine(tmp_path):
    # not under $TMPDIR: the tests' subprocesses drop it, and users differ in it
    code = "from postproc.linuxcnc.run import LOCK_PATH; print(LOCK_PATH)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT),
                                                    "TMPDIR": str(tmp_path)})
    assert Path(out.stdout.strip()) == run.LOCK_PATH == Path("/tmp/postproc-linuxcnc.lock")


def test_every_hal_command_starts_under_the_lock(monkeypatch, tmp_path):
    lock = tmp_path / "hal.lock"         # not the machine's: another HAL user may hold that
    monkeypatch.setattr(run, "LOCK_PATH", lock)

    def held() -> bool:
        with open(lock, "a") as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
            return False

    started = []

    class Proc:
        pid = -1

        def poll(self):
            return None                  # never ends: the timeout path runs

        def wait(self, timeout=None):
            return 0

    def popen(args, **kw):
        started.append((list(args), held()))
        return Proc()

    def run_(args, **kw):
        started.append((list(args), held()))
        return subprocess.CompletedProcess(args, 0, "", "")

    clock = iter(range(0, 10**9, 10**6))     # each reading a million seconds later
    monkeypatch.setattr(run, "subprocess", types.SimpleNamespace(
        Popen=popen, run=run_, DEVNULL=subprocess.DEVNULL, STDOUT=subprocess.STDOUT,
        TimeoutExpired=subprocess.TimeoutExpired))
    monkeypatch.setattr(run, "time", types.SimpleNamespace(monotonic=lambda: next(clock),
                                                           sleep=lambda s: None))
    monkeypatch.setattr(run, "linuxcnc_version", lambda: "test")
    monkeypatch.setattr(run.os, "killpg", lambda pid, sig: started.append((["killpg"], held())))
    monkeypatch.setattr(run.tempfile, "tempdir", str(tmp_path))    # the kept run folder
    machine = load_machine(ROOT / "machines" / "mill.yaml")
    files = {"p.ngc": "G0 X1\nM2\n", "stream.hal": "", "p.rearm.hal": "", "p.stream": ""}
    with pytest.raises(run.LinuxCNCError, match="did not exit"):
        run.run_copy(files, "p.ngc", machine, 4, expected_s=1.0)
    assert [a[0] for a, _ in started] == ["linuxcnc", "killpg", "halrun"], started
    assert started[2][0] == ["halrun", "-U"]
    assert all(h for _, h in started), started
    assert not held()                    # and released after
