"""The learning update: new tables from logged runs (iterative learning control).

A production part repeats its tracking error from run to run, so the error a logged run
leaves, e_j = R − P_j (the commanded path minus the measured one, averaged over the logs
of the table: noise down), is what the next table must remove. Two updates, per axis:

**Axes with long rests** (more than one NMPFP chunk,
:func:`postproc.nmpfp.compensate.split_at_rests`):
one norm-optimal ILC step on the table through the friction-free closed loop (eq. 9),
whose response H from u_c to P is what a sliding drive does to a change of its table to
first order (a Coulomb level does not depend on u_c; eq. 7 while sliding)::

    Δu = γ · W · argmin_x ‖Q(e_j) − H·W·x‖² + λ‖x‖²,   λ = LINEAR_REGULARISER·max|H(f)|²
    u_{j+1} = Π_Δū(u_j + Δu),    predicted: Q(e_j) − H·(u_{j+1} − u_j)

* Q is a zero-phase low-pass (Butterworth forwards and backwards: no lag added to what
  is learned) at the frequency where the axis' response to u_c has fallen to
  CUTOFF_SHARE of its peak: above it a table can hardly move the axis (the Δū bound
  adds to that), so what a log shows there is measurement noise and timing jitter.
* W is 1 where the axis' reference moves and REST_WEIGHT where it is still (a change
  there costs λ/REST_WEIGHT²). On a rest the friction-free loop is wrong and so is eq.
  (7)'s stick (a real drive creeps under u_c, or stays stuck and winds its integrator),
  and a small change of the u_c held through a rest moves the next break-away by
  milliseconds, which the linear step cannot see.
* γ (``--gain``, DEFAULT_GAIN) is the share of the error removed per run; λ keeps the
  step finite where H vanishes (the integrator: H(0) = 0). The step is solved by
  conjugate gradients, H and Hᵀ as FFT convolutions with the loop's impulse response.
* Π_Δū follows u_j + Δu as closely as the Δū bound allows, ending at zero at that rate.

Model-correction through NMPFP, the session-4 design, is wrong there: its predictor, eq.
(7)'s rigid stick, winds the integrator up over a rest where a real drive creeps, and on
pocket it removed the pre-start pushes that worked (README: refine).

**Axes without long rests**: the model's state along the run is right (a drive starts
from rest), and the stick-slip at reversals, which the linear step cannot see (a stuck
axis does not answer a small change of u_c), is in the model. With u_j the u_c the run
applied, P_m(u_j) the nominal model's prediction and d = Q(P_j − P_m(u_j)) what the model
does not capture, NMPFP runs again (same windows, Δū bound and SCP) with its cost's target
moved (:func:`postproc.nmpfp.compensate.compensate`, ``target_offset_mm``)::

    o = P* − γ·R − (1 − γ)·P_m(u_j) + γ·d        min ‖1e3·(P_m(u) − P* + o)‖²

i.e. the model is steered to P_m(u) = P_m(u_j) + γ·(R − P_j), whose fixed point is
P_j = R for any γ in (0, 1] (MODEL_GAIN by default: γ = 1 overshoots). What is still
predicted, R − (P_m(u) + d), then gets one linear step as above (W = 1), kept where it
lowers its own predicted max.

Both aim at the commanded path R, not eq. (14)'s ideal motion P*: a run's error is R − P,
and the friction-free lag R − P* alone can exceed what a 90 % reduction leaves.

**The measured guard** (:mod:`postproc.refine.history`). The predictions trust their
models, and a knife edge at a break-away (a rigid stick, backlash, a run's timing jitter)
is in neither; the measured error is the only truth. So per axis and per stretch of
motion (:func:`guard_stretches`: a stop, its rest and the next start), the log's measured
max |R − P| is compared with that of the best run measured before (the anchor): a stretch
that is worse by more than WORSE_TOLERANCE_UM goes back half way to the anchor's table
and learns nothing from the worse log (a backtracking line search across runs; after
MIN_FRACTION, the anchor is held); the others become the anchor and learn from the log,
with the gain of the step that got there (a half step accepted: the next step is not
larger than a full one). The first refine of a table has nothing to compare with.

**Prediction guard.** Per axis, the predicted next-run error must also be below the
logged one as the learning sees it, Q(e_j); otherwise the learned stretches keep the
table they ran with, and the result says so.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np

from postproc.canon import Compensation, Reference
from postproc.config import AXIS_NAMES, Machine
from postproc.drive.model import AxisModel, machine_models, simulate_axis_position
from postproc.errors import InputError
from postproc.refine.align import AlignedRun
from postproc.refine.history import MIN_FRACTION, History

#: The learning filter passes the band where the axis' response to u_c is above this share
#: of its peak (see the module docstring).
CUTOFF_SHARE = 0.1
#: Order of the Butterworth low-pass (run forwards and backwards: twice this in effect).
FILTER_ORDER = 2
#: γ, the learning gain: the share of the logged error the next table is to remove, on
#: axes with long rests (the linear step alone) and on the others (NMPFP, then the linear
#: step): there γ = 1 overshoots (README: refine).
DEFAULT_GAIN = 1.0
MODEL_GAIN = 0.5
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
#: A stretch is "worse" than its anchor when its measured max exceeds the anchor's by more
#: than this, µm (the measurement's own noise: the strict plants' 0.1 µm rms and 0.1 µm
#: scale; not the timing jitter, which the guard is to catch).
WORSE_TOLERANCE_UM = 0.3


@dataclass(frozen=True)
class Stretch:
    """The measured guard's verdict on one stretch of one axis.

    ``status``: ``"first"`` (nothing measured before), ``"better"`` (not worse than the
    anchor: learned from), ``"worse"`` (back half way to the anchor), ``"held"`` (the
    anchor's table, no step beat it). Times in s, errors in µm (measured max |R − P|).
    """

    axis: str
    start_s: float
    end_s: float
    status: str
    measured_um: float
    anchor_um: float
    fraction: float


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
        The next run's error as the learning predicts it (module docstring), µm.
    learned_um : (N, 3) ndarray
        Q(R − P): the logged error as the learning sees it (filtered), µm.
    kept : (3,) bool
        Axes that keep the table they ran with (the guard rail).
    moving : (3,) bool
    through_model : (3,) bool
        Axes learned through NMPFP (no long rest), the others by the linear step alone.
    cutoff_Hz : (3,) ndarray
    gain : (3,) ndarray
        γ per axis.
    table_shift_s : (n_logs, 3) ndarray
        Where each run's table ran against the motion (NaN unchecked).
    stretches : tuple of Stretch
        The measured guard's verdicts, per moving axis and stretch.
    history : History
        What the next refine of the new tables compares with.
    """

    compensation: Compensation
    measured_um: np.ndarray
    predicted_um: np.ndarray
    learned_um: np.ndarray
    kept: np.ndarray
    moving: np.ndarray
    through_model: np.ndarray
    cutoff_Hz: np.ndarray
    gain: np.ndarray
    table_shift_s: np.ndarray
    stretches: tuple
    history: History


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
    return simulate_axis_position(model, np.zeros(n), imp, friction=False)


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
    return simulate_axis_position(model, np.zeros(du_V.shape[0]), du_V, friction=False)


def refine(reference: Reference, machine: Machine, runs: Sequence[AlignedRun],
           table_uc_V: np.ndarray | None = None, *, gain: float | None = None,
           history: History | None = None,
           cutoff_Hz: Sequence[float] | None = None, solver: str | None = None,
           executor=None, jobs: int = 1,
           progress: Callable[[int, int], None] | None = None) -> Refinement:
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
    gain : float, optional
        γ in (0, 1]; default MODEL_GAIN on axes without long rests, DEFAULT_GAIN on the others.
    history : History, optional
        What the refine that wrote the table left (:mod:`postproc.refine.history`): the
        measured guard compares the logs with its anchors. None: the first refine of the
        table (nothing to compare with). Its ``table_u_c_V`` must be the table played.
    cutoff_Hz : sequence of 3 floats, optional
        The learning filter's cut-off per axis; default :func:`learning_cutoff_Hz`.
    solver : str, optional
        NMPFP's back end for axes without long rests; None: the main job's
        (:data:`postproc.nmpfp.qp.DEFAULT_SOLVER`).
    executor, jobs, progress
        As :func:`postproc.nmpfp.compensate.compensate` (axes without long rests only).

    Returns
    -------
    Refinement

    Raises
    ------
    InputError
        A gain outside (0, 1], no runs, a moving axis missing from a log, or a history of
        another reference or table.
    """
    if gain is not None and not 0.0 < gain <= 1.0:
        raise InputError(f"--gain: the learning gain must be in (0, 1], got {gain:g}")
    if not runs:
        raise InputError("refine needs at least one log")
    R = np.asarray(reference.position_mm, dtype=float)
    n = R.shape[0]
    Ts = reference.sample_period_s
    models = machine_models(machine)
    old = np.asarray(table_uc_V if table_uc_V is not None else runs[0].uc_V, dtype=float).copy()
    check_history(history, R, old)
    moving = np.ptp(R, axis=0) > MOVING_MM
    cut = np.array([learning_cutoff_Hz(m) for m in models] if cutoff_Hz is None
                   else cutoff_Hz, dtype=float)
    from postproc.nmpfp.compensate import split_at_rests

    du_max = machine.nmpfp.du_max_V
    meas = R.copy()
    learned = np.zeros((n, 3))
    predicted = np.zeros((n, 3))
    through_model = np.array([moving[j] and len(split_at_rests(R[:, j], machine.nmpfp)) == 1
                              for j in range(3)])
    gains = np.array([(MODEL_GAIN if through_model[j] else DEFAULT_GAIN) if gain is None
                      else gain for j in range(3)], dtype=float)
    for j in np.flatnonzero(moving):
        for r in runs:
            if not r.present[j]:
                raise InputError(f"{r.source}: axis {AXIS_NAMES[j]} moves in the program but "
                                 f"the log has no columns for it")
        meas[:, j] = np.mean([r.meas_mm[:, j] for r in runs], axis=0)
        learned[:, j] = zero_phase_lowpass(R[:, j] - meas[:, j], cut[j], Ts) * 1e3
    measured_um = (R - meas) * 1e3
    guard = measured_guard(R, measured_um, old, history, moving, machine, Ts)
    u_new = guard.table.copy()
    kept = np.zeros(3, dtype=bool)
    model_axes = through_model & (guard.scale.max(axis=0) > 0.0)
    if model_axes.any():
        _model_update(reference, machine, runs, models, model_axes,
                      gains * guard.scale.max(axis=0), cut, solver, executor, jobs, progress,
                      u_new, predicted)
    for j, m in enumerate(models):
        if not moving[j]:
            continue
        learn = guard.scale[:, j] > 0.0
        if not through_model[j] and learn.any():
            # the worse stretches learn nothing from this log (their error is the step's)
            e = np.where(learn, R[:, j] - meas[:, j], 0.0)
            du = learning_step(m, e, gains[j], Ts, cut[j], learning_weight(R[:, j]))
            u_new[:, j] = guard.table[:, j] + guard.scale[:, j] * du
        if not through_model[j] or not model_axes[j]:
            u_new[:, j] = rate_limited(u_new[:, j], du_max)
            predicted[:, j] = learned[:, j] - linear_response_mm(m, u_new[:, j] - old[:, j]) * 1e3
        # on what was learned (a worse stretch's error is not the step's to remove)
        if learn.any() and (np.abs(predicted[learn, j]).max()
                            >= np.abs(learned[learn, j]).max()):
            kept[j] = True
            back = np.where(learn, old[:, j], guard.table[:, j])
            u_new[:, j] = old[:, j] if np.array_equal(back, old[:, j]) else rate_limited(back,
                                                                                        du_max)
            predicted[:, j] = learned[:, j] - linear_response_mm(m, u_new[:, j] - old[:, j]) * 1e3
    new_history = History(references_mm=R.copy(), table_u_c_V=u_new.copy(),
                          anchor_u_c_V=guard.anchor, anchor_max_um=guard.anchor_max_um,
                          trial_fraction=guard.fraction,
                          iteration=1 if history is None else history.iteration + 1)
    comp = nominal_compensation(reference, machine, u_new, kept)
    shifts = np.array([r.table_shift_s for r in runs])
    return Refinement(compensation=comp, measured_um=measured_um, predicted_um=predicted,
                      learned_um=learned, kept=kept, moving=moving, through_model=through_model,
                      cutoff_Hz=cut, gain=gains, table_shift_s=shifts,
                      stretches=guard.stretches, history=new_history)


def check_history(history: History | None, R_mm: np.ndarray, table_uc_V: np.ndarray) -> None:
    """Refuse a history that is not the one of this reference and table.

    Raises
    ------
    InputError
        Another shape, another reference (CMD tolerance of the alignment) or another table
        (1 µV: the table is the one the history's refine wrote).
    """
    if history is None:
        return
    from postproc.refine.align import CMD_TOLERANCE_MM

    if history.references_mm.shape != R_mm.shape:
        raise InputError(f"refine history: {history.references_mm.shape[0]} samples, the "
                         f"program's reference has {R_mm.shape[0]}: another program")
    if np.abs(history.references_mm - R_mm).max() > CMD_TOLERANCE_MM:
        raise InputError("refine history: its reference is not the program's: another program")
    dev = np.abs(history.table_u_c_V - table_uc_V)
    if dev.max() > 1e-6:
        k, j = np.unravel_index(int(np.argmax(dev)), dev.shape)
        raise InputError(f"refine history: the table it was written with is not the table "
                         f"played: axis {AXIS_NAMES[j]} at sample {k} the history has "
                         f"{history.table_u_c_V[k, j]:.6f} V, the table {table_uc_V[k, j]:.6f} V")


@dataclass(frozen=True)
class _Guard:
    """The measured guard's result, (N, 3) arrays: ``table`` the start of the new table
    (the old one where it learns, half way to the anchor where it got worse), ``scale``
    the learning step's gain factor (0: no learning), ``anchor``/``anchor_max_um``/
    ``fraction`` the new history's, and the verdicts."""

    table: np.ndarray
    scale: np.ndarray
    anchor: np.ndarray
    anchor_max_um: np.ndarray
    fraction: np.ndarray
    stretches: tuple


def guard_stretches(R_mm: np.ndarray, cfg) -> list[tuple[int, int]]:
    """The stretches [start, end) the measured guard judges on one axis, (N,) -> list.

    A start after a long rest (``cfg.rest_samples``, as
    :func:`postproc.nmpfp.compensate.split_at_rests`) depends on the rest before it and
    on the stop before that: the u_c around the stop sets the friction state the drive
    holds (creeps) through the rest, and so the next break-away. So the stretches are
    cut where the drive forgets: in steady sliding, at the fastest sample of the middle
    half of each motion between two long rests; each stretch holds one stop, its rest and
    the start after it, judged (and backtracked) together.
    """
    n = R_mm.shape[0]
    v = np.abs(np.diff(R_mm))
    idx = np.flatnonzero(v > 0.0)
    rests = [(int(a), int(b)) for a, b in zip(idx[:-1], idx[1:]) if b - a >= cfg.rest_samples]
    cuts = []
    for (_, lo), (hi, _) in zip(rests[:-1], rests[1:]):
        # the motion from the end of one long rest (lo) to the start of the next (hi)
        q = (hi - lo) // 4
        cuts.append(int(lo + q + np.argmax(v[lo + q:hi - q + 1])))
    cuts = [c for c in cuts if 0 < c < n]
    bounds = [0] + sorted(set(cuts)) + [n]
    return [(s, e) for s, e in zip(bounds[:-1], bounds[1:]) if e > s]


def measured_guard(R_mm: np.ndarray, measured_um: np.ndarray, table_uc_V: np.ndarray,
                   history: History | None, moving: np.ndarray, machine: Machine,
                   Ts_s: float) -> _Guard:
    """Per axis and stretch, the logged max against the anchor's (module docstring).

    Parameters
    ----------
    R_mm : (N, 3) ndarray
    measured_um : (N, 3) ndarray
        R − P of the log(s), µm.
    table_uc_V : (N, 3) ndarray
        The table the logs played.
    history : History or None
    moving : (3,) bool
    machine : Machine
        ``nmpfp`` (the stretches: :func:`guard_stretches`).
    Ts_s : float

    Returns
    -------
    _Guard
    """
    n = R_mm.shape[0]
    table = table_uc_V.copy()
    scale = np.zeros((n, 3))
    anchor = table_uc_V.copy()
    anchor_max = np.full((n, 3), np.nan)
    fraction = np.zeros((n, 3))
    verdicts = []
    for j in np.flatnonzero(moving):
        for s, e in guard_stretches(R_mm[:, j], machine.nmpfp):
            sl = slice(s, e)
            now = float(np.abs(measured_um[sl, j]).max())
            before = np.nan if history is None else float(history.anchor_max_um[s, j])
            f = 1.0 if history is None else float(history.trial_fraction[s, j])
            if np.isnan(before) or now <= before + WORSE_TOLERANCE_UM:
                # not worse: this run is the anchor now, and it is learned from with the
                # gain of the step that got here (held: nothing more)
                status = "first" if np.isnan(before) else ("held" if f == 0.0 else "better")
                g = min(1.0, 2.0 * f)
                scale[sl, j] = g
                anchor_max[sl, j] = now
                fraction[sl, j] = 1.0 if g > 0.0 else 0.0
            else:
                # worse: half way back to the anchor; the anchor and its max stay
                status = "held" if f == 0.0 else "worse"
                a = history.anchor_u_c_V[sl, j]
                half = 0.5 * f
                if half < MIN_FRACTION:
                    half = 0.0
                table[sl, j] = a + (half / f if f > 0.0 else 0.0) * (table_uc_V[sl, j] - a)
                anchor[sl, j] = a
                anchor_max[sl, j] = before
                fraction[sl, j] = half
            verdicts.append(Stretch(axis=AXIS_NAMES[j], start_s=s * Ts_s, end_s=e * Ts_s,
                                    status=status, measured_um=now, anchor_um=before,
                                    fraction=float(fraction[s, j])))
    return _Guard(table=table, scale=scale, anchor=anchor, anchor_max_um=anchor_max,
                  fraction=fraction, stretches=tuple(verdicts))


def _model_update(reference, machine, runs, models, axes, gains, cut, solver, executor, jobs,
                  progress, u_out, predicted_out) -> None:
    """The model-based step on ``axes`` (module docstring), into ``u_out`` and
    ``predicted_out`` (µm) in place."""
    from postproc.nmpfp.compensate import compensate
    from postproc.nmpfp.qp import DEFAULT_SOLVER

    R = np.asarray(reference.position_mm, dtype=float)
    n = R.shape[0]
    Ts = reference.sample_period_s
    d = np.zeros((n, 3))
    model_old = R.copy()                   # mean over runs of P_m(u_j)
    offset = np.zeros((n, 3))
    for j in np.flatnonzero(axes):
        m = models[j]
        model_old[:, j] = 0.0
        for r in runs:
            pm = simulate_axis_position(m, R[:, j], r.uc_V[:, j])
            model_old[:, j] += pm / len(runs)
            d[:, j] += (r.meas_mm[:, j] - pm) / len(runs)
        d[:, j] = zero_phase_lowpass(d[:, j], cut[j], Ts)
        ideal = simulate_axis_position(m, R[:, j], friction=False)          # P*, eq. (9)
        # the target moved to P_m(u_j) + γ·(R − P_j): model_old + γ(R − model_old − d)
        offset[:, j] = ideal - gains[j] * R[:, j] - (1.0 - gains[j]) * model_old[:, j] \
            + gains[j] * d[:, j]
    # NMPFP on these axes only: the others' reference held (the axes are independent, so
    # theirs would be solved for nothing)
    held = R.copy()
    held[:, ~axes] = R[0, ~axes]
    comp = compensate(replace(reference, position_mm=held), machine, executor=executor,
                      jobs=jobs, solver=DEFAULT_SOLVER if solver is None else solver,
                      progress=progress, target_offset_mm=offset)
    du_max = machine.nmpfp.du_max_V
    for j in np.flatnonzero(axes):
        m = models[j]
        u = comp.u_c_V[:, j]
        rest = R[:, j] - (simulate_axis_position(m, R[:, j], u) + d[:, j])
        # what the stick model cannot see: one linear step on what is still predicted
        u_lin = rate_limited(u + learning_step(m, rest, gains[j], Ts, cut[j]), du_max)
        rest_lin = rest - linear_response_mm(m, u_lin - u)
        if np.abs(rest_lin).max() < np.abs(rest).max():
            u, rest = u_lin, rest_lin
        u_out[:, j] = u
        predicted_out[:, j] = rest * 1e3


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
        err_none[:, j] = (R[:, j] - simulate_axis_position(m, R[:, j])) * 1e3
        err_comp[:, j] = (R[:, j] - simulate_axis_position(m, R[:, j], u_c_V[:, j])) * 1e3
        du = np.abs(np.diff(u_c_V[:, j]))
        axes[m.name] = {"error_none_max_um": float(np.abs(err_none[:, j]).max()),
                        "error_comp_max_um": float(np.abs(err_comp[:, j]).max()),
                        "max_abs_du_V": float(du.max()) if du.size else 0.0}
    stats = {"method": "refine", "du_max_V": machine.nmpfp.du_max_V,
             "kept_axes": [AXIS_NAMES[j] for j in np.flatnonzero(kept)], "axes": axes}
    return Compensation(reference=reference, u_c_V=np.asarray(u_c_V, dtype=float),
                        error_none_um=err_none, error_comp_um=err_comp, stats=stats)
