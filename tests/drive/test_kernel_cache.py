"""The compiled kernels' on-disk cache shared by processes that start together.

pytest-xdist workers, ``--jobs`` process pools and ``postproc batch`` import the kernels at
once, and on a fresh cache they compile and write them at once. numba takes no lock: it
writes each index and data file under a unique temporary name and renames it into place
(``numba.core.caching.IndexDataCacheFile._open_for_write``), so a reader sees a whole file
or none, and one that finds an index entry before its data file compiles instead. This
runs that case for real: two processes compile into one empty cache folder at the same
moment, a third then loads from it, and all three compute the same bits as this process.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from tests.support.kernel_probe import digest

ROOT = Path(__file__).resolve().parents[2]


def _start(cache: Path, at: float) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_CACHE_DIR": str(cache)}
    return subprocess.Popen([sys.executable, "-m", "tests.support.kernel_probe", repr(at)],
                            env=env, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, stdin=subprocess.DEVNULL)


def _result(proc: subprocess.Popen) -> dict:
    out, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err[-3000:]
    return json.loads(out.strip().splitlines()[-1])


def test_two_processes_compiling_into_one_cache_at_once_then_a_third_loads_it(tmp_path):
    cache = tmp_path / "numba"
    at = time.time() + 4.0                   # both past their imports by then
    racing = [_result(p) for p in [_start(cache, at), _start(cache, at)]]
    for r in racing:                         # each got every kernel, compiled or loaded
        assert all(hit + miss >= 1 for hit, miss in r["stats"].values()), r
    # the race happened: some kernel was compiled by both into the empty folder at once (a
    # racer that falls behind under load may load a later kernel the other just wrote)
    s0, s1 = (r["stats"] for r in racing)
    assert any(s0[k][1] >= 1 and s1[k][1] >= 1 for k in s0), racing
    later = _result(_start(cache, 0.0))
    # the third process found complete entries and compiled nothing
    assert all(hit >= 1 and miss == 0 for hit, miss in later["stats"].values()), later
    assert {r["digest"] for r in racing + [later]} == {digest()}
    files = [p.name for p in cache.rglob("*") if p.is_file()]
    assert not [f for f in files if ".tmp." in f], files      # no temporary file left
    assert sorted(f.split("-")[0] for f in files if f.endswith(".nbi")) == [
        "kernels._inverse_candidate_impl", "kernels._rollout_impl", "step._simulate_impl"]
