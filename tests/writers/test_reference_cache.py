"""The cache of LinuxCNC recordings (postproc/linuxcnc/reference.py) shared by processes.

Two main jobs on one program (pytest-xdist workers, ``postproc batch``) may both miss the
cache and both store the same key. Each store is written to a temporary file beside the
entry and renamed over it, so a reader finds the old whole entry, the new whole entry or
none, never a part. No HAL here: the recordings are made up.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from postproc.linuxcnc import reference as lref
from postproc.linuxcnc.run import Recording

ROOT = Path(__file__).resolve().parents[2]
N = 20_000          # samples of a made-up recording (~1 MB on disk: a write takes a while)


def recording(value: float) -> Recording:
    n = np.arange(N)
    return Recording(position_mm=np.full((N, 3), value), bias=np.full((N, 3), -value),
                     line=n % 7, gate=(n % 3) == 0, depth=n, underruns=n * 0,
                     sample_period_s=1e-3, version=f"v{value:g}")


WRITER = r'''
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[3])
from tests.writers.test_reference_cache import recording
from postproc.linuxcnc.reference import _save
rec = recording(float(sys.argv[2]))
for _ in range(40):
    _save(Path(sys.argv[1]), rec)
'''


def test_two_writers_of_one_key_and_a_reader_never_see_a_partial_entry(tmp_path):
    path = tmp_path / "cache" / "key.npz"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    writers = [subprocess.Popen([sys.executable, "-c", WRITER, str(path), str(v), str(ROOT)],
                                env=env, cwd=ROOT, stderr=subprocess.PIPE, text=True)
               for v in (1.0, 2.0)]
    seen = set()
    while any(w.poll() is None for w in writers):
        rec = lref._load(path, 1e-3)
        if rec is None:
            assert not seen, "an entry went missing after one was stored"
            continue
        v = float(rec.position_mm[0, 0])
        assert v in (1.0, 2.0)
        want = recording(v)
        for f in ("position_mm", "bias", "line", "gate", "depth", "underruns"):
            np.testing.assert_array_equal(getattr(rec, f), getattr(want, f), err_msg=f)
        assert rec.version == want.version
        seen.add(v)
    for w in writers:
        assert w.wait() == 0, w.stderr.read()[-3000:]
    assert seen, "the reader never caught an entry"
    assert float(lref._load(path, 1e-3).position_mm[0, 0]) in (1.0, 2.0)
    assert sorted(p.name for p in path.parent.iterdir()) == ["key.npz"]   # no temporaries


def test_a_failed_store_leaves_the_old_entry_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "cache" / "key.npz"
    lref._save(path, recording(1.0))
    calls = []

    def savez_fails(f, **arrays):
        calls.append(sorted(arrays))
        f.write(b"PK\x03\x04 half a zip")          # part of an entry is on disk ...
        raise OSError(28, "No space left on device")  # ... when the disk fills

    monkeypatch.setattr(lref.np, "savez", savez_fails)
    try:
        lref._save(path, recording(2.0))
    except OSError as exc:
        assert exc.errno == 28
    else:
        raise AssertionError("the failed store was not reported")
    assert calls                                    # the store was really attempted
    assert sorted(p.name for p in path.parent.iterdir()) == ["key.npz"]
    monkeypatch.undo()
    assert float(lref._load(path, 1e-3).position_mm[0, 0]) == 1.0
