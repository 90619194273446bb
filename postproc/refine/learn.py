"""The learning update: new tables from logged runs (iterative learning control).

A production part repeats its tracking error from run to run, so the error a logged run
leaves, e_j = R − P_j (the commanded path minus the measured one, averaged over the logs
of the table: noise down), is what the next table must remove. The update is one
norm-optimal ILC step through the friction-free closed loop (eq. 9), whose response
H from u_c to P is what a sliding drive does to a change of its table to first order
(a Coulomb level does not depend on u_c; eq. 7 while sliding)::

    Δu = γ · W · argmin_x ‖Q(e_j) − H·W·x‖² + λ‖x‖²,    λ = LINEAR_REGULARISER · max|H(f)|²
    u_{j+1} = Π_Δū(u_j + Δu)

* Q is a zero-phase low-pass (Butterworth forwards and backwards: no lag added to what
  is learned) at the frequency where the axis' response to u_c has fallen to
  CUTOFF_SHARE of its peak: above it a table can hardly move the axis (the Δū bound
  adds to that), so what a log shows there is measurement noise and timing jitter.
* W is 1 where the axis' reference moves and REST_WEIGHT where it is still (a change
  there costs λ/REST_WEIGHT²): the update changes the table mostly while the axis moves. On a rest the friction-free loop is wrong and so
  is eq. (7)'s stick (a real drive creeps under u_c, or stays stuck and winds its
  integrator), and a small change of the u_c held through a rest moves the next
  break-away by milliseconds, which the linear step cannot see (benchmarks/refine.py:
  a 0.05 V change over a rest of pocket turned a +3 µm start into −21 µm); what the
  table does at rests and at the push before a start stays as the run had it.
* γ (``--gain``, DEFAULT_GAIN) is the share of the error removed per run; λ keeps the
  step finite where H vanishes (the integrator: H(0) = 0). The step is solved by
  conjugate gradients with H and Hᵀ as FFT convolutions with the loop's impulse
  response.
* Π_Δū follows u_j + Δu as closely as the Δū bound allows, ending at zero at that rate.

This replaced a model-correction design that ran NMPFP again with its target moved by
d = P_meas − P_model(u_j) (session 4): its predictor, eq. (7)'s rigid stick, is blind
where a real drive creeps, and on pocket it removed the pre-start pushes that worked
(README: refine). The target is the commanded path R, not eq. (14)'s ideal motion P*:
a run's error is R − P, and the friction-free lag R − P* alone can exceed what a 90 %
reduction leaves.

**Guard rail.** Per axis, the next run's error predicted by the same linear model,
Q(e_j) − H·(u_{j+1} − u_j), must be below the run's own, Q(e_j); otherwise the axis
keeps the table it ran with, and the result says so. The prediction trusts the
linear model; a knife edge at a break-away (a rigid stick, backlash) is not in it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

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
#: γ, the learning gain: the share of the logged error the next table is to remove.
DEFAULT_GAIN = 1.0
#: λ of the learning step relative to max|H(f)|².
LINEAR_REGULARISER = 0.01
#: Samples of the friction-free impulse response (the slowest closed-loop mode is the
#: integrator's, T_v of the machine file: ~0.1 s).
IMPULSE_SAMPLES = 4000
#: W on samples where the axis' reference is still (module docstring).
REST_WEIGHT = 0.3
#: Conjugate-gradient iterations of the learning step (at most) and their relative tolerance.
CG_ITERATIONS = 200
CG_RTOL = 1e-6
#: An axis whose reference moves less than this (mm) is not moving: nothing to learn.
MOVING_MM = 1e-6


@dataclass(frozen=True)
class Refinement:
    """New tables learned from logged runs.

    Attributes (N = reference samples)
    ----------
    compensation : Compensation
        The new table ``u_c_V`` (N, 3) (the old one on kept axes); its ``error_*`` are
        the nominal model's predictions of no table and of the new one, as in the main job.
    measured_um : (N, 3) ndarray
        R − P measured in the log(s), the mean over the logs, µm.
    predicted_um : (N, 3) ndarray
        Q(R − P) − H·(u_new − u_old): the next run's error as the learning predicts it, µm.
    learned_um : (N, 3) ndarray
        Q(R − P): the logged error as the learning sees it (filtered), µm.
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


def learning_weight(R_mm: np.ndarray) -> np.ndarray:
    """W of the module docstring: 1 where the reference moves into or out of sample k, else
    REST_WEIGHT, (N,)."""
    step = np.diff(R_mm) != 0.0
    out = np.zeros(R_mm.shape[0], dtype=bool)
    out[1:] |= step
    out[:-1] |= step
    return np.where(out, 1.0, REST_WEIGHT)


def learning_step(model: AxisModel, error_mm: np.ndarray, gain: float, Ts_s: float,
                  cutoff_Hz: float, where: np.ndarray | None = None) -> np.ndarray:
    """The norm-optimal Δu_c (V) that the friction-free loop says removes ``gain`` × the
    low-passed error, changing u_c only at ``where`` (module docstring), (N,) -> (N,).

    Parameters
    ----------
    model : AxisModel
    error_mm : (N,) ndarray
        R − P of the logged run, mm.
    gain : float
        γ.
    Ts_s, cutoff_Hz : float
        The sample period and Q's cut-off.
    where : (N,) ndarray, optional
        W, in [0, 1]: how freely u_c may change at each sample (0: not at all); 1 by default.

    Returns
    -------
    (N,) ndarray, V
    """
    from scipy.signal import fftconvolve
    from scipy.sparse.linalg import LinearOperator, cg

    n = error_mm.shape[0]
    h = impulse_response_mm_per_V(model)
    w = np.ones(n) if where is None else np.asarray(where, dtype=float)
    lam = LINEAR_REGULARISER * float(np.max(np.abs(np.fft.rfft(h)))) ** 2
    e = zero_phase_lowpass(error_mm, cutoff_Hz, Ts_s)

    def H(x):
        return fftconvolve(x, h)[:n]

    def Ht(y):
        return fftconvolve(y[::-1], h)[:n][::-1]

    normal = LinearOperator((n, n), matvec=lambda x: w * Ht(H(w * x)) + lam * x,
                            dtype=float)
    x, _ = cg(normal, w * Ht(e), rtol=CG_RTOL, atol=0.0, maxiter=CG_ITERATIONS)
    return gain * w * x


def linear_response_mm(model: AxisModel, du_V: np.ndarray) -> np.ndarray:
    """H·Δu: the friction-free loop's position change for a change of u_c, (N,) mm."""
    return simulate_axis(model, np.zeros(du_V.shape[0]), du_V, friction=False).position_mm


def refine(reference: Reference, machine: Machine, runs: Sequence[AlignedRun],
           table_uc_V: np.ndarray | None = None, *, gain: float = DEFAULT_GAIN,
           cutoff_Hz: Sequence[float] | None = None) -> Refinement:
    """New tables from aligned runs of one table.

    Parameters
    ----------
    reference : Reference
        R(k), (N, 3) mm: what the table was computed on (the program's reference).
    machine : Machine
        The nominal model and ``nmpfp.du_max_V``, the Δū bound of the new table.
    runs : sequence of AlignedRun
        One or more logs of the table, aligned (:func:`postproc.refine.align.align_run`).
    table_uc_V : (N, 3) ndarray, optional
        The table the runs played, which the step changes; None: the first run's logged u_c.
    gain : float
        γ in (0, 1].
    cutoff_Hz : sequence of 3 floats, optional
        The learning filter's cut-off per axis; default :func:`learning_cutoff_Hz`.

    Returns
    -------
    Refinement
    """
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
    du_max = machine.nmpfp.du_max_V
    meas = R.copy()
    learned = np.zeros((n, 3))
    predicted = np.zeros((n, 3))
    u_new = old.copy()
    kept = np.zeros(3, dtype=bool)
    for j, m in enumerate(models):
        if not moving[j]:
            continue
        for r in runs:
            if not r.present[j]:
                raise InputError(f"{r.source}: axis {AXIS_NAMES[j]} moves in the program but "
                                 f"the log has no columns for it")
        meas[:, j] = np.mean([r.meas_mm[:, j] for r in runs], axis=0)
        e = R[:, j] - meas[:, j]
        learned[:, j] = zero_phase_lowpass(e, cut[j], Ts) * 1e3
        du = learning_step(m, e, gain, Ts, cut[j], learning_weight(R[:, j]))
        u = rate_limited(old[:, j] + du, du_max)
        predicted[:, j] = learned[:, j] - linear_response_mm(m, u - old[:, j]) * 1e3
        if np.abs(predicted[:, j]).max() >= np.abs(learned[:, j]).max():
            kept[j] = True
            predicted[:, j] = learned[:, j]
        else:
            u_new[:, j] = u
    comp = nominal_compensation(reference, machine, u_new, kept)
    shifts = np.array([r.table_shift_s for r in runs])
    return Refinement(compensation=comp, measured_um=(R - meas) * 1e3, predicted_um=predicted,
                      learned_um=learned, kept=kept, moving=moving, cutoff_Hz=cut,
                      gain=float(gain), table_shift_s=shifts)


def nominal_compensation(reference: Reference, machine: Machine, u_c_V: np.ndarray,
                         kept: np.ndarray) -> Compensation:
    """The new table as a :class:`Compensation`, its errors the nominal model's (whole run).

    ``stats`` (the report's ``solver``): the method, Δū, the kept axes and per axis the
    nominal model's max error without and with the table and the table's largest step.
    """
    R = np.asarray(reference.position_mm, dtype=float)
    err_none = np.empty_like(R)
    err_comp = np.empty_like(R)
    axes = {}
    for j, m in enumerate(machine_models(machine)):
        err_none[:, j] = (R[:, j] - simulate_axis(m, R[:, j]).position_mm) * 1e3
        err_comp[:, j] = (R[:, j] - simulate_axis(m, R[:, j], u_c_V[:, j]).position_mm) * 1e3
        du = np.abs(np.diff(u_c_V[:, j]))
        axes[m.name] = {"error_none_max_um": float(np.abs(err_none[:, j]).max()),
                        "error_comp_max_um": float(np.abs(err_comp[:, j]).max()),
                        "max_abs_du_V": float(du.max()) if du.size else 0.0}
    stats = {"method": "refine", "du_max_V": machine.nmpfp.du_max_V,
             "kept_axes": [AXIS_NAMES[j] for j in np.flatnonzero(kept)], "axes": axes}
    return Compensation(reference=reference, u_c_V=np.asarray(u_c_V, dtype=float),
                        error_none_um=err_none, error_comp_um=err_comp, stats=stats)
