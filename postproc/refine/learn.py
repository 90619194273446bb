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

    o = P* − γ·R − (1 − γ)·P_m(u_j) + γ·d̄        min ‖1e3·(P_m(u) − P* + o)‖²

i.e. the model is steered to P_m(u) = P_m(u_j) + γ·(R − P_j): the model's own last
prediction moved by γ of the measured shortfall. Its fixed point is P_j = R for any
γ in (0, 1] (a gain on d̄ alone, o = P* − R + γ·d̄, would converge to a biased table).
The target is the commanded path R, not eq. (14)'s ideal motion P*: a run's error is
R − P, and the friction-free lag R − P* alone can exceed what a 90 % reduction leaves.

**Where the model is blind.** While eq. (7) sticks, u_c moves nothing in the model
(its sensitivity is zero), but a real drive creeps under it (pre-sliding: a u_c ramped
down on a still axis moves the table by micrometres). So the error still predicted after
the NMPFP step, e = R − (P_m(u) + d̄), is corrected by one norm-optimal step through the
friction-free closed loop (eq. 9), whose response H(f) from u_c to P is what a sliding
or pre-sliding drive does to first order:

    Δu = γ · IFFT[ H* E / (|H|² + LINEAR_REGULARISER · max|H|²) ]     (whole run, zero phase)

then projected onto the Δū bound (and back to zero at the end, at the Δū rate). The
regulariser keeps the step finite where H vanishes (the integrator: H(0) = 0). Without
this step the NMPFP update alone leaves the creep at the rests where it was
(benchmarks/refine.py and the README give the figures).

**Filter cut-off.** Where the axis' response to u_c, |P(f)/u_c(f)| of the closed loop
(eq. 6), has fallen to CUTOFF_SHARE of its peak above the peak: beyond it a table can
hardly move the axis (the Δū bound adds to that), so what a log shows there is
measurement noise and timing jitter, which a learning loop would otherwise feed back
into the next table. One cut-off per axis, from the machine file.

**Guard rail.** Per axis, the predicted next-run error (R − (P_m(u_new) + d̄), less the
linear step's H·Δu) must be below the run's own, R − (P_m(u_j) + d̄) (the same filtered
d̄ on both sides); otherwise the axis keeps the table it ran with, and the result says
so. The linear step is kept only where it lowers the max of its own prediction.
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
#: γ, the learning gain: 1 overshoots where the model is furthest from the drive (the
#: rests), so half of the measured shortfall is learned per run (README: refine).
DEFAULT_GAIN = 0.5
#: λ of the linear step relative to max|H|².
LINEAR_REGULARISER = 0.01
#: Samples of the friction-free impulse response (the slowest closed-loop mode is the
#: integrator's, T_v of the machine file: ~0.1 s).
IMPULSE_SAMPLES = 4000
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


def impulse_response_mm_per_V(model: AxisModel, n: int = IMPULSE_SAMPLES) -> np.ndarray:
    """P(k) of the friction-free closed loop (eq. 9) after u_c = 1 V at k = 0 only, (n,) mm/V."""
    imp = np.zeros(n)
    imp[0] = 1.0
    return simulate_axis(model, np.zeros(n), imp, friction=False).position_mm


def rate_limited(u_V: np.ndarray, du_max_V: float) -> np.ndarray:
    """``u_V`` followed from 0 as closely as |Δu| ≤ Δū allows, ending at 0 at that rate, (N,)."""
    from postproc.nmpfp.compensate import ramp_to_zero
    from postproc.nmpfp.scp import tracking_increments

    z = tracking_increments(0.0, u_V, du_max_V)
    out = np.cumsum(z) * du_max_V
    if ramp_to_zero(out, du_max_V) < 0:
        out[:] = 0.0                        # never: the table starts at 0 within the rate
    return out


def linear_step(model: AxisModel, error_mm: np.ndarray, gain: float, Ts_s: float,
                cutoff_Hz: float) -> np.ndarray:
    """The norm-optimal Δu_c (V) that the friction-free loop says removes ``gain`` × the
    (low-passed) error R − P, (N,) -> (N,) (module docstring)."""
    n = error_mm.shape[0]
    h = impulse_response_mm_per_V(model)
    nfft = 1 << int(np.ceil(np.log2(n + h.shape[0])))
    H = np.fft.rfft(h, nfft)
    lam = LINEAR_REGULARISER * float(np.max(np.abs(H))) ** 2
    e = zero_phase_lowpass(error_mm, cutoff_Hz, Ts_s)
    return gain * np.fft.irfft(np.conj(H) * np.fft.rfft(e, nfft) / (np.abs(H) ** 2 + lam),
                               nfft)[:n]


def linear_response_mm(model: AxisModel, du_V: np.ndarray) -> np.ndarray:
    """H·Δu: the friction-free loop's position change for a change of u_c, (N,) mm."""
    return simulate_axis(model, np.zeros(du_V.shape[0]), du_V, friction=False).position_mm


def refine(reference: Reference, machine: Machine, runs: Sequence[AlignedRun],
           table_uc_V: np.ndarray | None = None, *, gain: float = DEFAULT_GAIN,
           cutoff_Hz: Sequence[float] | None = None, solver: str | None = None,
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
    solver : str, optional
        The SCP back end; None: the main job's (:data:`postproc.nmpfp.qp.DEFAULT_SOLVER`).
    executor, jobs, progress
        As :func:`postproc.nmpfp.compensate.compensate`.

    Returns
    -------
    Refinement
    """
    from postproc.nmpfp.compensate import compensate
    from postproc.nmpfp.qp import DEFAULT_SOLVER

    solver = DEFAULT_SOLVER if solver is None else solver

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
    du_max = machine.nmpfp.du_max_V
    for j, m in enumerate(models):
        if not moving[j]:
            continue
        rest = R[:, j] - (simulate_axis(m, R[:, j], u_new[:, j]).position_mm + d[:, j])
        u_lin = rate_limited(u_new[:, j] + linear_step(m, rest, gain, Ts, cut[j]), du_max)
        rest_lin = rest - linear_response_mm(m, u_lin - u_new[:, j])
        if np.abs(rest_lin).max() < np.abs(rest).max():
            u_new[:, j], rest = u_lin, rest_lin
        predicted[:, j] = rest * 1e3
        if np.abs(predicted[:, j]).max() >= np.abs(learned[:, j]).max():
            kept[j] = True
            u_new[:, j] = old[:, j]
            predicted[:, j] = (R[:, j] - (simulate_axis(m, R[:, j], old[:, j]).position_mm
                                          + d[:, j])) * 1e3
    if kept.any() or not np.array_equal(u_new, comp.u_c_V):
        err = np.empty((n, 3))
        for j, m in enumerate(models):
            err[:, j] = (R[:, j] - simulate_axis(m, R[:, j], u_new[:, j]).position_mm) * 1e3
        stats = dict(comp.stats, kept_axes=[AXIS_NAMES[j] for j in np.flatnonzero(kept)])
        for j, a in enumerate(AXIS_NAMES):
            if a in stats.get("axes", {}):
                stats["axes"][a] = dict(stats["axes"][a],
                                        error_comp_max_um=float(np.abs(err[:, j]).max()))
        comp = Compensation(reference=reference, u_c_V=u_new, error_none_um=comp.error_none_um,
                            error_comp_um=err, stats=stats)
    shifts = np.array([r.table_shift_s for r in runs])
    return Refinement(compensation=comp, measured_um=(R - meas) * 1e3, predicted_um=predicted,
                      learned_um=learned, discrepancy_mm=d, kept=kept, moving=moving,
                      cutoff_Hz=cut, gain=float(gain), table_shift_s=shifts)
