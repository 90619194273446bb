"""Speed of the main job with the default settings: wall time over motion time.

For each sample part:

* **the whole command** as a user runs it, ``postproc PART --machine machines/mill.yaml``
  (a subprocess; wall time from its start to its exit): in a fresh process (``cold``,
  ``POSTPROC_NO_SERVER=1``) and through a ``postproc serve`` this benchmark starts
  (``served``, :mod:`postproc.serve`), at the default ``--jobs`` and at ``--jobs 1``,
  each the median of ``--repeat`` runs (3):
  wall / motion (issue 17's target: <= 0.1, i.e. 10x faster than the motion) and the
  served jobs 2 over jobs 1 speed-up (target >= 1.8), with whether their tables are the
  same bytes;
* the main job in this process (:func:`postproc.commands.run.run_job`: front end +
  planner, NMPFP on all three axes, the spread's simulations, report with figure,
  writers), with CPU time / motion (this process and its workers) and the p99 window
  latency, wall and CPU (target <= 5 ms).

The machine is shared: the load average is printed with every part. Then, in this same
run, the NMPFP back ends on the first part (compensation only, jobs 1): clarabel (the
cvxpy reference) over the default, piqp over the default, and the change of the max
predicted error.

    PYTHONPATH=. python benchmarks/speed.py [--parts fan,circle3d] [--jobs N] [--repeat 3]
                                            [--smoke | --hour]

``--smoke``: fan only, and the back ends on its first 1.5 s. ``--hour``: only the generated
one-hour program (:mod:`long_program`), in this process, with the peak RSS of this process
(the main job's) and of its largest worker; no command or back-end comparison.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import resource
import signal
import subprocess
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


def command(path: Path, jobs: int, out: Path, env: dict) -> float:
    """Wall time of ``postproc PATH --machine mill.yaml --jobs N`` as a subprocess, s."""
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "postproc", str(path), "--machine", str(MACHINE),
                        "-o", str(out), "--jobs", str(jobs), "--quiet"], cwd=ROOT, env=env,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"postproc {path.name} failed ({r.returncode}): {r.stderr}")
    return wall


def start_server(tmp: Path, env: dict) -> subprocess.Popen:
    """``postproc serve`` on a socket of its own (env's POSTPROC_SERVER), once it serves."""
    log = tmp / "serve.log"
    proc = subprocess.Popen([sys.executable, "-m", "postproc", "serve", "--machine",
                             str(MACHINE)], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                            stderr=log.open("w"))
    while "serving on" not in log.read_text():
        if proc.poll() is not None:
            raise SystemExit(f"postproc serve failed: {log.read_text()}")
        time.sleep(0.05)
    return proc


def commands(parts: list[str], jobs: int, tmp: Path, repeat: int) -> bool:
    """The whole command on each part, cold and served, each the median of ``repeat``
    runs; True if jobs 1 and N wrote the same tables."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("POSTPROC_NO_SERVER", None)
    cold = dict(env, POSTPROC_NO_SERVER="1")
    served = dict(env, POSTPROC_SERVER=str(tmp / "srv" / "serve.sock"))
    print(f"\nthe whole command, postproc PART --machine machines/mill.yaml (wall / motion; "
          f"target <= 0.10), cold = a fresh process, served = through postproc serve; "
          f"jobs {jobs} unless said:")
    server = start_server(tmp, served)
    ok = True
    try:
        for name in parts:
            path = ROOT / "samples" / f"{name}.nc"
            motion = json.loads(_report(path, tmp, "cold", jobs, cold))["duration_s"]
            # each the median of `repeat` runs, taken in turn (a shared machine's load moves)
            walls = {"cold": [], "served": [], "served1": []}
            for _ in range(repeat):
                walls["cold"].append(command(path, jobs, tmp / f"{name}.cold", cold))
                walls["served"].append(command(path, jobs, tmp / f"{name}.served", served))
                walls["served1"].append(command(path, 1, tmp / f"{name}.served1", served))
            w_cold, w_srv, w_srv1 = (float(np.median(walls[k]))
                                     for k in ("cold", "served", "served1"))
            same = same_outputs(tmp / f"{name}.served", tmp / f"{name}.served1")
            ok &= same
            spread = max(walls["served"]) - min(walls["served"])
            print(f"{name:12s} motion {motion:7.2f} s  cold {w_cold:6.2f} s = {w_cold / motion:5.3f}"
                  f"  served {w_srv:6.2f} s = {w_srv / motion:5.3f} (runs within {spread:4.2f} s)"
                  f"  served jobs 1 {w_srv1:6.2f} s: jobs {jobs}/jobs 1 speed-up "
                  f"{w_srv1 / w_srv:4.2f}x (target >= 1.8), tables identical: {same}  "
                  f"[{load()}]", flush=True)
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(60)
    return ok


def _report(path: Path, tmp: Path, tag: str, jobs: int, env: dict) -> str:
    """The report of one unmeasured run (it also fills numba's cache for the cold runs)."""
    out = tmp / f"{path.stem}.{tag}.first"
    command(path, jobs, out, env)
    return (out / f"{path.stem}.report.json").read_text()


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
    ap.add_argument("--repeat", type=int, default=3,
                    help="runs of each whole command; their median is printed")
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
        ok &= commands(parts, a.jobs, Path(tmp), 1 if a.smoke else a.repeat)
        print("\nthe main job in this process:")
        for name in parts:
            r = main_job(ROOT / "samples" / f"{name}.nc", a.jobs, Path(tmp) / name)
            print(f"{name:12s} motion {r['motion']:7.2f} s  wall {r['wall']:7.2f} s  wall/motion "
                  f"{r['wall'] / r['motion']:5.3f}  CPU/motion {r['cpu'] / r['motion']:5.3f} "
                  f"(target <= 0.10)  p99 window {r['p99']:6.2f} ms wall, {r['p99_cpu']:5.2f} "
                  f"ms CPU (target <= 5)  [{load()}; stages s: {r['stages']}]", flush=True)
    first = ROOT / "samples" / f"{parts[0]}.nc"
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
