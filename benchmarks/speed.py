"""Speed of the main job with the default settings: wall time over motion time.

For each sample part, the whole main job as `postproc PART --machine machines/mill.yaml`
runs it (:func:`postproc.commands.run.run_job`: front end + planner, NMPFP on all three
axes, the spread's 12 simulations, report with figure, writers) with ``--jobs`` local
workers, printed as wall time / motion time (issue 17's target: <= 0.1, i.e. 10x faster
than the motion), CPU time / motion time (this process and its workers: what the figure
would be on an idle machine with one core), and the p99 window latency, wall and CPU
(target <= 5 ms). The machine is shared: the load average is printed with every part.
Then, measured in this same run:

* jobs 2 over jobs 1 on the whole main job of the first part (target >= 1.8x), and
  whether the outputs are byte-identical;
* the NMPFP back ends on the first part (compensation only, jobs 1): clarabel (the
  cvxpy reference) over the default, piqp over the default, and the change of the max
  predicted error.

    PYTHONPATH=. python benchmarks/speed.py [--parts fan,circle3d] [--jobs N] [--smoke | --hour]

``--smoke``: fan only, and the back ends on its first 1.5 s. ``--hour``: only the generated
one-hour program (:mod:`long_program`), with the peak RSS of this process (the main job's)
and of its largest worker; no jobs or back-end comparison.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

# The subproblems are 100 x 100: BLAS threads only contend (postproc.nmpfp.compensate).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from postproc.canon import Reference  # noqa: E402
from postproc.commands.run import run_job  # noqa: E402
from postproc.config import load_machine  # noqa: E402
from postproc.job import program_reference  # noqa: E402
from postproc.nmpfp.compensate import compensate  # noqa: E402
from postproc.parallel import default_jobs, open_executor  # noqa: E402
from long_program import write_long_program  # noqa: E402

PARTS = ("fan", "pocket", "circle3d", "butterfly", "drill_pocket")
MACHINE = ROOT / "machines" / "mill.yaml"


def prefix(ref: Reference, seconds: float) -> Reference:
    n = min(len(ref), int(round(seconds / ref.sample_period_s)) + 1)
    return Reference(t_s=ref.t_s[:n], position_mm=ref.position_mm[:n], line=ref.line[:n],
                     sample_period_s=ref.sample_period_s, source=ref.source)


def cpu_s() -> float:
    """CPU time of this process and of its finished children (the pool's workers), s."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def main_job(path: Path, jobs: int, out: Path) -> dict:
    """Wall and CPU time of the whole main job on one part, and what its report says."""
    t0, c0 = time.perf_counter(), cpu_s()
    with open_executor(jobs) as ex:
        run_job(path, MACHINE, None, out, executor=ex, jobs=jobs, quiet=True)
    wall, cpu = time.perf_counter() - t0, cpu_s() - c0
    rep = json.loads((out / f"{path.stem}.report.json").read_text())
    axes = rep["solver"]["axes"].values()
    return {"wall": wall, "cpu": cpu, "motion": rep["duration_s"],
            "p99": max(a["latency_p99_ms"] for a in axes),
            "p99_cpu": max(a["cpu_latency_p99_ms"] for a in axes),
            "stages": rep["compute_time_s"]}


def same_outputs(a: Path, b: Path) -> bool:
    """The two runs wrote the same tables (the report's timings aside)."""
    names = sorted(p.name for p in a.iterdir() if not p.name.endswith((".json", ".md", ".png")))
    return bool(names) and all((a / n).read_bytes() == (b / n).read_bytes() for n in names)


def timed(ref, machine, **kw):
    t0, c0 = time.perf_counter(), time.process_time()
    comp = compensate(ref, machine, **kw)
    return time.perf_counter() - t0, time.process_time() - c0, comp


def hour(jobs: int) -> int:
    """The main job on the generated one-hour program, with its memory."""
    print(f"{load()} on {os.cpu_count()} cores; jobs {jobs}; the generated one-hour program",
          flush=True)          # before the pool forks: its workers would print it again
    with tempfile.TemporaryDirectory() as tmp:
        prog = Path(tmp) / "hour.nc"
        cells = write_long_program(prog, 60.0)
        r = main_job(prog, jobs, Path(tmp) / "out")
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    kid = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    print(f"hour ({cells} cells) motion {r['motion']:7.1f} s  wall {r['wall']:7.1f} s  "
          f"wall/motion {r['wall'] / r['motion']:5.3f}  CPU/motion {r['cpu'] / r['motion']:5.3f} "
          f"(target <= 0.10)  p99 window {r['p99']:6.2f} ms wall, {r['p99_cpu']:5.2f} ms CPU "
          f"(target <= 5)  [{load()}; stages s: {r['stages']}]")
    print(f"peak RSS: main job {own:.0f} MB, largest worker {kid:.0f} MB "
          f"(target <= 1024 MB for the job)")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default=",".join(PARTS), help="comma-separated sample names")
    ap.add_argument("--jobs", type=int, default=default_jobs())
    ap.add_argument("--smoke", action="store_true", help="fan only, short solver comparison")
    ap.add_argument("--hour", action="store_true", help="the generated one-hour program only")
    a = ap.parse_args()
    if a.hour:
        return hour(a.jobs)
    machine = load_machine(MACHINE)
    parts = ["fan"] if a.smoke else [p.strip() for p in a.parts.split(",") if p.strip()]
    default = inspect.signature(compensate).parameters["solver"].default
    print(f"{load()} on {os.cpu_count()} cores; jobs {a.jobs}; solver {default} (the default)",
          flush=True)
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for name in parts:
            r = main_job(ROOT / "samples" / f"{name}.nc", a.jobs, Path(tmp) / name)
            print(f"{name:12s} motion {r['motion']:7.2f} s  wall {r['wall']:7.2f} s  wall/motion "
                  f"{r['wall'] / r['motion']:5.3f}  CPU/motion {r['cpu'] / r['motion']:5.3f} "
                  f"(target <= 0.10)  p99 window {r['p99']:6.2f} ms wall, {r['p99_cpu']:5.2f} "
                  f"ms CPU (target <= 5)  [{load()}; stages s: {r['stages']}]", flush=True)
        first = ROOT / "samples" / f"{parts[0]}.nc"
        r1 = main_job(first, 1, Path(tmp) / "jobs1")
        r2 = main_job(first, 2, Path(tmp) / "jobs2")
        same = same_outputs(Path(tmp) / "jobs1", Path(tmp) / "jobs2")
        ok &= same
        print(f"\nmain job on {parts[0]}: jobs 1 {r1['wall']:6.2f} s, jobs 2 {r2['wall']:6.2f} s "
              f"wall; jobs2/jobs1 speed-up {r1['wall'] / r2['wall']:4.2f}x (target >= 1.8); "
              f"CPU {r1['cpu']:5.2f} / {r2['cpu']:5.2f} s; outputs identical: {same} [{load()}]")
    ref = program_reference(first, machine)
    if a.smoke:
        ref = prefix(ref, 1.5)
    base, base_cpu, comp0 = timed(ref, machine)
    e0 = np.abs(comp0.error_comp_um).max(axis=0)
    print(f"\nNMPFP back ends on {parts[0]} ({ref.t_s[-1]:.2f} s of motion), jobs 1, "
          f"compensation only:")
    print(f"  {default:9s} (default) {base:7.2f} s wall {base_cpu:6.2f} s CPU")
    for solver in ("clarabel", "piqp"):
        if solver == default:
            continue
        t, c, comp = timed(ref, machine, solver=solver)
        diff = np.abs(comp.error_comp_um).max(axis=0) - e0
        print(f"  {solver:9s}           {t:7.2f} s wall {c:6.2f} s CPU; this/default "
              f"{t / base:5.2f}x wall, {c / base_cpu:5.2f}x CPU; max |error| this - default "
              f"X/Y/Z {diff[0]:+.3f} / {diff[1]:+.3f} / {diff[2]:+.3f} um [{load()}]")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
