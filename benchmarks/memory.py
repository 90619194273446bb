"""Peak memory of the main job on long generated programs (issue 17: one hour <= 1 GB,
growing linearly), with the default ``--jobs`` and with ``--jobs 1``.

The programs are :mod:`long_program`'s (pockets, circles, helices, dwells and drilled
holes, repeated over the table) of the given motion times; each measurement runs the whole
main job as ``postproc PROGRAM --machine machines/mill.yaml --jobs N`` runs it (the
executor of :func:`postproc.parallel.open_executor` and
:func:`postproc.commands.run.run_job`: front end + planner, NMPFP on all three axes, the
spread's 12 plant simulations, the report with its figure, the machine file's writers) in a
fresh subprocess, after one unmeasured run of a single cell (it fills numba's cache, whose
compiler would otherwise inflate the first run). Per run it gives

* ``main``: the peak RSS of the main process (``getrusage(RUSAGE_SELF)``);
* ``worker``: the peak RSS of the largest pool worker (``RUSAGE_CHILDREN`` once the pool is
  shut down; none with jobs 1, where every stage runs in the main process);
* ``job PSS``: the peak of the whole job's proportional set size (main + workers, pages
  the forked workers share with it counted once), sampled every 0.05 s from
  ``/proc/PID/smaps_rollup`` (Linux; ``-`` elsewhere). A sampled lower bound: a short peak
  between two samples is missed, and the pages of shared libraries are split with every
  other process that maps them, so it is printed without a verdict.

Two lengths give each one's growth in bytes per sample, and its one-hour figure:
extrapolated linearly from ``--minutes`` and its half, or measured with ``--hour`` (5
minutes and 60).

    PYTHONPATH=. python benchmarks/memory.py [--minutes 10 | --hour | --smoke] [--jobs 1,2]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from long_program import write_long_program  # noqa: E402

LIMIT_MB = 1024.0
#: Seconds between two samples of the job's PSS.
SAMPLE_S = 0.05


def child(program: Path, out: Path, jobs: int) -> None:
    from postproc.commands.run import run_job
    from postproc.parallel import open_executor

    with open_executor(jobs) as ex:
        run_job(program, ROOT / "machines" / "mill.yaml", None, out, executor=ex, jobs=jobs,
                quiet=True)
    rep = json.loads((out / f"{program.stem}.report.json").read_text())
    main_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    worker_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    print(json.dumps({"motion_s": rep["duration_s"], "samples": rep["samples"],
                      "main_mb": main_mb, "worker_mb": worker_mb if jobs > 1 else None}))


def _tree(pid: int) -> list[int]:
    """``pid`` and its descendants (Linux /proc)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        try:
            for task in os.listdir(f"/proc/{p}/task"):
                with open(f"/proc/{p}/task/{task}/children") as f:
                    todo += [int(c) for c in f.read().split()]
        except OSError:
            pass
    return out


def _pss_mb(pids: list[int]) -> float:
    total_kb = 0
    for p in pids:
        try:
            with open(f"/proc/{p}/smaps_rollup") as f:
                for line in f:
                    if line.startswith("Pss:"):
                        total_kb += int(line.split()[1])
                        break
        except OSError:             # a worker that just ended
            pass
    return total_kb / 1024.0


def measure(program: Path, tmp: Path, jobs: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, __file__, "--child", str(program), str(jobs)],
                            env=env, cwd=tmp, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    peak = {"pss_mb": None}
    done = threading.Event()

    def sample() -> None:
        if not os.path.exists(f"/proc/{proc.pid}/smaps_rollup"):
            return
        while not done.wait(SAMPLE_S):
            peak["pss_mb"] = max(peak["pss_mb"] or 0.0, _pss_mb(_tree(proc.pid)))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    stdout, stderr = proc.communicate()
    done.set()
    sampler.join()
    if proc.returncode:
        raise SystemExit(f"child failed:\n{stderr[-3000:]}")
    return {**json.loads(stdout.strip().splitlines()[-1]), **peak}


def _mb(v: float | None) -> str:
    return "      -" if v is None else f"{v:7.1f}"


def report(jobs: int, rows: list[dict]) -> None:
    """Print the growth and the one-hour figure of each measure of two runs."""
    a0, a1 = rows
    hour_s = 3600.0
    how = "measured" if abs(a1["motion_s"] - hour_s) < 60 else "extrapolated linearly"
    parts = []
    for key, name in (("main_mb", "main"), ("worker_mb", "largest worker"),
                      ("pss_mb", "job PSS")):
        if a0[key] is None or a1[key] is None:
            continue
        slope = (a1[key] - a0[key]) / (a1["samples"] - a0["samples"])      # MB per sample
        total = a1[key] + slope * (hour_s / (a1["motion_s"] / a1["samples"]) - a1["samples"])
        verdict = "" if key == "pss_mb" else f" ({'ok' if total <= LIMIT_MB else 'ABOVE'})"
        parts.append(f"{name} {slope * 2**20:.0f} B/sample -> {total:.1f} MB{verdict}")
    print(f"jobs {jobs}: one hour ({how}; limit {LIMIT_MB:.0f} MB): " + "; ".join(parts),
          flush=True)


def main() -> int:
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        with tempfile.TemporaryDirectory() as out:
            child(Path(sys.argv[2]), Path(out), int(sys.argv[3]))
        return 0
    from postproc.parallel import default_jobs

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0,
                    help="motion time of the longer program (the other: half of it)")
    ap.add_argument("--hour", action="store_true", help="5 minutes and the one-hour program")
    ap.add_argument("--smoke", action="store_true", help="one cell and two")
    ap.add_argument("--jobs", default=f"{default_jobs()},1",
                    help="comma-separated --jobs values (default: the default one, then 1)")
    a = ap.parse_args()
    lengths = (0.6, 1.3) if a.smoke else (5.0, 60.0) if a.hour else (a.minutes / 2, a.minutes)
    lengths = sorted(lengths)
    jobs_list = list(dict.fromkeys(int(j) for j in a.jobs.split(",")))
    print(f"load average {os.getloadavg()[0]:.1f}; peak memory of the whole main job, one "
          f"fresh process per run; MB (bytes per sample)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        # one cell first, not measured: a run that compiles numba's kernels into its cache
        # holds the compiler too, and only the first run would
        warm = tmp / "warm_up.nc"
        write_long_program(warm, 0.0)
        measure(warm, tmp, 1)
        progs = []
        for minutes in lengths:
            progs.append(tmp / f"long_{minutes:g}min.nc")
            write_long_program(progs[-1], minutes)
        for jobs in jobs_list:
            rows = []
            for prog in progs:
                r = measure(prog, tmp, jobs)
                rows.append(r)
                per = {k: "" if r[k] is None else f" ({r[k] * 2**20 / r['samples']:.0f})"
                       for k in ("main_mb", "worker_mb", "pss_mb")}
                print(f"jobs {jobs}: program {r['motion_s'] / 60:6.2f} min ({r['samples']} "
                      f"samples): main {_mb(r['main_mb'])}{per['main_mb']}, largest worker "
                      f"{_mb(r['worker_mb'])}{per['worker_mb']}, job PSS "
                      f"{_mb(r['pss_mb'])}{per['pss_mb']}  [load "
                      f"{os.getloadavg()[0]:.1f}]", flush=True)
            report(jobs, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
