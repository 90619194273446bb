"""Benchmark of ``postproc refine`` on the virtual CNC: two learning iterations per part.

    PYTHONPATH=. python benchmarks/refine.py [--programs circle3d,fan,pocket,drill_pocket]
                                             [--plants lugre_strict,...] [--gain 1.0]
                                             [--solver piqp] [--start-scenarios 0.0]
                                             [--iterations 2] [--smoke]

For each sample program and plant: the main job's NMPFP table (on the nominal model) is
run on the plant, logged (the run-log format, written and read back through
postproc.identify.log), refined, run again, logged, refined again and run a third time
(``--iterations``: how many refines). Each refine is given the history the last one left
(postproc.refine.history: the measured guard, as the CLI's ``<stem>.refine.npz``).
Every run has its own noise seed, a table shifted by a random −2 … +2 ms against the
motion (timing jitter), and a random rest logged before and after the program (so the
log is aligned by its commanded path). Prints per axis the true max tracking error
(µm) of: no table, the NMPFP table, refine 1, refine 2, with the reductions against no
table, and whether any axis got worse from one iteration to the next.
``--start-scenarios`` sets the main job's ``nmpfp.start_scenarios`` (mill.yaml: model;
``0.0`` plans starts after rests from a settled drive, the option for a creeping machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from postproc.config import AXIS_NAMES, load_machine, load_plant  # noqa: E402
from postproc.identify.log import read_run_log, write_log  # noqa: E402
from postproc.job import program_reference  # noqa: E402
from postproc.nmpfp.compensate import compensate  # noqa: E402
from postproc.refine.align import align_run  # noqa: E402
from postproc.refine.learn import refine  # noqa: E402
from postproc.refine.virtual import run_table  # noqa: E402

PROGRAMS = ("circle3d", "fan", "pocket", "drill_pocket")
PLANTS = ("lugre_strict", "maxwell_slip_strict", "lugre_presliding_0p5um",
          "lugre_presliding_8um", "backlash_cutting")
JITTER_S = 0.002
#: --smoke: a square corner out and back (X and Y reversals), ~2.7 s.
SMOKE_PART = "G21 G90 G94 G17\nG64 P0.01\nF1200\nG1 X10\nG1 Y5\nG1 X0 Y0\nM2\n"
DAC_LIMIT_V = 10.0


def logged_run(reference, machine, plant, table, rng, folder: Path, name: str):
    """Run ``table`` with jitter, a fresh seed and rests; the log through the file format."""
    run = run_table(reference, machine, plant, table,
                    shift_s=float(rng.uniform(-JITTER_S, JITTER_S)),
                    seed=int(rng.integers(1, 2**31)), lead=int(rng.integers(50, 300)),
                    tail=int(rng.integers(0, 100)), source=name)
    path = folder / f"{name}.csv"
    write_log(path, run.log)
    log = read_run_log(path, machine.sample_period_s, DAC_LIMIT_V)
    return run, log


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--programs", default=",".join(PROGRAMS))
    ap.add_argument("--plants", default=",".join(PLANTS))
    ap.add_argument("--gain", type=float, default=None,
                    help="γ (default: refine's per axis, postproc.refine.learn)")
    ap.add_argument("--solver", default="piqp",
                    help="NMPFP back end of the main job and of refine (default piqp, the "
                         "figures in the README; the main job's is "
                         "postproc.nmpfp.qp.DEFAULT_SOLVER)")
    ap.add_argument("--start-scenarios", default=None, metavar="S[,S...]",
                    help="the main job's nmpfp.start_scenarios, e.g. 0.0 (default: mill.yaml's)")
    ap.add_argument("--seed", type=int, default=19)
    ap.add_argument("--iterations", type=int, default=2, help="refines per part and plant")
    ap.add_argument("--smoke", action="store_true",
                    help="a 2.7 s part (SMOKE_PART) on lugre_strict, for CI")
    args = ap.parse_args(argv)
    machine = load_machine(ROOT / "machines" / "mill.yaml")
    if args.start_scenarios is not None:
        scen = tuple(e if e == "model" else float(e) for e in args.start_scenarios.split(","))
        machine = dataclasses.replace(machine, nmpfp=dataclasses.replace(
            machine.nmpfp, start_scenarios=scen))
    programs = ["smoke"] if args.smoke else args.programs.split(",")
    plants = ["lugre_strict"] if args.smoke else args.plants.split(",")
    worst_red = {}
    worsened = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for prog in programs:
            path = ROOT / "samples" / f"{prog}.nc"
            if args.smoke:
                path = folder / "smoke.nc"
                path.write_text(SMOKE_PART)
            ref = program_reference(path, machine)
            t0 = time.perf_counter()
            base = compensate(ref, machine, solver=args.solver).u_c_V
            print(f"== {prog}: {len(ref)} samples, NMPFP table in "
                  f"{time.perf_counter() - t0:.1f} s", flush=True)
            moving = np.ptp(ref.position_mm, axis=0) > 1e-6
            for pname in plants:
                plant = load_plant(ROOT / "machines" / "plants" / f"{pname}.yaml")
                # seeds by name: a part's runs do not depend on which others are benchmarked
                rng = np.random.default_rng([args.seed, *map(ord, prog), *map(ord, pname)])
                t0 = time.perf_counter()
                none = run_table(ref, machine, plant, np.zeros((len(ref), 3)),
                                 seed=int(rng.integers(1, 2**31))).error_um
                table = base
                history = None
                maxes = [np.abs(none).max(0)]
                shifts = []
                verdicts = []
                for it in range(args.iterations + 1):
                    run, log = logged_run(ref, machine, plant, table, rng, folder,
                                          f"{prog}_{pname}_{it}")
                    maxes.append(np.abs(run.error_um).max(0))
                    if it == args.iterations:
                        break
                    aligned = align_run(log, ref, table, prog, "the table")
                    assert aligned.start == run.lead, (aligned.start, run.lead)
                    shifts.append(aligned.table_shift_s)
                    res = refine(ref, machine, [aligned], table, gain=args.gain,
                                 history=history, solver=args.solver)
                    table, history = res.compensation.u_c_V, res.history
                    worse = [f"{s.axis}@{s.start_s:.1f}s" for s in res.stretches
                             if s.status == "worse"]
                    if worse:
                        verdicts.append(f"refine {it + 1} backtracked " + ", ".join(worse))
                m = np.array(maxes)                # none, nmpfp, refine 1, refine 2, ...
                red = 100 * (1 - m / np.where(m[0] > 0, m[0], 1))
                print(f"-- {prog} on {pname} ({time.perf_counter() - t0:.0f} s; table shifts "
                      + ", ".join(f"{s[0] * 1e3:+.2f}" for s in shifts) + " ms X)")
                for v in verdicts:
                    print(f"   guard: {v}")
                cols = ["none", "nmpfp"] + [f"ref {i + 1}" for i in range(args.iterations)]
                print(f"   {'axis':<5}" + "".join(f"{c:>8}" for c in cols)
                      + f"{'red nmpfp':>11}" + "".join(f"{'red ' + str(i + 1):>8}"
                                                       for i in range(args.iterations)))
                for j, a in enumerate(AXIS_NAMES):
                    if not moving[j]:
                        continue
                    print(f"   {a:<5}" + "".join(f"{v:8.2f}" for v in m[:, j])
                          + f"{red[1, j]:10.1f}%"
                          + "".join(f"{red[i, j]:7.1f}%" for i in range(2, m.shape[0]))
                          + "".join(" ↑" if m[i, j] > m[i - 1, j] else ""
                                    for i in range(2, m.shape[0]))[:2])
                    worst_red[(prog, pname, a)] = red[-1, j]
                    for i in range(2, m.shape[0]):
                        if m[i, j] > m[i - 1, j]:
                            worsened.append(f"{prog}/{pname}/{a}: {m[i - 1, j]:.2f} -> "
                                            f"{m[i, j]:.2f} µm at iteration {i - 1}")
                sys.stdout.flush()
    vals = np.array(list(worst_red.values()))
    low = [f"{p}/{q}/{a} {v:.1f} %" for (p, q, a), v in worst_red.items() if v < 90.0]
    print(f"\nrefine {args.iterations} reduction over all moving axes: min {vals.min():.1f} %, "
          f"median {np.median(vals):.1f} %; below 90 %: {', '.join(low) if low else 'none'}")
    print("worse from one iteration to the next: " + ("; ".join(worsened) if worsened else "none"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
