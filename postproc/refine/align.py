"""Finding a program's motion in a run log, and checking the log against the table it ran.

A log is aligned by what was commanded, not by its clock: the shift s of the log's
``<a>_cmd_mm`` against the reference R the tables were computed on is the one that best
matches their velocities (cross-correlation), and then the positions must agree to
CMD_TOLERANCE_MM over the whole program (else it is another program, other work offsets,
or a feed override). The u_c the log says was applied is then compared with the table the
run claims to have played, allowing a time shift of the table against the motion of up to
MAX_TABLE_SHIFT_S (a player started a few periods early or late): a log whose u_c differs
beyond that is refused, naming the axis, time, program line and both values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from postproc.canon import Reference
from postproc.config import AXIS_NAMES
from postproc.identify.log import IdentLog, LogFileError

#: The logged command must equal the program's reference to this, mm (the logger's
#: rounding is 0.1 nm; a planner's or an offset's difference is far larger).
CMD_TOLERANCE_MM = 1e-3
#: The largest shift of the played table against the motion that is still "the same table".
MAX_TABLE_SHIFT_S = 0.005
#: Step of the search for that shift, s.
TABLE_SHIFT_STEP_S = 1e-4
#: After the best shift, the log's u_c must equal the table to this (V) plus this share of
#: the table's largest |u_c| (DAC quantization, a fractional shift's interpolation).
UC_TOLERANCE_V = 5e-3
UC_TOLERANCE_SHARE = 0.05


@dataclass(frozen=True)
class AlignedRun:
    """One log, cut to the program's samples (N = the reference's length).

    Attributes
    ----------
    start : int
        Row of the log at the reference's sample 0.
    meas_mm : (N, 3) ndarray
        Measured positions P(k) (NaN for axes not in the log).
    uc_V : (N, 3) ndarray
        u_c actually applied at sample k.
    table_shift_s : (3,) ndarray
        Best shift of the claimed table against the motion per axis (positive: the
        table ran late); NaN without a claimed table or for an axis without u_c.
    present : (3,) bool
    source : str
    """

    start: int
    meas_mm: np.ndarray
    uc_V: np.ndarray
    table_shift_s: np.ndarray
    present: np.ndarray
    source: str


def _where(reference: Reference, k: int) -> str:
    line = int(reference.line[k]) if reference.line is not None else 0
    return f"t = {reference.t_s[k]:.3f} s" + (f", line {line}" if line > 0 else "")


def find_start(log: IdentLog, reference: Reference) -> int:
    """The log row at the reference's first sample, by the commanded motion.

    Parameters
    ----------
    log : IdentLog
        ``cmd_mm`` (M, 3), M ≥ N.
    reference : Reference
        R(k), (N, 3) mm.

    Returns
    -------
    int
        s in 0 … M − N maximising Σ_axes Σ_k ΔR(k) Δcmd(s + k).

    Raises
    ------
    LogFileError
        The log is shorter than the program.
    """
    from scipy.signal import correlate

    R = np.asarray(reference.position_mm)
    n, m = R.shape[0], len(log)
    if m < n:
        raise LogFileError(f"{log.source}: {m} samples ({m * log.sample_period_s:.3f} s), the "
                           f"program's reference has {n} ({n * reference.sample_period_s:.3f} "
                           f"s): the log does not cover the whole program")
    score = np.zeros(m - n + 1)
    for j in range(3):
        if not log.present[j]:
            continue
        vr = np.diff(R[:, j])
        vl = np.diff(log.cmd_mm[:, j])
        if not np.any(vr):
            continue
        score += correlate(vl, vr, mode="valid", method="fft")
    # the first of equal scores: deterministic, and a program with no motion at all starts at 0
    return int(np.argmax(np.round(score, 12)))


def check_path(log: IdentLog, reference: Reference, start: int, program: str) -> None:
    """Refuse a log whose commanded path is not the reference's (CMD_TOLERANCE_MM).

    Raises
    ------
    LogFileError
        Naming the axis, the first differing sample (time and program line), both values.
    """
    R = np.asarray(reference.position_mm)
    n = R.shape[0]
    for j, a in enumerate(AXIS_NAMES):
        if not log.present[j]:
            if np.ptp(R[:, j]) > CMD_TOLERANCE_MM:
                raise LogFileError(f"{log.source}: axis {a} moves in {program} but the log has "
                                   f"no {a.lower()}_cmd_mm column")
            continue
        dev = np.abs(log.cmd_mm[start:start + n, j] - R[:, j])
        bad = np.flatnonzero(dev > CMD_TOLERANCE_MM)
        if bad.size:
            k = int(bad[0])
            raise LogFileError(
                f"{log.source}: the commanded path is not {program}'s: at {_where(reference, k)} "
                f"of the program (log row {start + k}) {a.lower()}_cmd_mm = "
                f"{log.cmd_mm[start + k, j]:.6f} mm, the program's reference "
                f"{R[k, j]:.6f} mm (differs by {dev[k]:.6f} mm; the largest difference is "
                f"{dev.max():.6f} mm): another program, other work offsets, or a feed override")


def table_shift(uc_log_V: np.ndarray, table_V: np.ndarray, Ts_s: float) -> tuple[float, float]:
    """Best shift τ of ``table_V`` against the logged u_c and the largest residual there.

    Parameters
    ----------
    uc_log_V, table_V : (N,) ndarray
        u_c the log says was applied, and the table's u_c, at the reference's samples.
    Ts_s : float

    Returns
    -------
    (τ_s, residual_V)
        ``uc_log(k) ≈ table(k − τ/Ts)`` (linear interpolation), τ within
        ±MAX_TABLE_SHIFT_S; the max |difference| at that τ.
    """
    n = table_V.shape[0]
    k = np.arange(n, dtype=float)
    best = (0.0, np.inf, np.inf)
    steps = int(round(MAX_TABLE_SHIFT_S / TABLE_SHIFT_STEP_S))
    for i in range(-steps, steps + 1):
        tau = i * TABLE_SHIFT_STEP_S
        shifted = np.interp(k - tau / Ts_s, k, table_V)
        diff = uc_log_V - shifted
        ss = float(diff @ diff)
        # the first (smallest |τ| on ties, as i runs from -steps) of equal fits wins
        if ss < best[1] - 1e-15 or (abs(ss - best[1]) <= 1e-15 and abs(tau) < abs(best[0])):
            best = (tau, ss, float(np.max(np.abs(diff))))
    return best[0], best[2]


def align_run(log: IdentLog, reference: Reference, table_uc_V: np.ndarray | None = None,
              program: str = "the program", table: str = "the table") -> AlignedRun:
    """Cut a run log to the program's samples and check it against the claimed table.

    Parameters
    ----------
    log : IdentLog
        With ``uc_V`` (a run log, :func:`postproc.identify.log.read_run_log`).
    reference : Reference
        The reference the table was computed on, (N, 3) mm.
    table_uc_V : (N, 3) ndarray, optional
        The table the run claims to have played; None: not checked.
    program, table : str
        Names for the messages.

    Returns
    -------
    AlignedRun

    Raises
    ------
    LogFileError
        Too short, another commanded path (:func:`check_path`), or a u_c that is not the
        table's even after the best shift.
    """
    if log.uc_V is None:
        raise LogFileError(f"{log.source}: no u_c columns: not a run log")
    start = find_start(log, reference)
    check_path(log, reference, start, program)
    n = len(reference)
    meas = log.meas_mm[start:start + n].copy()
    uc = log.uc_V[start:start + n].copy()
    shifts = np.full(3, np.nan)
    if table_uc_V is not None:
        for j, a in enumerate(AXIS_NAMES):
            if not log.present[j]:
                continue
            tab = np.asarray(table_uc_V[:, j], dtype=float)
            tau, res = table_shift(uc[:, j], tab, reference.sample_period_s)
            tol = UC_TOLERANCE_V + UC_TOLERANCE_SHARE * float(np.max(np.abs(tab)))
            if res > tol:
                shifted = np.interp(np.arange(n) - tau / reference.sample_period_s,
                                    np.arange(n), tab)
                k = int(np.argmax(np.abs(uc[:, j] - shifted)))
                raise LogFileError(
                    f"{log.source}: {a.lower()}_uc_V is not {table}'s: at "
                    f"{_where(reference, k)} of the program (log row {start + k}) the log "
                    f"applied {uc[k, j]:.4f} V, the table has {shifted[k]:.4f} V there (best "
                    f"shift {tau * 1e3:+.1f} ms; allowed ±{MAX_TABLE_SHIFT_S * 1e3:g} ms and "
                    f"{tol:.3g} V): the run played another table")
            shifts[j] = tau
    return AlignedRun(start=start, meas_mm=meas, uc_V=uc, table_shift_s=shifts,
                      present=log.present.copy(), source=log.source)
