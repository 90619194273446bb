"""Replay the written LinuxCNC files in a headless LinuxCNC and measure the stream.

What the done-when of the LinuxCNC output asks: every streamed row reaches the drive
(``pid.N.bias``) within 2 servo periods of the commanded-trajectory sample it was computed
for, no row is left in the FIFO at the end, and at most 2 underruns.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postproc.canon import Compensation
from postproc.linuxcnc.reference import (ControllerReference, cmd_signals, from_recording,
                                         num_dio,
                                         run_files, user_ini_of)
from postproc.linuxcnc.run import Recording, run_copy
from postproc.config import Machine
from postproc.writers.linuxcnc import options

#: Shifts (servo periods) searched when matching the played bias to u_c.
MAX_SHIFT = 10


@dataclass(frozen=True)
class StreamCheck:
    """The replay's measurements.

    lag_periods : (S,) int, per segment the shift that best matches bias and u_c
        (positive: the bias comes late)
    max_error : float, max |bias - u_c * scale| at shift 0 over every segment
    rows_left : int, curr-depth at the end
    underruns : int
    max_position_diff_mm : float, replay vs reference trajectory, per segment from its rise
    recording : Recording
    """

    lag_periods: np.ndarray
    max_error: float
    rows_left: int
    underruns: int
    max_position_diff_mm: float
    recording: Recording


def streamed(out_dir: Path, stem: str, cref: ControllerReference,
             scale: float = 1.0) -> Compensation:
    """u_c as the written ``<stem>.stream`` holds it, V, on the controller reference.

    Raises
    ------
    ValueError
        If the stream's segments do not fit the reference's (their count, or a segment
        longer than its samples).
    """
    from postproc.linuxcnc.hal import read_stream

    segs = read_stream(Path(out_dir) / f"{stem}.stream")
    if len(segs) != len(cref.segments):
        raise ValueError(f"{stem}.stream has {len(segs)} segment(s), the reference "
                         f"{len(cref.segments)}")
    uc = np.zeros((len(cref.reference), 3))
    for (a, b), rows in zip(cref.segments, segs):
        if len(rows) > b - a:
            raise ValueError(f"{stem}.stream: a segment of {len(rows)} rows for {b - a} "
                             "samples")
        uc[a:a + len(rows)] = rows / scale
    return Compensation(cref.reference, uc, uc, uc)


def replay(out_dir: Path, stem: str, machine: Machine, comp: Compensation,
           cref: ControllerReference, scale: float = 1.0, digital_out: int = 0,
           rearm_m_code: int = 150, keep: Path | None = None,
           log_to: Path | None = None) -> StreamCheck:
    """Run ``<stem>.linuxcnc.ngc`` with ``<stem>.hal`` from ``out_dir`` and measure it.

    ``log_to``: where to put the run log, when ``<stem>.hal`` has the logger.
    """
    out_dir = Path(out_dir)
    names = [f"{stem}.linuxcnc.ngc", f"{stem}.hal", f"{stem}.rearm.hal", f"{stem}.stream",
             f"M{rearm_m_code}"]
    files = {n: (out_dir / n).read_text(errors="surrogateescape") for n in names}
    opts = options(machine)
    rec = run_copy(run_files(files, stem), names[0], machine,
                   num_dio({**opts, "digital_out": digital_out}),
                   expected_s=float(cref.reference.t_s[-1]), keep=keep,
                   user_ini=user_ini_of(opts, machine), ini_hal=opts["ini_hal"],
                   cmd_signals=cmd_signals(opts), log_to=log_to)
    return measure(rec, comp, cref, scale)


def measure(rec: Recording, comp: Compensation, cref: ControllerReference,
            scale: float = 1.0) -> StreamCheck:
    """Compare a replay's recorded bias with the compensation it streamed.

    Each segment is compared from the replay's own rising edge of the gate (task-timed
    pauses between segments shift them by a few periods from run to run, and the stream
    follows): segment ``i`` starts at sample ``a_i`` of the reference and at the replay's
    rise ``r_i`` + 1, so shift 0 means the row reaches the drive in the period of the sample
    it was computed for.
    """
    again = from_recording(rec, cref.source, cref.program_segments, Path(cref.reference.source))
    ref = cref.reference
    k0 = int(np.flatnonzero(rec.gate)[0]) - 1
    want = comp.u_c_V * scale
    lags, worst, pos_diff = [], 0.0, 0.0
    for (a, b), (a2, b2) in zip(cref.segments, again.segments):
        # a and a2 both index the first streamed period (rise + 1) of their own recording
        base = k0 + a2 - a
        seg_want = want[a:b]
        errs = []
        for s in range(-MAX_SHIFT, MAX_SHIFT + 1):
            lo, hi = max(0, -s), min(b - a, len(rec.bias) - (base + a) - s)
            errs.append(np.max(np.abs(rec.bias[base + a + lo + s:base + a + hi + s]
                                      - seg_want[lo:hi])) if hi > lo else np.inf)
        lags.append(int(np.argmin(errs)) - MAX_SHIFT)
        worst = max(worst, errs[MAX_SHIFT])
        pos_diff = max(pos_diff, float(np.max(np.abs(
            rec.position_mm[base + a:base + b] - ref.position_mm[a:b]))))
    return StreamCheck(lag_periods=np.array(lags), max_error=float(worst),
                       rows_left=int(rec.depth[-1]), underruns=int(rec.underruns.max()),
                       max_position_diff_mm=pos_diff, recording=rec)
