"""The main job: G-code in, friction-compensation tables and a report out.

    postproc PROGRAM --machine M [-o DIR] [--writers csv,linuxcnc,...] [--jobs N]
                     [--scheduler ADDRESS] [--no-plot] [--quiet]

G-code -> canonical moves -> 1 ms S-curve references -> NMPFP -> controller tables
(the writers of the machine file's ``controller:`` section unless ``--writers``) and
``<stem>.report.json`` / ``.report.md`` / ``.report.png`` with the predicted errors
with and without compensation, on the nominal model and over a spread of plausible
machines (:mod:`postproc.evaluate.spread`). Outputs go next to the program unless ``-o``;
they are staged and moved into place only as a complete set, and the program is never touched.
The optimiser's chunks run on ``--jobs`` local processes (default: the cores), or on a
Dask cluster with ``--scheduler`` (postproc.parallel); the results are the same.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from postproc.errors import InputError


#: glibc's ``mallopt`` parameter number of the mmap threshold (``M_MMAP_THRESHOLD``, malloc.h).
_M_MMAP_THRESHOLD = -3
#: Blocks from this size up get a mapping of their own, given back to the system when freed:
#: every (N,) array of a long program (8 MB a column at 1 M samples), not the windows' arrays.
MMAP_THRESHOLD_BYTES = 1 << 20


def give_freed_arrays_back() -> bool:
    """Fix glibc's mmap threshold at :data:`MMAP_THRESHOLD_BYTES` for this process (and the
    workers it forks later); False where there is no glibc ``mallopt``.

    glibc raises the threshold each time a mapped block is freed, up to 32 MB, so after the
    first freed (N,) array the next ones come from the heap, whose freed holes the process
    keeps: the main job's resident memory grew much faster than what it held
    (``benchmarks/memory.py``). A fixed threshold stops that; it changes no result.
    """
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):          # not glibc (macOS, Windows, musl without it)
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES))


def release_freed_memory() -> bool:
    """Give the free pages inside glibc's heaps back to the system (``malloc_trim``); False
    where there is no glibc ``malloc_trim``.

    The optimiser's chunks (their references, results and pickles) are each below the mmap
    threshold, so they live in the heaps, between blocks still in use: freed, their pages
    stay resident (``benchmarks/memory.py``: the main job's peak came later, at the report,
    on top of them). It changes no result.
    """
    import ctypes

    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):          # not glibc
        return False
    trim(0)
    return True


#: Programs longer than this (samples; 1 M is 16.7 minutes at 1 kHz) make their report after
#: the spread, not beside it: the report's contour error and the workers' spread runs then
#: peak one after the other. Beside it, the one-hour program's whole job (main process and
#: workers) peaked at 1144 MB of PSS, after it at 937 MB (benchmarks/memory.py --hour);
#: shorter programs are far from 1 GB and keep the shorter tail.
REPORT_BESIDE_SPREAD_MAX_SAMPLES = 1_000_000


def add_job_arguments(p: argparse.ArgumentParser) -> None:
    """The options the main job and ``postproc batch`` share."""
    p.add_argument("--machine", type=Path, required=True, help="machine file (YAML)")
    p.add_argument("-o", "--output-dir", type=Path, default=None,
                   help="folder for the outputs (default: next to the program)")
    p.add_argument("--writers", default=None,
                   help="comma-separated writers (default: the machine file's controller.writers)")
    p.add_argument("--jobs", type=int, default=None,
                   help="local worker processes (default: the number of cores)")
    # default SUPPRESS: `postproc --scheduler A part.nc ...` (the top-level option) stays set
    p.add_argument("--scheduler", default=argparse.SUPPRESS, metavar="ADDRESS",
                   help="run on the dask.distributed scheduler at ADDRESS (e.g. "
                        "tcp://host:8786) instead of local processes; needs postproc[dask]")
    p.add_argument("--no-plot", action="store_true", help="do not draw the report PNG")
    p.add_argument("--quiet", action="store_true", help="no progress and no summary")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("program", type=Path, help="G-code program (.nc, .ngc, .tap ...)")
    add_job_arguments(p)


def job_options(args: argparse.Namespace) -> tuple[int, str | None]:
    """(jobs, scheduler) of the parsed command line, ``--jobs`` checked."""
    from postproc.parallel import check_jobs, default_jobs

    jobs = check_jobs(args.jobs) if args.jobs is not None else default_jobs()
    return jobs, getattr(args, "scheduler", None)


def run_job(program_path: Path, machine_path: Path, writers_text: str | None,
            out_dir: Path | None, *, executor=None, jobs: int = 1, quiet: bool = False,
            no_plot: bool = False) -> str:
    """The main job on one program; returns its summary text (empty if ``quiet``).

    Parameters
    ----------
    program_path, machine_path : Path
    writers_text : str or None
        Comma-separated writers; None: the machine file's ``controller.writers``.
    out_dir : Path or None
        None: next to the program.
    executor : concurrent.futures.Executor, optional
        Runs the optimiser's tasks; None: ``jobs`` local processes (1: this process).
    jobs : int
    quiet, no_plot : bool
    """
    # Imported here so that `postproc --help` stays fast.
    from dataclasses import replace

    from postproc.config import load_machine
    from postproc.evaluate.report import Report, job_report, preload
    from postproc.evaluate.spread import finish_spread, spread_baseline, start_spread
    from postproc.job import program_reference
    from postproc.nmpfp.compensate import compensate
    from postproc.outputs import check_writers
    from postproc.progress import Progress, warn

    t0 = time.perf_counter()
    give_freed_arrays_back()            # before the executor's workers are forked
    machine = load_machine(machine_path)
    writers = (tuple(w.strip() for w in writers_text.split(",") if w.strip())
               if writers_text is not None else machine.controller.writers)
    if not writers:
        raise InputError("--writers: give at least one writer")
    check_writers(writers, machine)
    out_dir = out_dir if out_dir is not None else program_path.parent
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"-o: {out_dir} is not a folder")
    reference = program_reference(program_path, machine, warn)
    t_plan = time.perf_counter() - t0
    if "linuxcnc" in writers:   # its table must be computed on LinuxCNC's own motion
        from postproc.linuxcnc.reference import job_compensation
        comp = job_compensation(program_path, machine, reference, jobs=jobs,
                                executor=executor, quiet=quiet)
        baseline = None
    else:
        show = Progress("NMPFP", quiet)
        baseline = None

        def idle() -> None:
            # the optimiser leaves a worker idle: queue the spread's runs without u_c there
            nonlocal baseline
            baseline = spread_baseline(reference, machine, executor)

        def progress(done: int, total: int) -> None:
            show(done, total)
            if done == 1 and executor is not None:
                # the workers are started and busy: import the report's modules meanwhile
                preload()

        comp = compensate(reference, machine, executor=executor, jobs=jobs, progress=progress,
                          on_idle=idle)
    release_freed_memory()              # what the optimiser freed, before the spread and report
    t_nmpfp = time.perf_counter() - t0 - t_plan
    # queued before the spread's runs: the figure is drawn while they and the report run
    png = None if no_plot else figure_in_worker(comp, executor)
    runs = start_spread(comp, machine, executor, baseline)
    waited = []                 # (the spread, seconds waited for it)
    if len(comp.reference) > REPORT_BESIDE_SPREAD_MAX_SAMPLES:
        t_wait = time.perf_counter()
        waited.append((finish_spread(runs), time.perf_counter() - t_wait))
    # otherwise this process' share while the workers run the spread: the report's errors,
    # then the writers' tables (write_job_outputs), and only then the spread's results
    report = job_report(comp, machine, program_path)

    def finished() -> Report:
        if not waited:
            t_wait = time.perf_counter()
            waited.append((finish_spread(runs), time.perf_counter() - t_wait))
        spread, t_spread = waited[0]
        return replace(report, spread=spread,
                       compute_time_s={"front_end_and_planner": round(t_plan, 3),
                                       "nmpfp": round(t_nmpfp, 3),
                                       "report_and_tables": round(time.perf_counter() - t0
                                                                  - t_plan - t_nmpfp
                                                                  - t_spread, 3),
                                       "spread_wait": round(t_spread, 3)})

    return write_job_outputs(comp, machine, writers, out_dir, program_path, finished,
                             inputs=[machine_path], no_plot=no_plot, quiet=quiet, t0=t0,
                             png=png)


def figure_in_worker(comp, executor):
    """The future of the report figure's PNG, drawn by a local worker; None: draw it here.

    Only by a pool whose workers start with matplotlib imported (``LocalPool.plots_loaded``:
    a ``postproc serve`` child's, a later job's in one process): a worker that must first
    import it would finish later than this process does (it imports it meanwhile).
    """
    if not getattr(executor, "plots_loaded", False):
        return None
    from postproc.evaluate.figures import render_report, report_figure

    return executor.submit(render_report, report_figure(comp))


def write_job_outputs(comp, machine, writers, out_dir: Path, program_path: Path, report, *,
                      inputs: list, no_plot: bool, quiet: bool, t0: float,
                      extra: tuple = (), png=None) -> str:
    """Write the writers' files, the report and its figure as one set; the summary text.

    The one way the main job and ``refine`` write their outputs (``outputs.write_outputs``
    with the report's producer); ``t0`` is the command's start (``time.perf_counter()``)
    for the total time in the summary; ``inputs`` are refused as output paths; ``extra``
    further producers of the same set (refine's history); ``png`` the figure's future
    (:func:`figure_in_worker`), else it is drawn here. ``report`` is the Report, or a
    callable that finishes it, called once, after the writers have written their files.
    """
    from dataclasses import replace

    from postproc.evaluate.figures import plot_report
    from postproc.evaluate.files import report_producer
    from postproc.evaluate.format import format_report
    from postproc.outputs import write_outputs

    stem = program_path.stem
    made = []

    def final():
        if not made:
            made.append(report() if callable(report) else report)
        return made[0]

    def figure(folder: Path) -> list[Path]:
        path = folder / f"{stem}.report.png"
        if png is None:
            plot_report(comp, path)
        else:
            path.write_bytes(png.result())
        return [path]

    written = write_outputs(comp, machine, writers, out_dir, stem, program_path,
                            extra=[report_producer(final, f"{stem}.report",
                                                   None if no_plot else figure),
                                   *extra],
                            inputs=inputs)
    if quiet:
        return ""
    total = dict(final().compute_time_s, total=round(time.perf_counter() - t0, 3))
    return (format_report(replace(final(), compute_time_s=total), "text")
            + "".join(f"wrote {p}\n" for p in written))


def run(args: argparse.Namespace) -> int:
    from postproc.parallel import open_executor

    jobs, scheduler = job_options(args)
    give_freed_arrays_back()            # in the workers too: they are forked from here
    with open_executor(jobs, scheduler) as executor:
        text = run_job(args.program, args.machine, args.writers, args.output_dir,
                       executor=executor, jobs=jobs, quiet=args.quiet, no_plot=args.no_plot)
    print(text, end="")
    return 0
