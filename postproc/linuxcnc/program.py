"""The program copy LinuxCNC runs: the user's program with the stream gate inserted.

A *segment* is a stretch of motion that LinuxCNC times alone, in its trajectory planner
(repeatable to a servo period): the moves between two task-timed pauses. Task times dwells
(G4), program stops (M0, M1, M60), tool changes and every other M/S/T word with a
user-space wait (spindle, coolant, ...), with a few ms of jitter each; so every such
word between two moves ends a segment, and the stream restarts after it. Per segment
the copy gets

* ``M62 P<n>`` and ``G61.1`` before its first motion block (motion-synchronised: the gate
  goes on in the servo period in which that block's motion starts), and the program's own
  path mode again right after that block. LinuxCNC starts a move as soon as it is queued,
  and decides how a move ends (blend into the next, or stop; half or full acceleration)
  when the next one arrives: after a pause the first move runs while task is still
  queueing the second, so that decision races task. Ending the first block with an exact
  stop takes the race out; by its end task has queued far ahead, and the rest of the
  segment is timed by the trajectory planner alone;
* ``G4 P<settle_s>`` then ``M65 P<n>`` after its last motion block: the drives settle
  and u_c ramps out inside the gate, then the gate drops; with ``digital_in`` an
  ``M66 P<m> L3`` between them waits until the stream has played the segment's end row;

and the copy starts, before any motion, with ``M65 P<n>`` (an aborted run may have left the
gate on) and ``M<rearm_m_code>``: a user M code that
empties and re-fills the stream FIFO (see :mod:`postproc.linuxcnc.hal`), so no row of an
earlier, aborted run is ever played.

Every other line is the user's, byte for byte, in order.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postproc.canon import Blend, MoveKind, Program
from postproc.errors import GCodeError

#: Comment on every line the copy adds, so the user (and the tests) can tell them apart.
TAG = "(postproc:"
#: s, the longest a segment's M65 waits for the stream's end row (``digital_in``): the
#: program goes on after it (a configuration without the stream loaded never hangs).
END_WAIT_S = 2.0


@dataclass(frozen=True)
class Segment:
    """One gate segment: source lines (1-based) of its first and last motion block.

    ``restore``: the G-code that puts back the program's path mode after the first block
    (the mode its last move ran in).
    """

    first_line: int
    last_line: int
    restore: str = "G64"


def path_mode(blend: int, tolerance_mm: float) -> str:
    """G61 / G61.1 / G64 [P] for a move's blend mode; P in the program's units at that point."""
    if blend == Blend.EXACT_STOP:
        return "G61.1"
    if blend == Blend.EXACT_PATH:
        return "G61"
    if not np.isfinite(tolerance_mm):
        return "G64"
    return f"G64 P[{tolerance_mm:.6g} * [#<_metric> + #<_imperial> / 25.4]]"


def segments(program: Program) -> tuple[Segment, ...]:
    """The gate segments of ``program`` (see the module docstring).

    Parameters
    ----------
    program : Program
        The front end's canonical moves and events.

    Returns
    -------
    tuple of Segment, in program order

    Raises
    ------
    GCodeError
        If the program has no motion.
    """
    kind = np.asarray(program.kind)
    # a pause before move i: a dwell move, or an event whose first following move is i
    pause_before = np.zeros(len(kind) + 1, dtype=bool)
    for ev in program.events:
        pause_before[ev.move_index] = True
    out: list[Segment] = []
    first = last = None
    restore = "G64"
    for i, k in enumerate(kind):
        if k == MoveKind.DWELL or pause_before[i]:
            if first is not None:
                out.append(Segment(first, last, restore))
                first = None
        if k == MoveKind.DWELL:
            continue
        line = int(program.call_line[i])     # a main-program line, also inside a subroutine
        if first is None:
            first = line
        elif line < last:
            raise GCodeError("moves out of source order (a loop); the LinuxCNC writer "
                             "needs programs whose main lines run in order", program.source,
                             line)
        if line == first:
            restore = path_mode(int(program.blend[i]), float(program.blend_tolerance_mm[i]))
        last = line
    if first is not None:
        out.append(Segment(first, last, restore))
    if not out:
        raise GCodeError("the program has no motion: nothing to compensate", program.source)
    # a pause inside one block (e.g. G4 on the same line as a move) cannot be split
    for a, b in zip(out, out[1:]):
        if b.first_line <= a.last_line:
            raise GCodeError("a pause shares a block with motion; put it on its own line",
                             program.source, b.first_line)
    return tuple(out)


def read_source(program_path: Path) -> str:
    """The program's text, every byte kept (surrogateescape) and its own line ends."""
    try:
        with open(program_path, encoding="utf-8", errors="surrogateescape", newline="") as f:
            return f.read()
    except OSError as exc:
        raise GCodeError(f"cannot read program: {exc.strerror}", str(program_path)) from None


def program_copy(source: str, segs: tuple[Segment, ...], digital_out: int, settle_s: float,
                 rearm_m_code: int, digital_in: int | None = None) -> str:
    """The text of ``<stem>.linuxcnc.ngc``.

    Parameters
    ----------
    source : str
        The user's program (:func:`read_source`).
    segs : tuple of Segment
    digital_out : int
        ``motion.digital-out-NN`` gating the stream.
    settle_s : float
        Dwell, s, at each segment's end inside the gate (rounded up to whole ms).
    rearm_m_code : int
        The user M code (100-199) that re-arms the stream.
    digital_in : int, optional
        ``motion.digital-in-NN`` that ``<stem>.hal`` nets to the stream's end marker: each
        segment's ``M65`` then waits (``M66 L3``, at most :data:`END_WAIT_S`) until the
        streamer has played the segment's end row, so a dwell that task ends early never
        cuts the stream. None: no wait (the stream ends before the recorded gate drop).

    Returns
    -------
    str
    """
    lines = source.splitlines(keepends=True)
    eol = "\r\n" if lines and lines[0].endswith("\r\n") else "\n"
    starts = {s.first_line: s for s in segs}
    ends = {s.last_line for s in segs}
    dwell = f"{np.ceil(settle_s * 1e3 - 1e-9) / 1e3:.3f}"
    out: list[str] = []
    for lineno, text in enumerate(lines, start=1):
        if lineno == segs[0].first_line:
            # the gate may still be on after an aborted run: off first, then re-arm
            out.append(f"M65 P{digital_out} {TAG} u_c stream off){eol}")
            out.append(f"M{rearm_m_code} {TAG} empty and re-fill the u_c stream){eol}")
        if lineno in starts:
            out.append(f"M62 P{digital_out} {TAG} u_c stream segment starts with the next "
                       f"block){eol}")
            out.append(f"G61.1 {TAG} exact stop at the end of the segment's first block){eol}")
        out.append(text if text.endswith(("\n", "\r")) else text + eol)
        if lineno in starts:
            out.append(f"{starts[lineno].restore} {TAG} the program's path mode again){eol}")
        if lineno in ends:
            out.append(f"G4 P{dwell} {TAG} settle inside the stream segment){eol}")
            if digital_in is not None:
                out.append(f"M66 P{digital_in} L3 Q{END_WAIT_S:g} {TAG} wait for the "
                           f"segment's end row of the u_c stream){eol}")
            out.append(f"M65 P{digital_out} {TAG} u_c stream segment off){eol}")
    return "".join(out)
