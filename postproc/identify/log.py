"""Logs of a machine run (identification, or a run to refine): reading, checking, writing.

The one home of the log format; ``postproc identify`` fits logs of its plan's program,
``postproc refine`` learns from logs of a compensated run (:func:`read_run_log`), and the
LinuxCNC-side logger and the virtual CNC write it (:func:`write_log`).

CSV log (header row, one row per control period, comma separated)::

    t_s, x_cmd_mm, x_meas_mm, x_u_V[, x_uc_V], y_cmd_mm, …, z_u_V[, z_uc_V]

``t_s``
    time in seconds, uniformly spaced by the machine's control period
    (``sample_period_s``: a log in milliseconds, or of every other period, is refused).
``<a>_cmd_mm``
    the commanded position R(k) of axis ``a`` (what the interpolator sent).
``<a>_meas_mm``
    the measured position P(k) (encoder or scale).
``<a>_u_V``
    the control signal u(k) the velocity loop sends to the amplifier, in V (eq. 5;
    with any compensation included, i.e. u_a of eq. 8, what the DAC is asked for).
``<a>_uc_V`` (run logs for ``postproc refine``; optional for identification)
    the compensation u_c(k) actually added to u(k) in that period, in V: the value the
    table player output, not the table's entry for that sample (it shows where the table
    really ran against the motion). Either every present axis has it or none.

An axis may be left out entirely (all its columns); an axis with only some of
cmd/meas/u is an error. Extra columns are ignored. Rows are in time order; the
log may start before and end after the program's motion (refine finds the program in
it by the commanded path).

halsampler log: the output of ``halsampler -t`` (or without ``-t``) capturing a HAL
sampler of the signals in the order above without ``t_s``: 9 values per line
(x_cmd x_meas x_u y_cmd … z_u: the HAL file ``postproc identify --plan`` writes) or 12
with u_c (x_cmd x_meas x_u x_uc y_cmd … z_uc: a run log), one more with ``-t`` (the
sample number first). The time is the sample number times the machine's period. An
``overrun`` line (lost samples) is an error, and so is a gap in the sample numbers.

A run log for refine (:func:`read_run_log`) must also carry ``<a>_uc_V`` and must not
hit the DAC limit: a sample with |u| at the limit (clipped drive) is refused, naming
file, line, column and value.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postproc.canon import MAX_REFERENCE_SAMPLES
from postproc.errors import InputError
from postproc.outputs import write_file
from postproc.config import AXIS_NAMES
from postproc.textfile import read_text

SIGNALS = ("cmd_mm", "meas_mm", "u_V")
#: The run-log column of the compensation actually applied (see the module docstring).
UC_SIGNAL = "uc_V"
COLUMNS = ("t_s",) + tuple(f"{a.lower()}_{s}" for a in AXIS_NAMES for s in SIGNALS)
#: A run log's columns (every axis present).
RUN_COLUMNS = ("t_s",) + tuple(f"{a.lower()}_{s}" for a in AXIS_NAMES
                               for s in SIGNALS + (UC_SIGNAL,))
#: |u| at or above this share of the DAC limit counts as clipped in a run log.
CLIP_SHARE = 0.999
# A log is one row per control period, of at most the longest reference (a row of the
# ten columns printed with 7 decimals is ~110 bytes).
MAX_BYTES = MAX_REFERENCE_SAMPLES * 256
# The spacing of t_s may differ from the machine's period by a logger's clock rounding.
PERIOD_TOLERANCE = 0.01


class LogFileError(InputError):
    """An identification log cannot be used; the message says what it lacks."""


@dataclass(frozen=True)
class IdentLog:
    """A logged identification run.

    Attributes (N = number of samples)
    ----------
    t_s : (N,) float64, uniformly spaced by ``sample_period_s``
    cmd_mm : (N, 3) float64, commanded position, NaN columns for absent axes
    meas_mm : (N, 3) float64, measured position
    u_V : (N, 3) float64, control signal
    present : (3,) bool, axes that have columns in the log
    sample_period_s : float
    source : str
    uc_V : (N, 3) float64 or None, compensation actually applied (run logs); None when
        the log has no ``<a>_uc_V`` columns
    """

    t_s: np.ndarray
    cmd_mm: np.ndarray
    meas_mm: np.ndarray
    u_V: np.ndarray
    present: np.ndarray
    sample_period_s: float
    source: str = ""
    uc_V: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.t_s)
        for name in ("cmd_mm", "meas_mm", "u_V") + (("uc_V",) if self.uc_V is not None else ()):
            if np.shape(getattr(self, name)) != (n, 3):
                raise ValueError(f"IdentLog.{name} has shape {np.shape(getattr(self, name))}, "
                                 f"expected ({n}, 3)")

    def __len__(self) -> int:
        return len(self.t_s)


def _bad_value(path: Path, data_lines: list[str], first_line: int, sep: str | None,
               names: list[str]) -> LogFileError:
    """Find the first unreadable value (slow path, only after a failed fast read)."""
    for i, text in enumerate(data_lines):
        fields = [f.strip() for f in (text.split(sep) if sep else text.split())]
        if not text.strip():
            continue
        if len(fields) != len(names):
            return LogFileError(f"{path}:{first_line + i}: {len(fields)} fields, expected "
                                f"{len(names)} ({' '.join(names)})")
        for name, f in zip(names, fields):
            try:
                v = float(f)
            except ValueError:
                return LogFileError(f"{path}:{first_line + i}: column {name}: not a number "
                                    f"(got {f!r})")
            if not np.isfinite(v):
                return LogFileError(f"{path}:{first_line + i}: column {name}: not finite "
                                    f"(got {f!r})")
    return LogFileError(f"{path}: cannot read the values")


def _parse(path: Path, lines: list[str], first_line: int, sep: str | None,
           names: list[str]) -> np.ndarray:
    try:
        data = np.loadtxt(lines, delimiter=sep, ndmin=2, dtype=float)
    except ValueError:
        raise _bad_value(path, lines, first_line, sep, names) from None
    if data.shape[1] != len(names) or not np.all(np.isfinite(data)):
        raise _bad_value(path, lines, first_line, sep, names)
    return data


def read_log(path: str | Path, sample_period_s: float) -> IdentLog:
    """Read an identification log (CSV, or halsampler output), see the module docstring.

    Parameters
    ----------
    path : str or Path
    sample_period_s : float
        The machine's control period: the time base of halsampler logs, and the spacing
        a CSV log's ``t_s`` must have (within PERIOD_TOLERANCE).

    Returns
    -------
    IdentLog

    Raises
    ------
    LogFileError
        Naming the file, line and column: unreadable, missing columns, non-numbers,
        gaps or non-uniform time, a time column not spaced by ``sample_period_s`` (e.g.
        in ms), fewer than two samples, a file too large or not UTF-8/UTF-16 text.
    """
    path = Path(path)

    def fail(message: str, line: int | None) -> LogFileError:
        where = f"{path}:{line}" if line is not None else str(path)
        return LogFileError(f"{where}: cannot read log: {message}")
    text = read_text(path, MAX_BYTES, fail)
    lines = text.splitlines()
    first = next((i for i, ln in enumerate(lines) if ln.strip()), None)
    if first is None:
        raise LogFileError(f"{path}: empty log; expected a CSV header {','.join(COLUMNS)} or "
                           f"halsampler output")
    head = lines[first]
    if re.match(r"^\s*[-+0-9.]", head):
        return _read_halsampler(path, lines, sample_period_s)
    header = [h.strip() for h in head.split(",")]
    body = [ln for ln in lines[first + 1:]]
    # blank lines keep their place in the file for line numbers but are not data
    while body and not body[-1].strip():
        body.pop()
    if any(not ln.strip() for ln in body):
        i = next(i for i, ln in enumerate(body) if not ln.strip())
        raise LogFileError(f"{path}:{first + 2 + i}: blank line inside the data")
    data = _parse(path, body, first + 2, ",", header) if body else np.empty((0, len(header)))
    if "t_s" not in header:
        raise LogFileError(f"{path}:{first + 1}: missing column t_s; the header must contain "
                           f"t_s and per axis <a>_cmd_mm,<a>_meas_mm,<a>_u_V "
                           f"(got {','.join(header)})")
    n = data.shape[0]
    cmd = np.full((n, 3), np.nan)
    meas = np.full((n, 3), np.nan)
    u = np.full((n, 3), np.nan)
    uc = np.full((n, 3), np.nan)
    present = np.zeros(3, dtype=bool)
    for j, a in enumerate(AXIS_NAMES):
        names = [f"{a.lower()}_{s}" for s in SIGNALS]
        have = [c in header for c in names]
        if not any(have):
            continue
        if not all(have):
            missing = [c for c, h in zip(names, have) if not h]
            raise LogFileError(f"{path}:{first + 1}: axis {a} has some columns but is missing "
                               f"{', '.join(missing)} (each axis needs {', '.join(names)})")
        present[j] = True
        for arr, c in zip((cmd, meas, u), names):
            arr[:, j] = data[:, header.index(c)]
    if not present.any():
        raise LogFileError(f"{path}:{first + 1}: no axis columns; expected e.g. "
                           f"x_cmd_mm,x_meas_mm,x_u_V (got {','.join(header)})")
    uc_names = [f"{a.lower()}_{UC_SIGNAL}" for a in AXIS_NAMES]
    have_uc = [present[j] and c in header for j, c in enumerate(uc_names)]
    if any(have_uc):
        if have_uc != list(present):
            missing = [c for j, c in enumerate(uc_names) if present[j] and not have_uc[j]]
            raise LogFileError(f"{path}:{first + 1}: some axes have a u_c column but "
                               f"{', '.join(missing)} is missing (give it for every axis "
                               f"or for none)")
        for j, c in enumerate(uc_names):
            if present[j]:
                uc[:, j] = data[:, header.index(c)]
    if n < 2:
        raise LogFileError(f"{path}: {n} sample(s); the log is too short")
    t = data[:, header.index("t_s")]
    dt = np.diff(t)
    period = float(np.median(dt))
    if not period > 0:
        raise LogFileError(f"{path}: column t_s does not increase")
    bad = np.flatnonzero(np.abs(dt - period) > 0.25 * period)
    if bad.size:
        i = int(bad[0]) + 1
        raise LogFileError(f"{path}:{first + 2 + i}: column t_s: {float(t[i]):.9g} s breaks "
                           f"the uniform spacing of {period:g} s (gap or lost samples)")
    ratio = period / sample_period_s
    if abs(ratio - 1.0) > PERIOD_TOLERANCE:
        if abs(ratio / 1000.0 - 1.0) <= PERIOD_TOLERANCE:
            why = ("t_s looks like milliseconds: the column must be in seconds (divide it "
                   "by 1000)")
        else:
            why = ("log one row every control period (a log of every n-th period, or of "
                   "another machine, cannot be fitted)")
        raise LogFileError(f"{path}:{first + 3}: column t_s is spaced by {period:.9g}, not by "
                           f"the machine's sample_period_s = {sample_period_s:g} s: {why}")
    t0 = t[0]
    return IdentLog(t_s=t0 + np.arange(n) * period, cmd_mm=cmd, meas_mm=meas, u_V=u,
                    present=present, sample_period_s=period, source=str(path),
                    uc_V=uc if any(have_uc) else None)


def _read_halsampler(path: Path, lines: list[str], sample_period_s: float) -> IdentLog:
    body = []
    for i, ln in enumerate(lines):
        if not ln.strip():
            continue
        if ln.strip() == "overrun":
            raise LogFileError(f"{path}:{i + 1}: halsampler overrun: samples were lost; capture "
                               f"again with a larger sampler depth or a faster disk")
        body.append((i + 1, ln))
    nf = len(body[0][1].split())
    if nf not in (9, 10, 12, 13):
        raise LogFileError(f"{path}:{body[0][0]}: {nf} values per line; a halsampler log has 9 "
                           f"({' '.join(COLUMNS[1:])}: the HAL file from 'postproc identify "
                           f"--plan'), or 12 with u_c ({' '.join(RUN_COLUMNS[1:])}), one more "
                           f"with -t")
    tagged = nf in (10, 13)
    per_axis = 4 if nf >= 12 else 3
    names = (["sample"] if tagged else []) + list((RUN_COLUMNS if per_axis == 4
                                                   else COLUMNS)[1:])
    data = _parse(path, [ln for _, ln in body], body[0][0], None, names)
    n = data.shape[0]
    if tagged:
        k = data[:, 0]
        gaps = np.flatnonzero(np.diff(k) != 1)
        if gaps.size:
            i = int(gaps[0]) + 1
            raise LogFileError(f"{path}:{body[i][0]}: sample number {k[i]:.0f} follows "
                               f"{k[i - 1]:.0f}: samples were lost")
        data = data[:, 1:]
    if n < 2:
        raise LogFileError(f"{path}: {n} sample(s); the log is too short")
    v = data.reshape(n, 3, per_axis)
    return IdentLog(t_s=np.arange(n) * sample_period_s,
                    cmd_mm=np.ascontiguousarray(v[:, :, 0]),
                    meas_mm=np.ascontiguousarray(v[:, :, 1]),
                    u_V=np.ascontiguousarray(v[:, :, 2]), present=np.ones(3, dtype=bool),
                    sample_period_s=sample_period_s, source=str(path),
                    uc_V=np.ascontiguousarray(v[:, :, 3]) if per_axis == 4 else None)


def write_log(path: str | Path, log: IdentLog) -> None:
    """Write a log as CSV (the columns of the present axes, with u_c if the log has it),
    atomically.

    Parameters
    ----------
    path : str or Path
    log : IdentLog
    """
    path = Path(path)
    cols = ["t_s"]
    arrays = [log.t_s[:, None]]
    fmt = ["%.6f"]
    for j, a in enumerate(AXIS_NAMES):
        if log.present[j]:
            cols += [f"{a.lower()}_{s}" for s in SIGNALS]
            arrays += [log.cmd_mm[:, j:j + 1], log.meas_mm[:, j:j + 1], log.u_V[:, j:j + 1]]
            fmt += ["%.7f", "%.7f", "%.6f"]
            if log.uc_V is not None:
                cols.append(f"{a.lower()}_{UC_SIGNAL}")
                arrays.append(log.uc_V[:, j:j + 1])
                fmt.append("%.6f")
    data = np.hstack(arrays)

    def write(tmp: Path) -> None:
        with open(tmp, "w") as f:
            np.savetxt(f, data, fmt=fmt, delimiter=",", header=",".join(cols), comments="")
    write_file(Path(path), write)


def read_run_log(path: str | Path, sample_period_s: float, dac_limit_V: float) -> IdentLog:
    """Read a log of a compensated run for ``postproc refine``: :func:`read_log`, and it
    must carry ``<a>_uc_V`` and no clipped drive signal.

    Parameters
    ----------
    path : str or Path
    sample_period_s : float
        The machine's control period.
    dac_limit_V : float
        The drive's output limit: |u| ≥ CLIP_SHARE · limit is a clipped sample.

    Returns
    -------
    IdentLog
        With ``uc_V`` (N, 3).

    Raises
    ------
    LogFileError
        Everything :func:`read_log` refuses; no u_c columns; a clipped sample (naming
        line, column and value).
    """
    log = read_log(path, sample_period_s)
    if log.uc_V is None:
        cols = ",".join(f"{a.lower()}_{UC_SIGNAL}" for j, a in enumerate(AXIS_NAMES)
                        if log.present[j])
        raise LogFileError(f"{path}: no u_c columns ({cols}): a run log for refine must say "
                           f"the compensation actually applied each period (is this an "
                           f"identification log?)")
    for j, a in enumerate(AXIS_NAMES):
        if not log.present[j]:
            continue
        hit = np.flatnonzero(np.abs(log.u_V[:, j]) >= CLIP_SHARE * dac_limit_V)
        if hit.size:
            k = int(hit[0])
            line = _data_line(Path(path), k)
            raise LogFileError(f"{path}:{line}: column {a.lower()}_u_V: {log.u_V[k, j]:g} V is "
                               f"at the DAC limit ±{dac_limit_V:g} V ({hit.size} samples): the "
                               f"drive was clipped, so the error it left is not one a table "
                               f"can learn from; lower the feed or acceleration")
    return log


def _data_line(path: Path, k: int) -> int:
    """The file line (1-based) of data row k of a log :func:`read_log` accepted."""
    lines = read_text(path, MAX_BYTES, lambda m, line: LogFileError(m)).splitlines()
    rows = [i for i, ln in enumerate(lines) if ln.strip()]
    if not re.match(r"^\s*[-+0-9.]", lines[rows[0]]):
        rows = rows[1:]                     # the CSV header
    return rows[k] + 1
