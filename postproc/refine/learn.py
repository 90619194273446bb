"""The learning update: new tables from logged runs, through NMPFP itself.

Model-correction iterative learning control. With the table u_j that run j applied
(its logged u_c, aligned to the motion) the nominal model predicts P_m(u_j); the run
measured P_j. Their difference

    d_j(k) = P_j(k) − P_m(u_j)(k)                                   mm

is what the model does not capture (pre-sliding, rest states, backlash, wrong levels),
and a production part repeats it from run to run. It is averaged over the logs (noise
down), low-pass filtered forwards and backwards (zero phase: no lag added to what is
learned) and the next table is NMPFP again, same windows, same Δū bound, same SCP
through the tangent-linear model (so the update is a norm-optimal ILC step whose
regulariser is the SCP's proximal weight), with the cost's target moved
(:func:`postproc.nmpfp.compensate.compensate`, ``target_offset_mm``)::

    o = (1 − γ)·(P* − P_m(u_j)) + γ·d̄        min ‖1e3·(P_m(u) − P* + o)‖²

With γ = 1 the model plus the learned error is steered onto the ideal motion P*. With a
learning gain γ < 1 the target is the model's own last prediction moved by γ of the
measured shortfall, P_m(u) = P_m(u_j) + γ·(P* − P_j): the update is damped, but its fixed
point is still P_j = P* (a gain on d̄ alone, o = γ·d̄, would converge to a biased table).

**Filter cut-off.** Where the axis' response to u_c, |P(f)/u_c(f)| of the closed loop
(eq. 6), has fallen to CUTOFF_SHARE of its peak above the peak: beyond it a table can
hardly move the axis (the Δū bound adds to that), so what a log shows there is
measurement noise and timing jitter, which a learning loop would otherwise feed back
into the next table. One cut-off per axis, from the machine file.

**Guard rail.** Per axis, the predicted next-run error R − (P_m(u_new) + d̄) must be below
the run's own, R − (P_m(u_j) + d̄) (the same filtered d̄ on both sides); otherwise the
axis keeps the table it ran with, and the result says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from postproc.canon import Compensation, Reference
from postproc.config import AXIS_NAMES, Machine
from postproc.drive.model import AxisModel, machine_models, simulate_axis
from postproc.errors import InputError
from postproc.refine.align import AlignedRun

#: The learning filter passes the band where the axis' response to u_c is above this share
#: of its peak (see the module docstring).
CUTOFF_SHARE = 0.1
#: Order of the Butterworth low-pass (run forwards and backwards: twice this in effect).
FILTER_ORDER = 2
#: γ, the learning gain.
DEFAULT_GAIN = 1.0
#: An axis whose reference moves less than this (mm) is not moving: nothing to learn.
MOVING_MM = 1e-6


@dataclass(frozen=True)
class Refinement:
    """New tables learned from logged runs.

    Attributes (N = reference samples)
    ----------
    compensation : Compensation
        The new table ``u_c_V`` (N, 3) (the old one on kept axes); its ``error_*`` are
        the nominal model's predictions, as in the main job.
    measured_um : (N, 3) ndarray
        R − P measured in the log(s), the mean over the logs, µm.
    predicted_um : (N, 3) ndarray
        R − (P_m(u_new) + d̄), the error predicted for the next run, µm.
    learned_um : (N, 3) ndarray
        R − (P_m(u_j) + d̄): the logged run as the learning sees it (filtered), µm.
    discrepancy_mm : (N, 3) ndarray
        d̄ after the filter.
    kept : (3,) bool
        Axes that keep the table they ran with (the guard rail).
    moving : (3,) bool
    cutoff_Hz : (3,) ndarray
    gain : float
    table_shift_s : (n_logs, 3) ndarray
        Where each run's table ran against the motion (NaN unchecked).
    """

    compensation: Compensation
    measured_um: np.ndarray
    predicted_um: np.ndarray
    learned_um: np.ndarray
    discrepancy_mm: np.ndarray
    kept: np.ndarray
    moving: np.ndarray
    cutoff_Hz: np.ndarray
    gain: float
    table_shift_s: np.ndarray


def learning_cutoff_Hz(model: AxisModel) -> float:
    """The learning filter's cut-off for one axis (module docstring), Hz.

    |H(f)| = |[1 0 0 0](e^{j2πfT}I − A)⁻¹ D| of the closed loop (eq. 6) on a log grid up
    to Nyquist; the first frequency above its peak where it is below CUTOFF_SHARE × peak
    (at most 0.8 × Nyquist).
    """
    nyq = 0.5 / model.Ts_s
    f = np.geomspace(0.05, 0.8 * nyq, 1500)
    z = np.exp(2j * np.pi * f * model.Ts_s)
    mag = np.array([abs(np.linalg.solve(zz * np.eye(4) - model.A, model.D)[0]) for zz in z])
    i = int(np.argmax(mag))
    below = np.flatnonzero(mag[i:] < CUTOFF_SHARE * mag[i])
    return float(f[i + below[0]]) if below.size else float(f[-1])


def zero_phase_lowpass(x: np.ndarray, cutoff_Hz: float, Ts_s: float) -> np.ndarray:
    """Butterworth low-pass run forwards and backwards (no phase lag), (N,) -> (N,).

    The signal is padded with its end values (the log's motion starts and ends at rest),
    so the filter does not pull the ends towards zero.
    """
    from scipy.signal import butter, sosfiltfilt

    sos = butter(FILTER_ORDER, cutoff_Hz, fs=1.0 / Ts_s, output="sos")
    n = x.shape[0]
    pad = min(n - 1, int(3 / (cutoff_Hz * Ts_s)) + 1)
    return sosfiltfilt(sos, x, padtype="constant" if pad > 0 else None, padlen=pad)


def refine(reference: Reference, machine: Machine, runs: Sequence[AlignedRun],
           table_uc_V: np.ndarray | None = None, *, gain: float = DEFAULT_GAIN,
           cutoff_Hz: Sequence[float] | None = None, solver: str = "clarabel",
           executor=None, jobs: int = 1,
           progress: Callable[[int, int], None] | None = None) -> Refinement:
    """New tables from aligned runs of one table.

    Parameters
    ----------
    reference : Reference
        R(k), (N, 3) mm: what the table was computed on (the program's reference).
    machine : Machine
        The nominal model and NMPFP settings (the same as the table's).
    runs : sequence of AlignedRun
        One or more logs of the table, aligned (:func:`postproc.refine.align.align_run`).
    table_uc_V : (N, 3) ndarray, optional
        The table the runs played, kept on guarded axes; None: the first run's logged u_c.
    gain : float
        γ in (0, 1].
    cutoff_Hz : sequence of 3 floats, optional
        The learning filter's cut-off per axis; default :func:`learning_cutoff_Hz`.
    solver, executor, jobs, progress
        As :func:`postproc.nmpfp.compensate.compensate`.

    Returns
    -------
    Refinement
    """
    from postproc.nmpfp.compensate import compensate

    if not 0.0 < gain <= 1.0:
        raise InputError(f"--gain: the learning gain must be in (0, 1], got {gain:g}")
    if not runs:
        raise InputError("refine needs at least one log")
    R = np.asarray(reference.position_mm, dtype=float)
    n = R.shape[0]
    Ts = reference.sample_period_s
    models = machine_models(machine)
    old = np.asarray(table_uc_V if table_uc_V is not None else runs[0].uc_V, dtype=float).copy()
    moving = np.ptp(R, axis=0) > MOVING_MM
    cut = np.array([learning_cutoff_Hz(m) for m in models] if cutoff_Hz is None
                   else cutoff_Hz, dtype=float)
    d = np.zeros((n, 3))
    model_old = np.zeros((n, 3))           # mean over runs of P_m(u_j)
    meas = np.zeros((n, 3))
    ideal = np.zeros((n, 3))
    for j, m in enumerate(models):
        ideal[:, j] = simulate_axis(m, R[:, j], friction=False).position_mm     # P*, eq. (9)
        if not moving[j]:
            meas[:, j] = R[:, j]
            model_old[:, j] = R[:, j]
            continue
        for r in runs:
            if not r.present[j]:
                raise InputError(f"{r.source}: axis {AXIS_NAMES[j]} moves in the program but "
                                 f"the log has no columns for it")
            pm = simulate_axis(m, R[:, j], r.uc_V[:, j]).position_mm
            model_old[:, j] += pm / len(runs)
            meas[:, j] += r.meas_mm[:, j] / len(runs)
            d[:, j] += (r.meas_mm[:, j] - pm) / len(runs)
        d[:, j] = zero_phase_lowpass(d[:, j], cut[j], Ts)
    # eq. (14)'s target P* becomes R: the run's error is R − P, friction-free lag included
    offset = ideal - gain * R - (1.0 - gain) * model_old + gain * d
    offset[:, ~moving] = 0.0
    comp = compensate(reference, machine, executor=executor, jobs=jobs, solver=solver,
                      progress=progress, target_offset_mm=offset)
    u_new = comp.u_c_V.copy()
    predicted = np.zeros((n, 3))
    learned = (R - (model_old + d)) * 1e3
    kept = np.zeros(3, dtype=bool)
    for j, m in enumerate(models):
        if not moving[j]:
            continue
        predicted[:, j] = (R[:, j] - (simulate_axis(m, R[:, j], u_new[:, j]).position_mm
                                      + d[:, j])) * 1e3
        if np.abs(predicted[:, j]).max() >= np.abs(learned[:, j]).max():
            kept[j] = True
            u_new[:, j] = old[:, j]
            predicted[:, j] = (R[:, j] - (simulate_axis(m, R[:, j], old[:, j]).position_mm
                                          + d[:, j])) * 1e3
    if kept.any():
        err = np.empty((n, 3))
        for j, m in enumerate(models):
            err[:, j] = (R[:, j] - simulate_axis(m, R[:, j], u_new[:, j]).position_mm) * 1e3
        stats = dict(comp.stats, kept_axes=[AXIS_NAMES[j] for j in np.flatnonzero(kept)])
        comp = Compensation(reference=reference, u_c_V=u_new, error_none_um=comp.error_none_um,
                            error_comp_um=err, stats=stats)
    shifts = np.array([r.table_shift_s for r in runs])
    return Refinement(compensation=comp, measured_um=(R - meas) * 1e3, predicted_um=predicted,
                      learned_um=learned, discrepancy_mm=d, kept=kept, moving=moving,
                      cutoff_Hz=cut, gain=float(gain), table_shift_s=shifts)
