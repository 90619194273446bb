"""LinuxCNC output: the virtual CNC driven with LinuxCNC's recorded trajectory.

    PYTHONPATH=. python benchmarks/linuxcnc.py [--parts fan,pocket] [--plants nominal,lugre_strict]
                                              [--jobs N] [--machine M] [--smoke] [--replay]

For each sample part: LinuxCNC's commanded trajectory (the controller run of the
``linuxcnc`` writer, from the cache or a headless run; needs LinuxCNC), NMPFP per gate
segment as the writer streams it, and the max tracking error per axis on each plant
without and with that u_c (µm); beside it the same part planned by postproc's own planner
with NMPFP on the whole reference. Prints a Markdown table; its last column is the
max |R - P*| of the friction-free nominal model (eq. 9), the controller's own lag: the
floor of eq. (14), which aims at P* (postproc's plan; the LinuxCNC stream with
``controller.linuxcnc.lag_share: 0``). The stream's default share 1 aims at R and can go
below it. NMPFP on butterfly takes a
couple of minutes per reference.

``--smoke`` never starts LinuxCNC (HAL is shared; only the LinuxCNC tests may): it stands
postproc's own plan of a short part in for the recording (one segment, the gate on over the
whole motion) and runs the rest of the path on it, on the nominal plant.

``--replay`` runs the main job's LinuxCNC files of each part (``<stem>.linuxcnc.ngc`` with
``<stem>.hal``) in a headless LinuxCNC and prints, per part, how the stream reached the drive:
the lag per segment, rows left in the FIFO, underruns (needs LinuxCNC).

``--refine PART`` is the end-to-end of ``postproc refine`` on LinuxCNC (needs LinuxCNC):
the main job with ``controller.linuxcnc.log: true`` (writers npz, linuxcnc), a headless
LinuxCNC run of ``<stem>.linuxcnc.ngc`` + ``<stem>.hal`` whose logger is captured with
``halsampler -c 0 -t`` as a shop would, the virtual CNC in place of the drive
(:mod:`postproc.linuxcnc.standin`: the logged commanded trajectory and logged u_c played on
the plant, ``--refine-plant``, whose measured position and DAC output fill the log's meas and
u columns), ``postproc refine PART.nc --log``, and the refined files run again the same way,
``--iterations`` times. Prints the plant's true max error per axis for no compensation, the
main job's tables and each refined run, all on LinuxCNC's logged trajectories.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from postproc.config import load_machine, load_plant
from postproc.evaluate.metrics import AXES, axis_metrics
from postproc.evaluate.report import reduction_pct
from postproc.job import program_reference
from postproc.linuxcnc.reference import compensate_segments, controller_reference
from postproc.nmpfp.compensate import compensate
from postproc.plant.simulator import simulate
from postproc.writers.linuxcnc import options

ROOT = Path(__file__).resolve().parents[1]


SMOKE_PROGRAM = "G21 G90 G64 P0.01\nG0 X0 Y0 Z0\nG1 F600 X2 Y1\nG3 X0 Y3 I-2 J0\nM2\n"


def _stand_in(path: Path, planned, machine):
    """A recording made from postproc's plan: the gate on from the first motion sample."""
    from postproc.interp.frontend import read_program
    from postproc.linuxcnc import program as lprog
    from postproc.linuxcnc.reference import from_recording
    from postproc.linuxcnc.run import Recording

    n = len(planned)
    pre = 3
    gate = np.zeros(n + pre + 5, dtype=bool)
    gate[pre:pre + n] = True
    pos = np.concatenate([np.repeat(planned.position_mm[:1], pre, axis=0), planned.position_mm,
                          np.repeat(planned.position_mm[-1:], 5, axis=0)])
    z = np.zeros(len(gate), dtype=np.int64)
    rec = Recording(position_mm=pos, bias=np.zeros((len(gate), 3)), line=z, gate=gate,
                    depth=z, underruns=z, sample_period_s=planned.sample_period_s,
                    version="stand-in")
    source = lprog.read_source(path)
    return from_recording(rec, source, lprog.segments(read_program(path, machine)), path)


def max_errors(reference, machine, plant, u_c_V):
    """Max |tracking error| per axis, µm, on the plant."""
    err = simulate(reference, machine, plant, u_c_V).error_um
    m = axis_metrics(err)
    return [m[a]["max_tracking_error_um"] for a in AXES]


def ideal_lag(reference, machine):
    """Max |R - P*| per axis, µm, of the friction-free nominal model (eq. 9)."""
    from postproc.drive.model import machine_models, simulate_axis

    R = reference.position_mm
    return [float(np.max(np.abs(R[:, j] - simulate_axis(m, R[:, j], friction=False)
                                .position_mm))) * 1e3
            for j, m in enumerate(machine_models(machine))]


def refine_end_to_end(part: str, plant_name: str, iterations: int, jobs: int) -> None:
    """``--refine``: run, log, refine, run again on a headless LinuxCNC (module docstring)."""
    import shutil
    import subprocess
    import sys

    from postproc.identify.log import read_run_log, write_log
    from postproc.linuxcnc.reference import run_files
    from postproc.linuxcnc.run import run_copy
    from postproc.linuxcnc.standin import drive_stand_in

    work = Path(tempfile.mkdtemp(prefix=f"postproc-refine-{part}-"))
    shutil.copy(ROOT / "samples" / f"{part}.nc", work)
    text = (ROOT / "machines" / "mill.yaml").read_text().replace(
        "\ncontroller:\n  writers: [csv, npz]",
        "\ncontroller:\n  writers: [npz, linuxcnc]\n  linuxcnc: {log: true}")
    mfile = work / "mill_log.yaml"
    mfile.write_text(text)
    machine = load_machine(mfile)
    plant = load_plant(ROOT / "machines" / "plants" / f"{plant_name}.yaml")
    cli = [sys.executable, "-m", "postproc"]
    common = ["--machine", str(mfile), "--jobs", str(jobs), "--quiet", "--no-plot"]
    t0 = time.perf_counter()
    subprocess.run(cli + [str(work / f"{part}.nc")] + common, check=True)
    print(f"<!-- {part}: main job {time.perf_counter() - t0:.0f} s; files in {work} -->")
    print("| run | plant | axis | max error µm | rows logged |")
    print("|---|---|---|---|---|")
    names = [f"{part}.linuxcnc.ngc", f"{part}.hal", f"{part}.rearm.hal", f"{part}.stream",
             "M150"]
    for it in range(iterations + 1):
        files = run_files({n: (work / n).read_text(errors="surrogateescape") for n in names},
                          part)
        hal_log = work / f"run{it}.hal.log"
        rec = run_copy(files, names[0], machine, 4, expected_s=60.0, log_to=hal_log)
        logged = read_run_log(hal_log, machine.sample_period_s, 10.0)
        run_log, resp = drive_stand_in(logged, machine, plant)
        write_log(work / f"run{it}.log", run_log)
        g = np.flatnonzero(rec.gate)
        rows = slice(g[0], min(g[-1] + 1, len(logged)))      # the program's motion
        runs = [("none" if it == 0 else None, None), (f"run {it}", resp)]
        for name, r in runs:
            if name is None:
                continue
            if r is None:
                r = drive_stand_in(type(logged)(
                    t_s=logged.t_s, cmd_mm=logged.cmd_mm, meas_mm=logged.meas_mm,
                    u_V=logged.u_V, present=logged.present,
                    sample_period_s=logged.sample_period_s, source=logged.source,
                    uc_V=np.zeros_like(logged.uc_V)), machine, plant)[1]
            e = np.abs(r.error_um[rows]).max(axis=0)
            for j, a in enumerate(AXES):
                if np.ptp(logged.cmd_mm[rows, j]) > 0:
                    print(f"| {name} | {plant_name} | {a} | {e[j]:.1f} | {len(logged)} |",
                          flush=True)
        if it < iterations:
            t0 = time.perf_counter()
            subprocess.run(cli + ["refine", str(work / f"{part}.nc"), "--log",
                                  str(work / f"run{it}.log"), "--table",
                                  str(work / f"{part}.npz")] + common, check=True)
            print(f"<!-- refine {it + 1}: {time.perf_counter() - t0:.0f} s -->", flush=True)


def replay_parts(parts: list[str], machine_path: Path, jobs: int) -> None:
    """``--replay``: the main job's LinuxCNC files of each part, run in a headless LinuxCNC.

    What issue 13's first "done when" asks, measured by :func:`postproc.linuxcnc.verify.replay`:
    per segment the shift between the played bias and the u_c row of its sample (servo
    periods), the worst |bias - u_c| at shift 0, the rows left in the FIFO at the end and
    the underruns.
    """
    import shutil
    import subprocess
    import sys

    from postproc.linuxcnc import verify

    machine = load_machine(machine_path)
    print("| part | segments | lag per segment (periods) | max abs(bias - u_c) V | "
          "rows left | underruns | motion repeated to mm |")
    print("|---|---|---|---|---|---|---|")
    for part in parts:
        work = Path(tempfile.mkdtemp(prefix=f"postproc-replay-{part}-"))
        shutil.copy(ROOT / "samples" / f"{part}.nc", work)
        subprocess.run([sys.executable, "-m", "postproc", str(work / f"{part}.nc"),
                        "--machine", str(machine_path), "--writers", "linuxcnc", "--jobs",
                        str(jobs), "--quiet", "--no-plot"], check=True)
        cref = controller_reference(work / f"{part}.nc", machine, options(machine),
                                    expected_s=1.0, run=False)
        comp = verify.streamed(work, part, cref)
        chk = verify.replay(work, part, machine, comp, cref)
        print(f"| {part} | {len(cref.segments)} | {' '.join(map(str, chk.lag_periods))} | "
              f"{chk.max_error:.2g} | {chk.rows_left} | {chk.underruns} | "
              f"{chk.max_position_diff_mm:.2g} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="fan,circle3d,pocket,butterfly")
    ap.add_argument("--plants", default="nominal,lugre_strict")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--machine", type=Path, default=ROOT / "machines" / "mill.yaml",
                    help="machine file (e.g. a copy with other nmpfp settings)")
    ap.add_argument("--smoke", action="store_true", help="no LinuxCNC, one short part")
    ap.add_argument("--refine", metavar="PART", help="the refine end-to-end on PART")
    ap.add_argument("--refine-plant", default="lugre_strict")
    ap.add_argument("--iterations", type=int, default=1)
    ap.add_argument("--replay", action="store_true",
                    help="run each part's written files in a headless LinuxCNC and measure "
                         "the stream (lag, rows left, underruns)")
    args = ap.parse_args()
    if args.replay:
        replay_parts(args.parts.split(","), args.machine, args.jobs)
        return
    if args.refine:
        refine_end_to_end(args.refine, args.refine_plant, args.iterations, args.jobs)
        return
    if args.smoke:
        args.parts, args.plants = "smoke", "nominal"
    machine = load_machine(args.machine)
    plants = {p: load_plant(ROOT / "machines" / "plants" / f"{p}.yaml")
              for p in args.plants.split(",")}
    print("| part | reference | plant | axis | none µm | nmpfp µm | reduction | "
          "friction-free lag µm |")
    print("|---|---|---|---|---|---|---|---|")
    for part in args.parts.split(","):
        if part == "smoke":
            path = Path(tempfile.mkdtemp()) / "smoke.nc"
            path.write_text(SMOKE_PROGRAM)
        else:
            path = ROOT / "samples" / f"{part}.nc"
        planned = program_reference(path, machine)
        t0 = time.perf_counter()
        cref = (_stand_in(path, planned, machine) if part == "smoke" else
                controller_reference(path, machine, options(machine),
                                     expected_s=float(planned.t_s[-1])))
        t_run = time.perf_counter() - t0
        refs = {"linuxcnc": (cref.reference, compensate_segments(
                    cref, machine, jobs=args.jobs).u_c_V),
                "postproc": (planned, compensate(planned, machine, jobs=args.jobs).u_c_V)}
        for rname, (ref, uc) in refs.items():
            lag = ideal_lag(ref, machine)
            for pname, plant in plants.items():
                e0 = max_errors(ref, machine, plant, None)
                e1 = max_errors(ref, machine, plant, uc)
                for j, a in enumerate(AXES):
                    if np.ptp(ref.position_mm[:, j]) == 0:
                        continue                     # axis does not move
                    print(f"| {part} | {rname} | {pname} | {a} | {e0[j]:.1f} | {e1[j]:.1f} "
                          f"| {reduction_pct(e0[j], e1[j]):.1f} % | {lag[j]:.1f} |",
                          flush=True)
        print(f"<!-- {part}: LinuxCNC {cref.version}, {len(cref.segments)} segment(s), "
              f"{cref.reference.t_s[-1]:.3f} s (postproc plan {planned.t_s[-1]:.3f} s), "
              f"run {'cached' if cref.cached else f'{t_run:.1f} s'} -->", flush=True)


if __name__ == "__main__":
    main()
