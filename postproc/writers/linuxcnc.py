"""LinuxCNC: stream u_c(k) into the servo loop, computed on the motion LinuxCNC makes.

The compensation is computed on LinuxCNC's own commanded trajectory: the program copy is
run once in a headless LinuxCNC simulator with the machine file's limits and servo period
(:mod:`postproc.linuxcnc`), every servo period is recorded, and NMPFP is solved per gate
segment on that record. LinuxCNC's trajectory planner repeats its timing to a servo period
from run to run; task-timed pauses (dwells, M0/M1, tool changes, spindle and coolant words)
do not, so the stream restarts after each. Files, for a configuration whose servo thread
runs at ``sample_period_s``:

``<stem>.linuxcnc.ngc`` — the program to run: a copy of the user's (which is only read)
with ``M<rearm_m_code>`` before the first move, and per segment ``M62 P<n>`` before its
first motion block, ``G4 P<settle_s>`` and ``M65 P<n>`` after its last.

``<stem>.hal`` — add to the configuration (``HALFILE = <stem>.hal`` after the file that
creates motion and the PID loops): ``streamer`` first in the servo thread (so the PID that
runs later in the same period sees the new value), nets to the ``bias_pins`` (default
``pid.N.bias``: added to ``pid.N.output``, the drive command, the paper's injection point
of Fig. 1 / eq. 6), the gate logic (a ``lut5`` after ``motion``), and the stream loaded into
the FIFO.

``<stem>.stream`` — the ``halstreamer`` file: per segment one row per servo period
(columns X Y Z in controller output units, ``u_c_V * output_scale_per_V``, and a 0 marker
bit), then an end row (zeros, marker 1) at which the streamer stops until the next segment.

``<stem>.rearm.hal`` and ``M<rearm_m_code>`` — the re-arm: an executable user M code
(put it in ``[RS274NGC]USER_M_PATH``) that runs ``<stem>.rearm.hal`` next to the open
program: the FIFO is emptied and re-filled, so a run after an aborted one starts clean.

Options (``controller.linuxcnc``): ``digital_out`` (0-63, default 0), ``digital_in``
(a free ``motion.digital-in-NN``, 0-63, default none: ``<stem>.hal`` nets the stream's end
marker to it, and each segment's ``M65`` waits for it with ``M66 P<n> L3``, so however
early task ends a settle dwell, the stream has played the segment to its end row),
``output_scale_per_V`` (1.0), ``bias_pins`` (axis -> pin), ``thread`` (``servo-thread``),
``stream_path`` (``<stem>.stream``, as ``<stem>.hal`` names it: relative to the
configuration folder), ``rearm_m_code`` (100-199, default 150), ``preroll_s`` (default
0.1 s: ``motion.feed-inhibit`` is held that long from each segment's gate edge, so u_c can
ramp up before the axes move; 0 turns it off where the configuration drives feed-inhibit),
``ini`` (the user's LinuxCNC INI: the controller run takes its servo period, limits and
planner settings, checked against the machine file; :mod:`postproc.linuxcnc.ini`) and
``ini_hal`` (``sim``, default: its HAL files are replaced by loop-back joints; ``user``:
they run as they are), ``log`` (false; true adds the run logger of ``postproc refine`` to
``<stem>.hal``: :func:`postproc.linuxcnc.hal.log_lines`) and ``log_signals`` (the
configuration's signals it samples, patterns as ``postproc identify --hal-cmd`` takes;
pncconf's names by default), ``du_max_V`` (the stream's Δū, V per servo period; the
machine file's ``nmpfp.du_max_V`` by default), ``lag_share`` (0 … 1, default 1: the share
of the servo loop's own friction-free lag, R − P*, that u_c removes besides friction; eq. 14
is 0. LinuxCNC plans without a jerk limit, and at each step of acceleration the loop lags R
by more than friction does: :func:`postproc.linuxcnc.reference.compensate_segments`).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from postproc.canon import Compensation
from postproc.errors import InputError
from postproc.config import Machine
from postproc.writers._common import check_compensation
from postproc.identify.plan import HAL_SIGNALS, hal_signal_names
from postproc.writers._options import (Option, axis_map, boolean, choice, integer, number,
                                       read_options, text)

NAME = "linuxcnc"
_PIN = re.compile(r"^[A-Za-z0-9_.\-]+$")


def _pin_name(v: Any) -> str | None:
    return None if isinstance(v, str) and _PIN.match(v) else "must be a HAL pin name"


def _log_signals(v: Any) -> str | None:
    if not isinstance(v, dict) or not all(isinstance(x, str) for x in v.values()):
        return "must be a mapping of cmd_mm, meas_mm, u_V to HAL signal name patterns"
    unknown = sorted(set(v) - set(HAL_SIGNALS))
    if unknown:
        return f"has unknown key {unknown[0]!r}; keys are {', '.join(HAL_SIGNALS)}"
    try:
        hal_signal_names(v)
    except InputError as exc:
        return str(exc)
    return None


def _share(v: Any) -> str | None:
    problem = number(at_least=0.0)(v)
    return problem or (None if v <= 1.0 else "must be at most 1")


OPTIONS: dict[str, Option] = {
    "digital_out": Option(0, integer(at_least=0, at_most=63),
                          "motion.digital-out-NN that gates the stream, M62/M65 P number"),
    "digital_in": Option(None, integer(at_least=0, at_most=63),
                         "a free motion.digital-in-NN: each segment's M65 waits on it (M66) "
                         "until the stream has played its end row (default: no wait)"),
    "output_scale_per_V": Option(1.0, number(nonzero=True),
                                 "controller output units per V of u_c"),
    "bias_pins": Option({"X": "pid.0.bias", "Y": "pid.1.bias", "Z": "pid.2.bias"},
                        axis_map(_pin_name), "HAL input pin each axis' column is netted to"),
    "thread": Option("servo-thread", text(), "HAL thread running the servo loop"),
    "stream_path": Option("", text(), "path of the .stream file as the HAL file names it"),
    "rearm_m_code": Option(150, integer(at_least=100, at_most=199),
                           "user M code that re-arms the stream at the program start"),
    "preroll_s": Option(0.1, number(at_least=0.0),
                        "s, motion.feed-inhibit held from each gate edge while u_c ramps up "
                        "(0: off, if the configuration uses feed-inhibit)"),
    "log": Option(False, boolean(), "add the run logger to <stem>.hal (a sampler of the "
                                    "commanded and measured position, u and u_c per period)"),
    "log_signals": Option(dict(HAL_SIGNALS), _log_signals,
                          "the configuration's HAL signals the logger samples: patterns "
                          "with {axis} or {joint} for cmd_mm, meas_mm, u_V"),
    "du_max_V": Option(None, number(above=0.0),
                       "V per servo period, Δū of the stream (default: nmpfp.du_max_V); "
                       "LinuxCNC reverses axes under a step of acceleration"),
    "lag_share": Option(1.0, _share,
                        "share of the controller's own friction-free lag R - P* that u_c also "
                        "removes (0: eq. 14 aims at P*; 1: at R); LinuxCNC steps acceleration"),
    "ini": Option("", text(), "the user's LinuxCNC INI the controller run takes its motion "
                              "settings from (relative to the machine file)"),
    "ini_hal": Option("sim", choice("sim", "user"),
                      "with ini: sim replaces its HAL files by loop-back joints, user runs "
                      "them (a simulator configuration)"),
}


def describe() -> str:
    """One line for ``--help`` and the report."""
    return ("LinuxCNC: u_c computed on LinuxCNC's own trajectory (headless run); "
            "<stem>.linuxcnc.ngc, <stem>.hal, <stem>.stream, re-arm M code")


def options(machine: Machine) -> dict[str, Any]:
    """The checked ``controller.linuxcnc`` options, plus ``settle_s`` from ``motion``."""
    opts = read_options(NAME, machine.controller.options.get(NAME), OPTIONS, machine.source)
    return {**opts, "settle_s": machine.motion.settle_s}


def write(comp: Compensation, machine: Machine, out_dir: Path, stem: str,
          program_path: Path | None, options_: dict[str, Any]) -> list[Path]:
    """Write the LinuxCNC files for ``comp``, computed on LinuxCNC's run of the program.

    Parameters
    ----------
    comp : Compensation
        Computed by :func:`postproc.linuxcnc.reference.compensate_segments` on the
        controller reference of ``program_path``.
    machine : Machine
    out_dir : Path
        The staging folder.
    stem : str
    program_path : Path
        The program; read, never written.
    options_ : dict
        ``controller.linuxcnc``; see the module docstring.

    Returns
    -------
    list of Path

    Raises
    ------
    InputError
        No program, LinuxCNC not installed, no cached LinuxCNC run of the program (the
        writer never starts LinuxCNC itself), or ``comp`` was not computed on that run's
        trajectory (a silently misaligned table is never written).
    """
    from postproc.linuxcnc.reference import controller_reference

    if program_path is None:
        raise InputError("the linuxcnc writer needs the G-code program: its stream is "
                         "computed on LinuxCNC's run of it")
    opts = {**read_options(NAME, options_, OPTIONS, machine.source),
            "settle_s": machine.motion.settle_s}
    cref = controller_reference(Path(program_path), machine, opts,
                                expected_s=float(comp.reference.t_s[-1]), run=False)
    return write_files(comp, cref, out_dir, stem, opts)


def write_files(comp: Compensation, cref, out_dir: Path, stem: str,
                opts: dict[str, Any]) -> list[Path]:
    """The files of :func:`write` for a given controller reference (``ControllerReference``)."""
    from postproc.linuxcnc.reference import copy_files, segments_uc

    n = check_compensation(comp)
    ref = cref.reference
    if (n != len(ref) or comp.reference.sample_period_s != ref.sample_period_s
            or not np.allclose(comp.reference.position_mm, ref.position_mm, rtol=0,
                               atol=1e-9)):
        raise InputError(f"{ref.source}: the compensation was not computed on LinuxCNC's "
                         "trajectory of this program; the linuxcnc writer would write a "
                         "misaligned stream")
    files = copy_files(cref.source, cref.program_segments, stem, segments_uc(comp, cref),
                       opts, opts["stream_path"] or f"{stem}.stream")
    out: list[Path] = []
    for name, data in files.items():
        path = Path(out_dir) / name
        with open(path, "w", encoding="utf-8", errors="surrogateescape", newline="") as f:
            f.write(data)
        if data.startswith("#!"):
            path.chmod(0o755)
        out.append(path)
    return out
