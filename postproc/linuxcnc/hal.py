"""The HAL side of the LinuxCNC output: stream file, gate logic, re-arm.

One stream file holds every gate segment back to back: per segment its rows (columns X Y Z
in controller output units, and a 0 marker bit), then one *end row* (zeros, marker 1).
Gate logic, one ``lut5`` evaluated at the end of the servo thread (after ``motion``)::

    streamer.0.enable = dout AND (NOT marker OR NOT dout_previous_period)

so the streamer plays a segment from the period after ``M62`` raises
``motion.digital-out-NN`` (synchronised with the start of the segment's first move) until
it has put the segment's end row on its pins, then stops itself with the next segment's
rows waiting in the FIFO, and starts again on the next rising edge of the gate. A segment
never runs into the next one however long task's dwell at its end takes, so dwell jitter
never accumulates, and no underrun is counted while it waits.

Re-arm (``M<rearm_m_code>`` at the start of the program copy): a user M-code program that
reads the open program's path from LinuxCNC's status and looks at the FIFO: full (fresh)
is left alone, empty (the last run played it all) is filled again, and anything else (an
aborted run left rows) runs ``<stem>.rearm.hal``: the streamer leaves the thread and is
unloaded (its FIFO with whatever rows were left), the bias signals are zeroed, and it is
loaded again and filled with the whole stream.
"""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

import numpy as np

from postproc.config import AXIS_NAMES

# lut5 truth tables (bit i: output for in-0 + 2 in-1 + 4 in-2): the gate, in-0 = dout,
# in-1 = marker, in-2 = dout of the previous period; true for (1,0,0), (1,1,0), (1,0,1).
GATE_FUNCTION = (1 << 1) | (1 << 3) | (1 << 5)
DELAY_FUNCTION = 1 << 1          # out = in-0, read by the gate one period later

REARM_SCRIPT = '''\
#!/usr/bin/python3
"""postproc: re-arm the u_c stream of the program LinuxCNC has open (user M code).

The program copy <stem>.linuxcnc.ngc calls this before its first move. The FIFO is
full (a fresh load): nothing to do. Empty (the last run played it all): fill it again.
Anything else (an aborted run left rows): run <stem>.rearm.hal, which takes the streamer
out of the thread, unloads it (its FIFO goes with it) and loads it again, full.
"""
import os
import re
import subprocess
import sys
import tempfile

import linuxcnc

s = linuxcnc.stat()
s.poll()
ngc = s.file
suffix = ".linuxcnc.ngc"
if not ngc.endswith(suffix):
    sys.exit(f"postproc re-arm: {ngc} is not a postproc program copy (*{suffix})")
hal = ngc[:-len(suffix)] + ".rearm.hal"
folder = os.path.dirname(hal)
with open(hal) as f:
    text = f.read()
rows = int(re.search(r"loadrt streamer depth=(\\d+)", text).group(1)) - 1
stream = re.search(r"loadusr -w halstreamer (.+)", text).group(1).strip()


def getp(pin):
    out = subprocess.run(["halcmd", "-s", "getp", pin], capture_output=True, text=True)
    return int(out.stdout.split()[0])


depth = getp("streamer.0.curr-depth")
if depth == rows:
    sys.exit(0)
# underruns is netted (postproc-uc-underruns): reset it through its signal
cmds = (f"sets postproc-uc-underruns 0\\nloadusr -w halstreamer {stream}\\n" if depth == 0
        else text)
with tempfile.NamedTemporaryFile("w", suffix=".hal") as f:
    f.write(cmds)
    f.flush()
    sys.exit(subprocess.run(["halcmd", "-f", f.name], cwd=folder).returncode)
'''


def stream_rows(segments_uc: list[np.ndarray], scale: float) -> np.ndarray:
    """All segments' rows with their end rows, columns X Y Z marker.

    Parameters
    ----------
    segments_uc : list of (L_i, 3) arrays
        u_c, V, played one row per servo period from the period after the gate rises.
    scale : float
        Controller output units per V.

    Returns
    -------
    (sum(L_i + 1), 4) array
    """
    parts = []
    for uc in segments_uc:
        block = np.zeros((len(uc) + 1, 4))
        block[:-1, :3] = np.asarray(uc, dtype=float) * scale
        block[-1, 3] = 1.0
        parts.append(block)
    return np.concatenate(parts)


def write_stream_to(f: TextIO, rows: np.ndarray, header: str) -> None:
    """``<stem>.stream``: ``#`` header lines, then one row per period (halstreamer format)."""
    f.write("".join(f"# {ln}\n" for ln in header.splitlines()))
    np.savetxt(f, rows, fmt=["%.9g", "%.9g", "%.9g", "%d"], delimiter=" ")


def read_stream(path: str | Path) -> list[np.ndarray]:
    """The segments of a ``<stem>.stream`` file (:func:`write_stream_to`), as written.

    Returns
    -------
    list of (L_i, 3) arrays
        Each segment's rows before its end row, columns X Y Z in controller output units.

    Raises
    ------
    ValueError
        If the file does not end with an end row (marker 1).
    """
    rows = np.loadtxt(path, comments="#", ndmin=2)
    ends = np.flatnonzero(rows[:, 3] == 1)
    if len(ends) == 0 or ends[-1] != len(rows) - 1:
        raise ValueError(f"{path}: the stream does not end with an end row (marker 1)")
    starts = np.concatenate([[0], ends[:-1] + 1])
    return [rows[a:e, :3] for a, e in zip(starts, ends)]


def _stream_lines(n_rows: int, thread: str, stream_name: str) -> list[str]:
    lines = ["# depth = rows + 1: the FIFO's ring buffer keeps one slot free.",
             f"loadrt streamer depth={n_rows + 1} cfg=fffb"]
    for j, axis in enumerate(AXIS_NAMES):
        lines.append(f"net postproc-uc-{axis.lower()} streamer.0.pin.{j}")
    # nets before addf: an unlinked enable pin is TRUE, and an empty FIFO would count
    # an underrun in the thread's first period
    lines += ["net postproc-uc-marker streamer.0.pin.3",
              "net postproc-uc-enable streamer.0.enable",
              "net postproc-uc-depth streamer.0.curr-depth",
              "net postproc-uc-underruns streamer.0.underruns",
              "# First in the thread, so the PID later in the same period uses the new bias.",
              f"addf streamer.0 {thread} 1",
              f"loadusr -w halstreamer {stream_name}"]
    return lines


def hal_text(n_rows: int, digital_out: int, bias_pins: dict[str, str], thread: str,
             stream_name: str, comment: list[str], preroll_s: float = 0.0,
             log: list[str] | None = None, digital_in: int | None = None) -> str:
    """``<stem>.hal``: streamer, its nets to the bias pins, the gate logic, the stream.

    With ``preroll_s`` > 0, a ``oneshot`` holds ``motion.feed-inhibit`` for that long from
    each rising edge of the gate: the segment's first move waits while the stream already
    plays, so NMPFP can raise u_c before the axes move (LinuxCNC starts a move with a step
    of acceleration; u_c may change only by Δū per period). ``log``: the logger's lines
    (:func:`log_lines`), added last. ``digital_in``: the end marker is also netted to
    ``motion.digital-in-NN``, on which the program copy's ``M66`` waits before ``M65``.
    """
    lines = [f"# {c}" for c in comment]
    lines += _stream_lines(n_rows, thread, stream_name)
    for axis in AXIS_NAMES:
        lines.append(f"net postproc-uc-{axis.lower()} => {bias_pins[axis]}")
    lines += [
        "# The gate: plays a segment from the rising edge of the digital out to its end row.",
        "loadrt lut5 names=postproc-gate,postproc-gate-prev",
        f"setp postproc-gate.function {GATE_FUNCTION:#x}",
        f"setp postproc-gate-prev.function {DELAY_FUNCTION:#x}",
        f"addf postproc-gate {thread}",
        f"addf postproc-gate-prev {thread}",
        f"net postproc-uc-dout motion.digital-out-{digital_out:02d} => postproc-gate.in-0 "
        "postproc-gate-prev.in-0",
        "net postproc-uc-marker => postproc-gate.in-1",
        "net postproc-uc-dout-prev postproc-gate-prev.out => postproc-gate.in-2",
        "net postproc-uc-enable postproc-gate.out",
    ]
    if digital_in is not None:
        lines += ["# The end marker to the program copy: M66 waits for it before M65.",
                  f"net postproc-uc-marker => motion.digital-in-{digital_in:02d}"]
    if preroll_s > 0:
        lines += [
            "# Pre-roll: the first move of a segment waits while u_c ramps up.",
            "loadrt oneshot names=postproc-preroll",
            f"setp postproc-preroll.width {preroll_s:g}",
            "setp postproc-preroll.retriggerable 0",
            f"addf postproc-preroll {thread}",
            "net postproc-uc-dout => postproc-preroll.in",
            "net postproc-uc-preroll postproc-preroll.out => motion.feed-inhibit",
        ]
    return "\n".join(lines + (log or []) + [""])


#: The logger's sampler line starts so (the controller run extends it with its own channel).
LOG_LOADRT = "loadrt sampler depth="
#: Its FIFO depth, servo periods: what halsampler may fall behind (16 s at 1 kHz).
LOG_DEPTH = 16384


def log_lines(stem: str, names: list[str], scale: float, thread: str) -> list[str]:
    """The logger of ``<stem>.hal``: a ``sampler`` recording the run log every servo period.

    Channels, in the run-log order of :mod:`postproc.identify.log` (12 floats):
    ``x_cmd_mm x_meas_mm x_u_V x_uc_V y_cmd_mm …``; cmd, meas and u are the user's signals
    ``names`` (3 per axis, :func:`postproc.identify.plan.hal_signal_names`), u_c is the
    stream's own ``postproc-uc-<axis>``. u and u_c are in controller output units on HAL;
    with ``scale`` (units per V) other than 1 a ``scale`` component divides them by it, so
    the log is in V. Added last, so it samples after the PID in the same period.
    """
    lines = ["# Logger (controller.linuxcnc.log): one row per servo period in the run-log",
             "# format of postproc refine (postproc/identify/log.py): x_cmd_mm x_meas_mm x_u_V",
             "# x_uc_V y_cmd_mm ... z_uc_V. Capture while the program runs:",
             f"#   halsampler -c 0 -t > {stem}.log",
             f"# then: postproc refine {stem}.nc --machine M --log {stem}.log",
             f"{LOG_LOADRT}{LOG_DEPTH} cfg={'f' * 4 * len(AXIS_NAMES)}"]
    conv = []
    for j, axis in enumerate(AXIS_NAMES):
        a = axis.lower()
        cmd, meas, u = names[3 * j:3 * j + 3]
        sources = [cmd, meas, u, f"postproc-uc-{a}"]
        if scale != 1.0:
            for i in (2, 3):
                comp = f"postproc-log-{'u' if i == 2 else 'uc'}-{a}"
                conv.append((comp, sources[i]))
                sources[i] = comp
        for i, src in enumerate(sources):
            lines.append(f"net {src} => sampler.0.pin.{4 * j + i}")
    if conv:
        lines = (lines[:6] + [f"loadrt scale names={','.join(c for c, _ in conv)}"]
                 + lines[6:])
        for comp, src in conv:
            lines += [f"setp {comp}.gain {1.0 / scale:.12g}", f"net {src} => {comp}.in",
                      f"net {comp} {comp}.out", f"addf {comp} {thread}"]
    lines.append(f"addf sampler.0 {thread}")
    return lines


def rearm_text(n_rows: int, thread: str, stream_name: str) -> str:
    """``<stem>.rearm.hal``: empty the FIFO (unload the streamer), load it, fill it."""
    lines = ["# postproc: re-arm the u_c stream (run by the re-arm M code; cwd = this folder)",
             "# after an aborted run: the streamer leaves the thread before it is unloaded",
             "# (unloading a function the running thread still calls can stall the thread).",
             "delf streamer.0 " + thread,
             "loadusr -w sleep 0.05",
             "unloadrt streamer"]
    lines += [f"sets postproc-uc-{a.lower()} 0" for a in AXIS_NAMES]
    lines += ["sets postproc-uc-marker 0"]
    lines += _stream_lines(n_rows, thread, stream_name) + [""]
    return "\n".join(lines)
