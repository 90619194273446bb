"""Run each compiled kernel once on fixed inputs (tests/drive/test_kernel_cache.py).

    python -m tests.support.kernel_probe START_TIME   # from the repository root

waits until the wall clock reaches START_TIME (so that several processes compile at the
same moment), then prints one JSON line: a digest of the kernels' outputs and, per kernel,
how many signatures numba loaded from its cache and how many it compiled.
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


def digest() -> str:
    """sha256 of the outputs of the three kernels on one reversal of mill.yaml's Y axis."""
    from postproc.config import load_machine
    from postproc.drive.model import axis_model, initial_state, simulate_axis
    from postproc.nmpfp import kernels

    m = axis_model(load_machine(ROOT / "machines" / "mill.yaml").axis("Y"), 0.001)
    R = 2.0 * np.sin(2 * np.pi * np.arange(600) * 0.001)
    r = simulate_axis(m, R, 0.05 * np.sin(np.arange(600) * 0.01))
    fp = np.asarray(m.friction_tuple)
    P, G, dd = np.empty(400), np.zeros((400, 40)), np.empty((400, 2))
    kernels.rollout(m.packed, fp, R[:400], 0.1, np.full(40, 0.01), initial_state(R[0]), P, G,
                    None, dd)
    z = np.empty(40)
    kernels.inverse_candidate(m.packed, fp, R[:400], 0.0, initial_state(R[0]), 0.02, z)
    h = hashlib.sha256()
    for a in (r.position_mm, r.friction_V, P, G, dd, z):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def cache_stats() -> dict[str, list[int]]:
    """Per kernel: [signatures loaded from the cache, signatures compiled]."""
    from postproc.drive import step
    from postproc.nmpfp import kernels

    return {name: [sum(k.stats.cache_hits.values()), sum(k.stats.cache_misses.values())]
            for name, k in (("simulate", step._simulate_fast), ("rollout", kernels._rollout_fast),
                            ("inverse", kernels._inverse_candidate_fast))}


if __name__ == "__main__":
    start = float(sys.argv[1])
    while time.time() < start:
        time.sleep(0.002)
    print(json.dumps({"digest": digest(), "stats": cache_stats()}))
