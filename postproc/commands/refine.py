"""Learn from logged runs of a part: new tables that make the next run better (issue 19).

    postproc refine PROGRAM --machine M --log RUN [--log RUN2 ...] [--table T.npz]
                    [--history H.refine.npz] [-o DIR] [--gain G] [--writers csv,...]
                    [--dac-limit-V 10]
                    [--jobs N] [--no-plot] [--quiet]

A shop runs the main job's tables on the machine with the run logger on (the run-log
format of postproc.identify.log: per servo period the commanded and measured position,
the control signal and the u_c actually applied), then refines: each log is found in
time by its commanded path (not its clock) and must be the program's (refused
otherwise, naming the axis, time, line and values), its u_c must be the table's (up to
a few ms of shift), and no drive signal may be clipped. The error the run left is
learned (postproc.refine.learn: filtered, times the gain --gain): on an axis with long
rests by one norm-optimal step through the friction-free closed loop on the table, on
the others by NMPFP again with its target moved by what the model did not predict, then
that step; within the Δū bound (the linuxcnc writer's ``du_max_V`` when its tables are
written, else ``nmpfp.du_max_V``). An
axis whose next run is not predicted better keeps its table (said on stderr). Several
logs of the same table are averaged (less noise).

The measured guard (postproc.refine.history): with the tables, refine writes
<stem>.refine.npz, the measured max per stretch of motion of the best run so far and its
table. The next refine (--history, else <DIR>/<stem>.refine.npz when it is the history of
the table played) compares the new logs with it: a stretch whose measured max got worse
goes back half way to the better table and learns nothing from the worse log (said on
stderr and in the report's solver.refine.guard); the others learn from the new log.

The table the runs played is --table (a <stem>.npz of the main job or of the last
refine), else <DIR>/<stem>.npz when it exists, else the u_c of the first log. The
outputs are the main job's (the machine file's writers, or --writers) and
<stem>.report.json/.md/.png with the error measured in the log(s) and the error
predicted for the next run, written as one set (by default next to the program: the
new tables replace the old, ready to run again).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from postproc.errors import InputError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("program", type=Path, help="the G-code program the logs ran")
    p.add_argument("--machine", type=Path, required=True, help="machine file (YAML)")
    p.add_argument("--log", type=Path, action="append", required=True, metavar="RUN",
                   help="a run log (CSV or halsampler, with u_c); repeat for several runs "
                        "of the same table")
    p.add_argument("--table", type=Path, default=None, metavar="T.npz",
                   help="the table the runs played (<stem>.npz); default <DIR>/<stem>.npz")
    p.add_argument("--history", type=Path, default=None, metavar="H.refine.npz",
                   help="what the refine that wrote the table left (the measured guard's "
                        "memory); default <DIR>/<stem>.refine.npz when it is the table's")
    p.add_argument("-o", "--output-dir", type=Path, default=None,
                   help="folder for the outputs (default: next to the program)")
    p.add_argument("--gain", type=float, default=None,
                   help="learning gain γ in (0, 1] (default: postproc.refine.learn's DEFAULT_GAIN "
                        "on axes with long rests, MODEL_GAIN on the others)")
    p.add_argument("--writers", default=None,
                   help="comma-separated writers (default: the machine file's controller.writers)")
    p.add_argument("--dac-limit-V", type=float, default=10.0, dest="dac_limit_V",
                   help="the drives' output limit: a log reaching it is clipped and refused "
                        "(default 10 V)")
    p.add_argument("--jobs", type=int, default=None,
                   help="local worker processes (default: the number of cores)")
    p.add_argument("--no-plot", action="store_true", help="do not draw the report PNG")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary")


def read_table(path: Path, n_axes: int = 3):
    """The ``references_mm`` and ``u_c_V`` of a ``<stem>.npz`` (postproc.writers.npz).

    Returns
    -------
    (references_mm (N, 3), u_c_V (N, 3), sample_period_s)

    Raises
    ------
    InputError
        Unreadable, not an npz of the main job, or arrays of the wrong shape.
    """
    import numpy as np

    try:
        with np.load(path, allow_pickle=False) as d:
            arrays = {k: d[k] for k in ("references_mm", "u_c_V", "sample_period_s")}
    except FileNotFoundError:
        raise InputError(f"{path}: --table: no such file") from None
    except KeyError as exc:
        raise InputError(f"{path}: --table: not a table of postproc's npz writer (no array "
                         f"{exc})") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: --table: cannot read it as .npz: {exc}") from None
    R, uc = arrays["references_mm"], arrays["u_c_V"]
    if (R.ndim != 2 or R.shape[1] != n_axes or uc.shape != R.shape
            or not np.all(np.isfinite(uc)) or not np.all(np.isfinite(R))):
        raise InputError(f"{path}: --table: references_mm {R.shape} and u_c_V {uc.shape} must "
                         f"both be (N, {n_axes}) and finite")
    return R, uc, float(arrays["sample_period_s"])


def tables_machine(machine, writers: tuple[str, ...]):
    """The machine the new tables are learned for: with the ``linuxcnc`` writer its
    stream's own Δū (``controller.linuxcnc.du_max_V``, when set) replaces
    ``nmpfp.du_max_V``, as in the main job (:mod:`postproc.linuxcnc.reference`)."""
    from dataclasses import replace

    if "linuxcnc" not in writers:
        return machine
    from postproc.writers.linuxcnc import options

    du_stream = options(machine)["du_max_V"]
    if du_stream is None:
        return machine
    return replace(machine, nmpfp=replace(machine.nmpfp, du_max_V=float(du_stream)))


def run_refine(args: argparse.Namespace) -> str:
    """The refine command; returns its summary (empty with ``--quiet``)."""
    from dataclasses import replace

    import numpy as np

    from postproc.canon import Reference
    from postproc.commands.run import job_options, write_job_outputs
    from postproc.config import AXIS_NAMES, load_machine
    from postproc.evaluate.report import MethodErrors, job_report
    from postproc.evaluate.spread import machine_spread
    from postproc.identify.log import read_run_log
    from postproc.job import program_reference
    from postproc.outputs import check_writers
    from postproc.progress import Progress, warn
    from postproc.refine.align import CMD_TOLERANCE_MM, align_run
    from postproc.refine.history import history_name, history_producer, read_history
    from postproc.refine.learn import check_history, refine

    t0 = time.perf_counter()
    machine = load_machine(args.machine)
    if args.gain is not None and not 0.0 < args.gain <= 1.0:
        raise InputError(f"--gain: the learning gain must be in (0, 1], got {args.gain:g}")
    if not args.dac_limit_V > 0:
        raise InputError(f"--dac-limit-V: must be > 0, got {args.dac_limit_V:g}")
    writers = (tuple(w.strip() for w in args.writers.split(",") if w.strip())
               if args.writers is not None else machine.controller.writers)
    if not writers:
        raise InputError("--writers: give at least one writer")
    check_writers(writers, machine)
    machine = tables_machine(machine, writers)
    jobs, _ = job_options(args)
    out_dir = args.output_dir if args.output_dir is not None else args.program.parent
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"-o: {out_dir} is not a folder")
    stem = args.program.stem
    table_path = args.table
    if table_path is None and (out_dir / f"{stem}.npz").is_file():
        table_path = out_dir / f"{stem}.npz"
    planned = program_reference(args.program, machine, warn)
    reference, table = planned, None
    if table_path is not None:
        R_tab, table, Ts_tab = read_table(table_path)
        if abs(Ts_tab - machine.sample_period_s) > 1e-12:
            raise InputError(f"{table_path}: the table's sample_period_s {Ts_tab:g} s is not the "
                             f"machine's {machine.sample_period_s:g} s")
        if "linuxcnc" in writers:
            # its table is computed on LinuxCNC's own motion, stored with it
            n = R_tab.shape[0]
            reference = Reference(t_s=np.arange(n) * Ts_tab, position_mm=R_tab,
                                  line=np.zeros(n, dtype=np.int64), sample_period_s=Ts_tab,
                                  source=str(args.program))
        elif (R_tab.shape != planned.position_mm.shape
              or np.abs(R_tab - planned.position_mm).max() > CMD_TOLERANCE_MM):
            raise InputError(f"{table_path}: the table was not computed for {args.program} on "
                             f"{args.machine} ({R_tab.shape[0]} samples, the program has "
                             f"{len(planned)}, or another path)")
    elif not args.quiet:
        warn(f"no table given and no {out_dir / (stem + '.npz')}: the table is taken from the "
             f"u_c of {args.log[0]}")
    runs = []
    for path in args.log:
        log = read_run_log(path, machine.sample_period_s, args.dac_limit_V)
        runs.append(align_run(log, reference, table, args.program.name,
                              str(table_path) if table_path is not None else "the table"))
    played = table if table is not None else runs[0].uc_V
    history_path = args.history
    history = None
    if history_path is not None:
        history = read_history(history_path)
        try:
            check_history(history, reference.position_mm, played)
        except InputError as exc:
            raise InputError(f"{history_path}: {exc}") from None
    elif (out_dir / history_name(stem)).is_file():
        history_path = out_dir / history_name(stem)
        history = read_history(history_path)
        try:
            check_history(history, reference.position_mm, played)
        except InputError as exc:
            if not args.quiet:
                warn(f"{history_path} is not the history of the table played ({exc}): the "
                     f"measured guard starts over from these logs")
            history, history_path = None, None
    t_read = time.perf_counter() - t0
    res = refine(reference, machine, runs, table, gain=args.gain, history=history, jobs=jobs,
                 progress=Progress("refine", args.quiet))
    for j in np.flatnonzero(res.kept):
        warn(f"axis {AXIS_NAMES[j]}: the new table is not predicted to beat the logged run "
             f"(max {np.abs(res.learned_um[:, j]).max():.2f} µm): keeping the table it ran")
    for st in res.stretches:
        if st.status == "worse":
            warn(f"axis {st.axis}, {st.start_s:.3f}–{st.end_s:.3f} s: measured max "
                 f"{st.measured_um:.2f} µm, the best run before {st.anchor_um:.2f} µm: this "
                 f"stretch goes back " + ("half way to the better table" if st.fraction > 0
                                          else "to the better table (held)"))
    t_learn = time.perf_counter() - t0 - t_read
    comp = res.compensation
    # which reference the table is on, as the main job's report says (solver.reference)
    source = ({"source": "linuxcnc", "table": str(table_path),
               "duration_s": round(float(reference.t_s[-1]), 6),
               "planner_duration_s": round(float(planned.t_s[-1]), 6)}
              if reference is not planned else {"source": "postproc planner"})
    comp = replace(comp, stats={"reference": dict(source, du_max_V=machine.nmpfp.du_max_V),
                                **comp.stats})
    spread = machine_spread(comp, machine)
    R = reference.position_mm
    methods = {name: MethodErrors.measure(R, R - e * 1e-3, e)
               for name, e in (("logged run (measured)", res.measured_um),
                               ("next run (predicted)", res.predicted_um))}
    about = {"logs": [str(p) for p in args.log],
             "table": str(table_path) if table_path is not None else None,
             "gain": {a: float(res.gain[j]) for j, a in enumerate(AXIS_NAMES)},
             "through_model_axes": [AXIS_NAMES[j] for j in np.flatnonzero(res.through_model)],
             "cutoff_Hz": {a: float(res.cutoff_Hz[j]) for j, a in enumerate(AXIS_NAMES)},
             "kept_axes": [AXIS_NAMES[j] for j in np.flatnonzero(res.kept)],
             "history": str(history_path) if history_path is not None else None,
             "iteration": res.history.iteration,
             "guard": [{"axis": st.axis, "start_s": round(st.start_s, 6),
                        "end_s": round(st.end_s, 6), "status": st.status,
                        "measured_max_um": round(st.measured_um, 3),
                        "best_before_max_um": (None if np.isnan(st.anchor_um)
                                               else round(st.anchor_um, 3)),
                        "step_fraction": st.fraction} for st in res.stretches],
             "log_start_rows": [r.start for r in runs],
             "table_shift_ms": [{a: (None if np.isnan(r.table_shift_s[j])
                                     else float(r.table_shift_s[j] * 1e3))
                                 for j, a in enumerate(AXIS_NAMES)} for r in runs]}
    base = job_report(comp, machine, args.program, spread)
    report = replace(base, methods=methods, plant="logged machine",
                     solver=dict(comp.stats, refine=about),
                     compute_time_s={"read_and_align": round(t_read, 3),
                                     "refine": round(t_learn, 3),
                                     "spread": round(time.perf_counter() - t0 - t_read
                                                     - t_learn, 3)})

    return write_job_outputs(comp, machine, writers, out_dir, args.program, report,
                             inputs=[args.machine, *args.log], no_plot=args.no_plot,
                             quiet=args.quiet, t0=t0,
                             extra=(history_producer(res.history, stem),))


def run(args: argparse.Namespace) -> int:
    print(run_refine(args), end="")
    return 0
