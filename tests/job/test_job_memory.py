"""What the main job keeps in memory grows with the program only where it must (issue 17).

The peak of a long program used to be the spread's runs (eight (N, 3) tables each, where
only a max per axis is wanted) and the report's figure (matplotlib's copies of every
sample). These tests measure numpy's allocations with tracemalloc, which sees them.
"""

import os
import platform
import subprocess
import sys
import tracemalloc

import numpy as np
import pytest

from postproc.canon import Compensation, Reference
from postproc.config import NOMINAL, load_plant
from postproc.evaluate.figures import ENVELOPE_BINS, envelope, plot_report
from postproc.plant.simulator import max_error_um, simulate

TS = 0.001


def _reference(n: int) -> Reference:
    t = np.arange(n) * TS
    s = 1.5 * (1.0 - np.cos(2 * np.pi * 1.6 * t))
    pos = np.column_stack([s, -0.7 * s, 0.3 * np.sin(2 * np.pi * 2.3 * t)])
    return Reference(t_s=t, position_mm=pos, line=np.zeros(n, dtype=np.int64),
                     sample_period_s=TS, source="test")


def _peak_bytes(fn, *args) -> int:
    tracemalloc.start()
    try:
        fn(*args)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_max_error_is_the_simulation_s_own_max_on_a_noisy_plant(root, mill):
    """Axis by axis, the same run: bit for bit the max of simulate()'s error."""
    plant = load_plant(root / "machines" / "plants" / "lugre_strict.yaml", mill)
    ref = _reference(1500)
    uc = 0.3 * np.cumsum(np.random.default_rng(3).uniform(-0.02, 0.02, (1500, 3)), axis=0)
    for u in (None, uc):
        full = simulate(ref, mill, plant, u).error_um
        np.testing.assert_array_equal(max_error_um(ref, mill, plant, u),
                                      np.max(np.abs(full), axis=0))
    with pytest.raises(ValueError, match="shape"):
        max_error_um(ref, mill, plant, uc[:-1])


def test_max_error_holds_no_output_where_simulate_holds_the_whole_run(mill):
    ref = _reference(60_000)
    simulate(ref, mill)                         # kernels compiled or loaded: not measured
    per_sample_full = _peak_bytes(simulate, ref, mill) / len(ref)
    per_sample_max = _peak_bytes(max_error_um, ref, mill) / len(ref)
    uc = np.zeros((len(ref), 3))
    per_sample_max_uc = _peak_bytes(max_error_um, ref, mill, NOMINAL, uc) / len(ref)
    assert per_sample_full > 200                # 9 tables (N, 3) of float64
    # reduced in the loop: only the contiguous copies of one axis' R (and u_c) columns,
    # 8 bytes a sample each; no output, no zeros for the absent u_c, load and noise
    assert per_sample_max < 12
    assert per_sample_max_uc < 20


def test_the_planner_holds_one_table_more_than_its_trajectory(mill, tmp_path):
    """plan() filters each (N, 3) table into its final size (the end hold included) and
    drops its input at once: its peak is the trajectory (96 bytes a sample) and about two
    (N,) arrays and one table more, where filtering the three together and concatenating
    the hold after took about 185 bytes a sample."""
    from postproc.interp.frontend import read_program
    from postproc.interp.planner import plan

    moves = "".join(f"G1 X{20 * (k % 2)} Y{k % 7} F1500\n" for k in range(400))
    path = tmp_path / "zigzag.nc"
    path.write_text(f"G21 G90\nG0 X0 Y0 Z0\n{moves}M2\n")
    program = read_program(path, mill)
    plan(program, mill)                               # kernels and caches: not measured
    tracemalloc.start()
    try:
        traj = plan(program, mill)
        kept, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    n = len(traj.t_s)
    assert n > 100_000
    assert kept / n > 90                               # the trajectory's six arrays
    assert peak / n < 130


def test_envelope_keeps_every_extreme_and_short_series_as_they_are():
    t = np.arange(1000) * TS
    y = np.sin(t)
    assert envelope(t, y)[1] is y
    n = 100_003
    t = np.arange(n) * TS
    y = np.random.default_rng(0).standard_normal(n)
    te, ye = envelope(t, y)
    assert te.shape == ye.shape == (2 * ENVELOPE_BINS + 1,)
    assert ye.max() == y.max() and ye.min() == y.min()
    assert te[0] == 0.0 and te[-1] == t[-1] and ye[-1] == y[-1]
    assert np.all(np.diff(te) >= 0)
    # each run's min and max, at the run's start
    starts = np.searchsorted(t, te[:-1:2])
    ends = np.append(starts[1:], n)
    k = 7
    assert ye[2 * k] == y[starts[k]:ends[k]].min()
    assert ye[2 * k + 1] == y[starts[k]:ends[k]].max()


def test_the_report_figure_does_not_copy_every_sample(mill, tmp_path):
    n = 400_000
    ref = _reference(n)
    e = np.random.default_rng(1).standard_normal((n, 3))
    comp = Compensation(reference=ref, u_c_V=0.1 * e, error_none_um=e, error_comp_um=0.5 * e)
    plot_report(Compensation(reference=_reference(5000), u_c_V=np.zeros((5000, 3)),
                             error_none_um=np.zeros((5000, 3)),
                             error_comp_um=np.zeros((5000, 3))), tmp_path / "warm.png")
    peak = _peak_bytes(plot_report, comp, tmp_path / "r.png")
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"
    # nine curves of 400k points drawn in full: matplotlib holds >= 16 bytes a point each
    assert peak < 9 * 16 * n / 4


_MAPPED = """
import ctypes, sys
import numpy as np
from postproc.commands.run import give_freed_arrays_back

class Mallinfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                                               "usmblks", "fsmblks", "uordblks", "fordblks",
                                               "keepcost")]
mallinfo2 = ctypes.CDLL(None).mallinfo2
mallinfo2.restype = Mallinfo2
if sys.argv[1] == "fixed":
    assert give_freed_arrays_back()
big = np.ones(1 << 20)
del big                          # an 8 MB mapped block freed: glibc raises its threshold to it
before = mallinfo2().hblkhd
a = np.ones(3 << 17)             # a 3 MB array: its own mapping, or a piece of the heap
print((mallinfo2().hblkhd - before) >> 20)
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt only")
def test_freed_arrays_go_back_to_the_system(root):
    """The main job fixes glibc's mmap threshold: an (N,) array gets a mapping of its own
    (given back when freed) even after a larger one was freed, which would have raised it."""
    def mapped_mb(mode: str) -> int:
        proc = subprocess.run([sys.executable, "-c", _MAPPED, mode], capture_output=True,
                              text=True, env={**os.environ, "PYTHONPATH": str(root)},
                              check=True)
        return int(proc.stdout)
    assert mapped_mb("dynamic") == 0
    assert mapped_mb("fixed") == 3



@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's malloc_trim only")
def test_the_main_job_gives_freed_heap_back_after_the_optimiser(root, tmp_path, monkeypatch):
    """release_freed_memory (glibc's malloc_trim) runs once, after compensate and before the
    spread's runs start. What it gives back depends on the heap's layout (10-minute program,
    jobs 2: 347 -> 326 MB in the main process, benchmarks/memory.py), so no size is
    asserted here."""
    import postproc.commands.run as run
    import postproc.evaluate.spread as spread
    import postproc.nmpfp.compensate as compensate

    assert run.release_freed_memory()
    calls = []

    def record(name, fn):
        def wrapped(*args, **kwargs):
            calls.append(name)
            return fn(*args, **kwargs)
        return wrapped

    monkeypatch.setattr(run, "release_freed_memory",
                        record("release", run.release_freed_memory))
    monkeypatch.setattr(compensate, "compensate", record("compensate", compensate.compensate))
    monkeypatch.setattr(spread, "start_spread", record("spread", spread.start_spread))
    run.run_job(root / "samples" / "fan.nc", root / "machines" / "mill.yaml", "csv", tmp_path,
                quiet=True, no_plot=True)
    assert calls == ["compensate", "release", "spread"]
