"""Peak memory of the main job on long generated programs (issue 17: one hour <= 1 GB,
growing linearly).

The programs are :mod:`long_program`'s (pockets, circles, helices, dwells and drilled
holes, repeated over the table) of the given motion times; each measurement runs the whole
main job (:func:`postproc.commands.run.run_job` as ``postproc PROGRAM --machine
machines/mill.yaml --jobs 1`` runs it: front end + planner, NMPFP on all three axes, the
spread's 12 plant simulations, the report with its figure, the machine file's writers) in a
fresh subprocess and reads its peak RSS (resource.getrusage). Jobs 1 puts every stage in the
one process measured. Two lengths give the growth per minute of motion, the bytes per
sample, and the one-hour figure: extrapolated linearly from ``--minutes`` and its half, or
measured with ``--hour`` (5 minutes and 60).

    PYTHONPATH=. python benchmarks/memory.py [--minutes 10 | --hour | --smoke]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from long_program import write_long_program  # noqa: E402

LIMIT_MB = 1024.0


def child(program: Path, out: Path) -> None:
    from postproc.commands.run import run_job

    run_job(program, ROOT / "machines" / "mill.yaml", None, out, jobs=1, quiet=True)
    rep = json.loads((out / f"{program.stem}.report.json").read_text())
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"motion_s": rep["duration_s"], "samples": rep["samples"],
                      "peak_mb": peak_mb}))


def measure(program: Path, tmp: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, __file__, "--child", str(program)],
                          env=env, cwd=tmp, capture_output=True, text=True, check=False)
    if proc.returncode:
        raise SystemExit(f"child failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> int:
    if len(sys.argv) == 3 and sys.argv[1] == "--child":
        with tempfile.TemporaryDirectory() as out:
            child(Path(sys.argv[2]), Path(out))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0,
                    help="motion time of the longer program (the other: half of it)")
    ap.add_argument("--hour", action="store_true", help="5 minutes and the one-hour program")
    ap.add_argument("--smoke", action="store_true", help="one cell and two (under a minute)")
    a = ap.parse_args()
    lengths = (0.6, 1.3) if a.smoke else (5.0, 60.0) if a.hour else (a.minutes / 2, a.minutes)
    lengths = sorted(lengths)
    print(f"load average {os.getloadavg()[0]:.1f}; peak RSS of the whole main job (jobs 1), "
          f"one fresh process per program")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        rows = []
        for minutes in lengths:
            prog = tmp / f"long_{minutes:g}min.nc"
            write_long_program(prog, minutes)
            r = measure(prog, tmp)
            rows.append(r)
            print(f"program {r['motion_s'] / 60:6.2f} min ({r['samples']} samples): peak "
                  f"{r['peak_mb']:7.1f} MB ({r['peak_mb'] * 2**20 / r['samples']:.0f} bytes "
                  f"per sample)", flush=True)
        (a0, a1) = rows
        slope = (a1["peak_mb"] - a0["peak_mb"]) / (a1["motion_s"] - a0["motion_s"])
        print(f"growth: {slope * 60:.2f} MB per minute of motion "
              f"({slope * 2**20 * (a1['motion_s'] / a1['samples']):.0f} bytes per sample); "
              f"{a1['motion_s'] / a0['motion_s']:.1f}x the program: "
              f"x{a1['peak_mb'] / a0['peak_mb']:.2f} peak")
        hour_s = 3600.0
        total = a1["peak_mb"] + slope * (hour_s - a1["motion_s"])
        how = "measured" if abs(a1["motion_s"] - hour_s) < 60 else "extrapolated linearly"
        print(f"one hour: {total:.1f} MB ({how}); limit {LIMIT_MB:.0f} MB: "
              f"{'ok' if total <= LIMIT_MB else 'ABOVE'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
