"""Identify a machine's friction, J and B: write the test program, or fit its log.

    postproc identify --plan --machine M [-o ident.nc] [--max-speed MM_S]
                      [--hal-cmd PATTERN --hal-fb PATTERN --hal-u PATTERN]
        writes the identification program (G-code) and ident.hal, a HAL file that
        captures the log with halsampler (channels in the CSV column order below; the
        signal names are pncconf's unless given, {axis} = x, y, z, {joint} = 0, 1, 2).
        The program's header says how to run and log it and how long it takes (as
        postproc plans it). Its fast passes run above motion.feed_max_mm_s (B needs
        them): raise the controller's feed limit for the run (the header and the note
        printed say to what), or cap them with --max-speed.

    postproc identify LOG --machine M [-o machine.yaml] [--axes X,Y,Z] [--feed-max MM_S]
        fits per axis the Stribeck parameters of eq. (7) in both directions (d_s±, d_c±,
        Ω₁±, Ω₂±) from the settled control signal at each speed, B from the viscous slope
        and J from the acceleration passes; prints each value with its uncertainty and
        the fit residuals; writes the machine file (the given one with these values
        replaced, without its comments), <out>.stribeck.png (fitted curve over the
        measured points) and <out>.identify.json. M is the machine file of part
        programs: one whose motion.feed_max_mm_s admits the identification's fast passes
        (raised for the run) is refused, as the fitted file would copy that limit,
        unless --feed-max gives the part-program feed limit for the fitted file.

LOG is a CSV with a header row and columns
    t_s, x_cmd_mm, x_meas_mm, x_u_V, y_cmd_mm, y_meas_mm, y_u_V, z_cmd_mm, z_meas_mm, z_u_V
(time; per axis the commanded position, the measured position and the control signal in
V; an axis may be left out), or the output of `halsampler [-t]` run with the HAL file
from --plan. r_g, K_a, K_t and the period come from the machine file.
"""

from __future__ import annotations

import argparse
import copy
import math
from pathlib import Path

from postproc.errors import InputError

# The identify package (scipy.signal, numba) is imported in the functions below, so that
# `postproc --help` and the other commands do not pay for it at start-up.


def add_arguments(p: argparse.ArgumentParser) -> None:
    from postproc.identify.plan import HAL_SIGNALS

    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.add_argument("log", type=Path, nargs="?", default=None,
                   help="log of the identification run (CSV or halsampler output)")
    p.add_argument("--plan", action="store_true",
                   help="write the identification program instead of fitting a log")
    p.add_argument("--machine", type=Path, required=True, help="machine file (YAML)")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="--plan: the G-code file (default ident.nc); otherwise the machine "
                        "file to write (default <log stem>.machine.yaml next to the log)")
    p.add_argument("--max-speed", type=float, default=None, metavar="MM_S",
                   help="--plan: cap every pass' speed (mm/s), e.g. at motion.feed_max_mm_s "
                        "if the controller clamps G1 feeds to it (default: the axis limits)")
    for key, flag in (("cmd_mm", "--hal-cmd"), ("meas_mm", "--hal-fb"), ("u_V", "--hal-u")):
        p.add_argument(flag, default=HAL_SIGNALS[key], metavar="PATTERN",
                       help=f"--plan: HAL signal logged as <axis>_{key} (default "
                            f"{HAL_SIGNALS[key]}, pncconf's; {{axis}} = x, y, z, "
                            "{joint} = 0, 1, 2)")
    p.add_argument("--feed-max", type=float, default=None, metavar="MM_S",
                   help="fit: motion.feed_max_mm_s of the fitted machine file (default: the "
                        "given file's, unless it was raised for the identification run)")
    p.add_argument("--presliding", action="store_true",
                   help="fit: write the reversal test's pre-sliding travel into the machine "
                        "file (friction.presliding_um, the optimiser's optional pre-sliding "
                        "branch); default: reported only")
    p.add_argument("--axes", default=None,
                   help="comma-separated axes (default: all for --plan, those in the log "
                        "otherwise)")


def _axes(text: str | None) -> tuple[str, ...] | None:
    from postproc.config import AXIS_NAMES

    if text is None:
        return None
    names = tuple(a.strip().upper() for a in text.split(",") if a.strip())
    bad = [a for a in names if a not in AXIS_NAMES]
    if not names or bad:
        raise InputError(f"--axes: expected a comma-separated list of X, Y, Z (got {text!r})")
    return names


def _part_machine(machine, feed_max_mm_s: float | None):
    """The machine file the fitted one is written from, with its part-program feed limit.

    A file whose ``motion.feed_max_mm_s`` admits the identification plan's fastest pass
    was raised for the run (part programs use a fraction of the axis speed): its limit
    must not be copied into the fitted file, so it is refused without ``--feed-max``.
    """
    from postproc.config import parse_machine
    from postproc.identify.plan import fastest_pass_mm_s

    if feed_max_mm_s is not None:
        if not (feed_max_mm_s > 0 and math.isfinite(feed_max_mm_s)):
            raise InputError(f"--feed-max: must be a finite speed above 0 mm/s "
                             f"(got {feed_max_mm_s:g})")
        data = copy.deepcopy(machine.raw)
        data["motion"]["feed_max_mm_s"] = float(feed_max_mm_s)
        return parse_machine(data, machine.source)
    top = fastest_pass_mm_s(machine)
    if machine.motion.feed_max_mm_s >= top:
        raise InputError(
            f"{machine.source}: motion.feed_max_mm_s = {machine.motion.feed_max_mm_s:g} mm/s "
            f"admits the identification's fastest pass ({top:.3f} mm/s): it looks raised for "
            "the identification run, and the fitted machine file would copy it into the "
            "planning of part programs. Fit with the machine file of your part programs, or "
            "give --feed-max MM_S for the fitted file")
    return machine


def run(args: argparse.Namespace) -> int:
    from postproc.config import AXIS_NAMES, load_machine
    from postproc.identify.fit import identify
    from postproc.identify.log import read_log
    from postproc.identify.output import format_table, write_machine_file, write_report
    from postproc.identify.plan import (PlanSettings, hal_signal_names, machine_for_plan,
                                        make_plan, planned_duration_s, top_feed_mm_s,
                                        write_gcode, write_hal)
    from postproc.identify.plot import plot_stribeck
    from postproc.outputs import text_producer, write_set

    machine = load_machine(args.machine)
    axes = _axes(args.axes)
    if args.plan:
        if args.log is not None:
            raise InputError("give either --plan or a LOG to fit, not both")
        out = args.output if args.output is not None else Path("ident.nc")
        if args.max_speed is not None and not args.max_speed > 0:
            raise InputError(f"--max-speed: must be above 0 mm/s (got {args.max_speed:g})")
        plan = make_plan(machine, PlanSettings(speed_cap_mm_s=args.max_speed),
                         axes=axes or AXIS_NAMES)
        hal_path = out.with_suffix(".hal")
        log_name = out.with_suffix(".log").name
        signals = {"cmd_mm": args.hal_cmd, "meas_mm": args.hal_fb, "u_V": args.hal_u}
        hal_signal_names(signals)                   # refuse bad patterns before writing
        run_machine = machine_for_plan(machine, plan)
        # how long the run takes, from the program as postproc plans it (exact stops,
        # jerk-limited ramps, dwells) with the feed limit of the run
        duration = planned_duration_s(write_gcode(plan), run_machine)
        gcode = write_gcode(plan, duration_s=duration, hal_file=hal_path.name,
                            log_file=log_name, machine_file=str(args.machine))
        hal = write_hal(plan, signals=signals, hal_file=hal_path.name, log_file=log_name)
        # one set: both files or neither, never over the machine file
        write_set(out.parent, out.name, [text_producer(out.name, gcode),
                                         text_producer(hal_path.name, hal)],
                  inputs=[args.machine])
        print(f"wrote {out} ({len(plan.passes)} passes, about {duration / 60:.1f} min as "
              f"postproc plans it) and {hal_path}")
        top = top_feed_mm_s(plan)
        if top > machine.motion.feed_max_mm_s:
            # the planner clamps G1 to feed_max: the fast passes (B) would run slower
            print(f"note: the program feeds up to {top:.3f} mm/s, above motion.feed_max_mm_s = "
                  f"{machine.motion.feed_max_mm_s:g} mm/s; run it with the controller's feed "
                  f"limit raised to {top:.3f} mm/s, or write it with --max-speed at the "
                  "controller's clamp; fit the log with this machine file, not a raised one")
        return 0
    if args.log is None:
        raise InputError("give the LOG of an identification run, or --plan to write the "
                         "program that makes one")
    out = args.output if args.output is not None else (
        args.log.parent / f"{args.log.name.rsplit('.', 1)[0]}.machine.yaml")
    machine = _part_machine(machine, args.feed_max)
    log = read_log(args.log, machine.sample_period_s)
    ident = identify(log, machine, axes)
    stem = out.name.removesuffix(".yaml").removesuffix(".yml")
    png = out.parent / f"{stem}.stribeck.png"
    report = out.parent / f"{stem}.identify.json"
    print(format_table(machine, ident))

    def files(staging: Path) -> list[Path]:
        names = [staging / p.name for p in (out, png, report)]
        write_machine_file(names[0], machine, ident, args.presliding)
        plot_stribeck(names[1], machine, ident)
        write_report(names[2], machine, ident)
        return names

    # one set: the three files or none, never over the log or the machine file it read
    write_set(out.parent, stem, [files], inputs=[args.log, args.machine])
    print(f"wrote {out}, {png} and {report}")
    return 0
