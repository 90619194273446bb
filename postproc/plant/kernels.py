"""Hot loops of the virtual CNC, behind a flat-array interface.

One axis, one control period at a time, exactly as the real board runs it:

    measure   P_meas(k) = Q(P_fb(k) + noise(k))          Q: quantization to the resolution
              ω_meas(k) = ω(k)  or  ΔQ(P_motor + noise)/(T_s r_g) (velocity from the encoder;
              one noise stream per axis: with the table fed back and no backlash it is
              the difference of the fed-back position itself)
    control   u(k) = F·[P_meas, ω_meas, q(k-1), R(k-1)] + g_R R(k)      eq. (8), the model's F
              q(k) = A[2]·[...] + B[2] R(k)                              eq. (3), the model's row
    comp.     u_c(k) = feedforward u_c(k) + online compensator(R(k), P_meas(k))
    DAC       u_a(k) = Q_dac(sat(u(k) + u_c(k)))                        held over the period (ZOH)
    plant     n sub-steps of h = T_s / n with u_a and the load held (the first few still
              with u_a(k-1) when the plant has a computation delay)

The controller step is the drive's (:func:`postproc.drive.step.control` and
:func:`~postproc.drive.step.integrator` on the model's matrices), and the Stribeck
friction is the drive's :func:`postproc.drive.friction.stribeck_scalar`, so with one
sub-step, Stribeck friction and ideal sensors this loop *is* eq. (6) (tested to 1e-9
against :func:`postproc.drive.model.simulate_axis`).

Integrators, per sub-step h:

* Stribeck (eq. 7): the friction is evaluated from ω and u_a at the start of the
  sub-step and held; the rigid body (1) is advanced exactly (ZOH matrices over h).
* LuGre: d = σ0 z + σ1 ż + σ2 ω, ż = ω − a z with a = σ0 |ω| / g(ω). With a given,
  the system (ω, z) is linear and is advanced by backward Euler, solved in closed form
  (one division), which is L-stable: bristle stiffnesses σ0 of 1e4 .. 1e6 V/rad
  (bristle modes far above 1/h) are damped, never amplified. a is taken at the new
  speed (one predictor pass), and z' = (z + hω')/(1 + h a(ω')) lies between z and
  g(ω')/σ0, so the bristle never exceeds the static level, as in the exact flow.
  Position follows by the trapezoidal rule.

* Maxwell-slip (GMS-type, :class:`postproc.config.MaxwellSlipParams`): element i sticks
  (F_i = k_i z_i, ż_i = ω) while |k_i z_i| < α_i g(ω) and slips at ±α_i g(ω). Backward
  Euler again: with the set of sticking elements and g taken at a predicted ω', the
  friction is affine in ω' (d = C0 + C1 ω') and ω' follows in closed form; three passes
  settle the set, then z_i' = clip(z_i + hω', ±α_i g(ω')/k_i), so no element ever
  exceeds its slip level. The state's z is then the tuple of the element deflections.

Backlash is a kinematic dead band of width b between the motor side (r_g θ) and the
table: the table moves only when the motor pushes it at either end of the gap.

State tuple of an axis: (P_motor_mm, ω_rad_s, z_rad, P_table_mm).
"""

from __future__ import annotations

import math

import numpy as np

from postproc.drive._numba import compiled, jitable
from postproc.drive.friction import stribeck_level, stribeck_scalar
from postproc.drive.step import control, integrator

STRIBECK = 0
LUGRE = 1
MAXWELL_SLIP = 2


@jitable
def _slip_level(w: float, direction: float, fp) -> float:
    """g(ω) of eq. (7) for an element pushed in ``direction``; the static level at ω = 0."""
    if w != 0.0:
        return stribeck_level(w, fp)
    return fp[0] if direction >= 0.0 else -fp[1]


@jitable
def maxwell_slip_substep(w: float, z, z_out, applied: float, h: float, J: float, Bv: float,
                         K: float, fp, ks, al, s1: float, s2: float) -> tuple[float, float]:
    """One backward-Euler sub-step of the rigid body (1) with Maxwell-slip friction.

    Parameters
    ----------
    w : float
        ω (rad/s) at the start of the sub-step.
    z : (n,) sequence of float
        Element deflections z_i (rad of screw angle).
    z_out : (n,) mutable sequence of float
        Receives z' (may be ``z`` itself: element i is read before it is written).
    applied : float
        u_a − load (V), held.
    h, J, Bv, K : float
        Sub-step (s), inertia, viscous damping, K_a K_t.
    fp, ks, al, s1, s2
        Stribeck tuple of eq. (7), element stiffnesses (V/rad) and weights, σ1, σ2.

    Returns
    -------
    (ω', d)
        Speed and friction d (V) at the end of the sub-step.
    """
    n = len(ks)
    w_new = w
    for _pass in range(3):
        c0 = 0.0
        c1 = s2
        for i in range(n):
            trial = z[i] + h * w_new
            lim = al[i] * _slip_level(w_new, trial, fp)
            f = ks[i] * trial
            if -lim <= f <= lim:
                c0 += ks[i] * z[i]
                c1 += ks[i] * h + s1 * al[i]
            else:
                c0 += lim if f > 0.0 else -lim
        w_new = (J * w + h * K * (applied - c0)) / (J + h * Bv + h * K * c1)
    d = s2 * w_new
    for i in range(n):
        trial = z[i] + h * w_new
        lim = al[i] * _slip_level(w_new, trial, fp) / ks[i]
        if trial > lim:
            zi = lim
        elif trial < -lim:
            zi = -lim
        else:
            zi = trial
            d += s1 * al[i] * w_new
        z_out[i] = zi
        d += ks[i] * zi
    return w_new, d


@jitable
def lugre_substep(w: float, z: float, applied: float, h: float, J: float, Bv: float,
                  K: float, fp, s0: float, s1: float, s2: float) -> tuple[float, float, float]:
    """One backward-Euler sub-step of the rigid body (1) with LuGre friction: (ω', z', d)."""
    # a = σ0|ω|/g(ω) at the new speed (two passes: predict ω', then solve with a(ω')),
    # and z' = (z + hω')/(1 + h a(ω')) with the final ω', a mediant of z and
    # g(ω')/σ0: the bristle stays within the static level as in the exact flow
    w_new = w
    c = 1.0
    for _pass in range(2):
        if w_new != 0.0:
            g = stribeck_level(w_new, fp)
            a = s0 * abs(w_new) / (g if g > 1e-12 else 1e-12)
        else:
            a = 0.0
        c = 1.0 / (1.0 + h * a)
        w_new = ((J * w + h * K * (applied - c * z * (s0 - s1 * a)))
                 / (J + h * Bv + h * K * (s0 * c * h + s1 * c + s2)))
    if w_new != 0.0:
        g = stribeck_level(w_new, fp)
        c = 1.0 / (1.0 + h * s0 * abs(w_new) / (g if g > 1e-12 else 1e-12))
    z_new = c * (z + h * w_new)
    d = s0 * z_new + s1 * (z_new - z) / h + s2 * w_new
    return w_new, z_new, d


@jitable
def _period(P, w, z, xt, ua, dl, ua_prev, n_delay, mech, fp, s0, s1, s2, ks, al):
    """One control period of one axis; z is a mutable sequence updated in place (the
    element deflections for Maxwell-slip, [z] for LuGre, unused for Stribeck).
    Returns (P_motor_mm, ω_rad_s, P_table_mm, d_V)."""
    kind, n_sub, h, J, Bv, K, rg, ad00, ad01, ad11, bd0, bd1, half_b = mech
    d = 0.0
    applied = ua - dl
    for i in range(n_sub):
        if i < n_delay:
            applied = ua_prev - dl
        elif i == n_delay:
            applied = ua - dl
        if kind == STRIBECK:
            d = stribeck_scalar(w, applied, fp)
            v = applied - d
            P, w = ad00 * P + ad01 * w + bd0 * v, ad11 * w + bd1 * v
        elif kind == MAXWELL_SLIP:
            w_new, d = maxwell_slip_substep(w, z, z, applied, h, J, Bv, K, fp, ks, al, s1, s2)
            P = P + 0.5 * h * rg * (w + w_new)
            w = w_new
        else:
            w_new, z0, d = lugre_substep(w, z[0], applied, h, J, Bv, K, fp, s0, s1, s2)
            z[0] = z0
            P = P + 0.5 * h * rg * (w + w_new)
            w = w_new
        if half_b > 0.0:
            gap = P - xt
            if gap > half_b:
                xt = P - half_b
            elif gap < -half_b:
                xt = P + half_b
        else:
            xt = P
    return P, w, xt, d


def _friction_parts(mech: tuple, fric: tuple):
    """(fp, σ0, σ1, σ2, stiffnesses, weights) of a fric tuple of :func:`advance`."""
    if mech[0] == MAXWELL_SLIP:
        fp, ks, al, s1, s2 = fric
        return fp, 0.0, s1, s2, ks, al
    fp, s0, s1, s2 = fric
    return fp, s0, s1, s2, (), ()


def advance(state: tuple[float, float, float, float], ua: float, dl: float,
            mech: tuple, fric: tuple, ua_prev: float = 0.0, n_delay: int = 0
            ) -> tuple[float, float, float, float, float]:
    """Advance one axis by one control period with u_a and the load dl held.

    Parameters
    ----------
    state : (P_motor_mm, ω_rad_s, z_rad, P_table_mm)
        z_rad is a tuple of element deflections for Maxwell-slip friction.
    ua : float
        DAC output u_a (V).
    ua_prev, n_delay : float, int
        Computation delay: the first ``n_delay`` sub-steps still see the previous
        period's output ``ua_prev``.
    dl : float
        Load disturbance (V, like d).
    mech : tuple
        ``(kind, n_sub, h_s, J, B, K, rg, ad00, ad01, ad11, bd0, bd1, half_backlash_mm)``,
        K = K_a K_t; the ZOH entries are over one sub-step h.
    fric : tuple
        ``(fp, sigma0, sigma1, sigma2)``, fp the Stribeck tuple of eq. (7); for
        Maxwell-slip ``(fp, stiffness, weight, sigma1, sigma2)`` (tuples of the elements).

    Returns
    -------
    (P_motor_mm, ω_rad_s, z_rad, P_table_mm, d_V)
        The state after the period and the friction of its last sub-step.
    """
    fp, s0, s1, s2, ks, al = _friction_parts(mech, fric)
    P, w, z, xt = state
    slip = mech[0] == MAXWELL_SLIP
    zs = list(z) if slip else [z]
    P, w, xt, d = _period(P, w, zs, xt, ua, dl, ua_prev, n_delay, mech, fp, s0, s1, s2, ks, al)
    return P, w, (tuple(zs) if slip else zs[0]), xt, d


@jitable
def _quantized(x: float, step: float) -> float:
    """x rounded to the nearest multiple of ``step`` (0: ideal, unchanged)."""
    return math.floor(x / step + 0.5) * step if step > 0.0 else x


@jitable
def _dac(ua: float, lim: float, lsb: float) -> float:
    """What the amplifier gets: ``ua`` saturated at ±lim, then quantized to the DAC's lsb."""
    if ua > lim:
        ua = lim
    elif ua < -lim:
        ua = -lim
    return _quantized(ua, lsb)


def run_axis(ctrl: tuple, mech: tuple, fric: tuple, meas: tuple, R: np.ndarray,
             uc_ff: np.ndarray, dist: np.ndarray, noise: np.ndarray, online,
             state0: tuple[float, float, float, float]) -> tuple[np.ndarray, ...]:
    """Run one axis of the virtual CNC over a whole reference.

    Parameters
    ----------
    ctrl : tuple
        ``(S, Ts_rg)``: the model's step coefficients
        (:func:`postproc.drive.step.step_coefficients`) and T_s·r_g.
    mech, fric : tuple
        As in :func:`advance`.
    meas : tuple
        ``(resolution_mm, table_feedback, velocity_from_encoder, dac_limit_V, dac_lsb_V,
        n_delay)``; 0 resolution or 0 lsb means ideal; ``n_delay`` sub-steps of computation
        delay before the new output reaches the amplifier.
    R, uc_ff, dist, noise : (N,) arrays
        Reference (mm), feedforward compensation (V), load (V), measurement noise (mm).
    online : object or None
        Online compensator with ``step(R_mm, P_meas_mm) -> u_c_V``, called once per period.
    state0 : (P_motor_mm, ω_rad_s, z_rad, P_table_mm)

    Returns
    -------
    P_table, P_motor, omega, u, u_c, u_a, d, P_meas : (N,) arrays
        At the sample instants k (before the period is integrated), as
        :func:`postproc.drive.step.simulate` records them; ``u_c`` includes the online part.
    """
    n = R.shape[0]
    out = [np.empty(n) for _ in range(8)]
    Pt_o, Pm_o, w_o, u_o, uc_o, ua_o, d_o, meas_o = out
    S, ts_rg = ctrl
    res, table_fb, vel_enc, lim, lsb, n_delay = meas
    Rl = R.tolist()
    ucl = uc_ff.tolist()
    dll = dist.tolist()
    nl = noise.tolist()
    P, w, z, xt = state0
    fp, s0, s1, s2, ks, al = _friction_parts(mech, fric)
    slip = mech[0] == MAXWELL_SLIP
    zs = list(z) if slip else [z]          # updated in place by _period
    x_q = 0.0
    x_r = Rl[0]
    d = 0.0
    prev_enc = None
    ua_prev = 0.0
    step = online.step if online is not None else None
    for k in range(n):
        r = Rl[k]
        nk = nl[k]
        # what the board measures
        pf = _quantized((xt if table_fb else P) + nk, res)
        if vel_enc:
            pe = _quantized(P + nk, res)
            wm = 0.0 if prev_enc is None else (pe - prev_enc) / ts_rg
            prev_enc = pe
        else:
            wm = w
        # eq. (8) and the integrator row of eq. (6), on the measured state
        u = control(S, pf, wm, x_q, x_r, r)
        x_q = integrator(S, pf, wm, x_q, x_r, r)
        x_r = r
        c = ucl[k]
        if step is not None:
            c += step(r, pf)
        ua = _dac(u + c, lim, lsb)
        Pt_o[k] = xt
        Pm_o[k] = P
        w_o[k] = w
        u_o[k] = u
        uc_o[k] = c
        ua_o[k] = ua
        meas_o[k] = pf
        P, w, xt, d = _period(P, w, zs, xt, ua, dll[k], ua_prev, n_delay, mech, fp, s0, s1, s2,
                              ks, al)
        ua_prev = ua
        # d recorded for the period just integrated (its last sub-step): friction at k
        d_o[k] = d
    return Pt_o, Pm_o, w_o, u_o, uc_o, ua_o, d_o, meas_o


def _run_axis_impl(S, ts_rg, mech, fp, s0, s1, s2, ks, al, meas, R, uc_ff, dist, noise,
                   inputs, full, P, w, z, xt, Pt_o, Pm_o, w_o, u_o, uc_o, ua_o, d_o, meas_o):
    # run_axis without an online compensator, on flat arrays: the same statements in the
    # same order (the Python loop is the reference, tests/plant/test_plant_kernels.py).
    # inputs = (has u_c, has load, has noise): an absent one is 0.0 and its array is not
    # read. full False: nothing is written, the outputs may be of any length. Returns
    # max |R(k) - P_table(k)| (mm) as np.max(np.abs(R - Pt_o)) gives it: a NaN stays.
    has_uc, has_dist, has_noise = inputs
    res, table_fb, vel_enc, lim, lsb, n_delay = meas
    x_q = 0.0
    x_r = R[0]
    prev_enc = 0.0
    have_enc = False
    ua_prev = 0.0
    top = -np.inf
    for k in range(R.shape[0]):
        r = R[k]
        nk = noise[k] if has_noise else 0.0
        pf = _quantized((xt if table_fb else P) + nk, res)
        if vel_enc:
            pe = _quantized(P + nk, res)
            wm = (pe - prev_enc) / ts_rg if have_enc else 0.0
            prev_enc = pe
            have_enc = True
        else:
            wm = w
        u = control(S, pf, wm, x_q, x_r, r)
        x_q = integrator(S, pf, wm, x_q, x_r, r)
        x_r = r
        c = uc_ff[k] if has_uc else 0.0
        ua = _dac(u + c, lim, lsb)
        e = abs(r - xt)
        if e > top or e != e:
            top = e
        if full:
            Pt_o[k] = xt
            Pm_o[k] = P
            w_o[k] = w
            u_o[k] = u
            uc_o[k] = c
            ua_o[k] = ua
            meas_o[k] = pf
        P, w, xt, d = _period(P, w, z, xt, ua, dist[k] if has_dist else 0.0, ua_prev, n_delay,
                              mech, fp, s0, s1, s2, ks, al)
        ua_prev = ua
        if full:
            d_o[k] = d
    return top


_run_axis_fast = compiled(_run_axis_impl)


def run_axis_compiled(ctrl: tuple, mech: tuple, fric: tuple, meas: tuple, R: np.ndarray,
                      uc_ff: np.ndarray, dist: np.ndarray, noise: np.ndarray, online,
                      state0: tuple[float, float, float, float]) -> tuple[np.ndarray, ...]:
    """:func:`run_axis` compiled by numba, for runs without an online compensator.

    Same parameters and results as :func:`run_axis` (``online`` must be None); the
    per-period step is the same :func:`_period` with the drive's :func:`control`,
    :func:`integrator` and :func:`stribeck_scalar` compiled in, and the outputs are
    written into eight preallocated (N,) arrays.
    """
    if online is not None:
        raise ValueError("run_axis_compiled has no online compensator: use run_axis")
    n = R.shape[0]
    out = tuple(np.empty(n) for _ in range(8))
    if n == 0:
        return out
    _run_compiled(ctrl, mech, fric, meas, R, uc_ff, dist, noise, state0, out)
    return out


def max_error_compiled(ctrl: tuple, mech: tuple, fric: tuple, meas: tuple, R: np.ndarray,
                       uc_ff: np.ndarray | None, dist: np.ndarray | None,
                       noise: np.ndarray | None, state0: tuple[float, float, float, float]
                       ) -> float:
    """max |R(k) − P_table(k)| (mm) of :func:`run_axis_compiled`'s run, reduced in the loop.

    The same compiled loop, writing no output: ``np.max(np.abs(R - P_table))`` of the
    run bit for bit (a NaN included), without its eight (N,) outputs (a one-hour program
    at 1 kHz: 240 MB). ``uc_ff``, ``dist`` and ``noise`` may be None for zeros (no
    array is made for them).

    Parameters
    ----------
    ctrl, mech, fric, meas, R, state0
        As in :func:`run_axis`.
    uc_ff, dist, noise : (N,) arrays or None
        Feedforward compensation (V), load (V), measurement noise (mm); None: zero.

    Returns
    -------
    float
        The largest |R − P_table|, mm.
    """
    if R.shape[0] == 0:
        raise ValueError("max_error_compiled: an empty reference has no max error")
    return _run_compiled(ctrl, mech, fric, meas, R, uc_ff, dist, noise, state0, None)


def _run_compiled(ctrl, mech, fric, meas, R, uc_ff, dist, noise, state0, out) -> float:
    """Call the compiled loop with its arguments of fixed types (one specialisation for
    every plant); ``out``: the eight outputs to write, or None for none."""
    S, ts_rg = ctrl
    mech_f = (int(mech[0]), int(mech[1]), *(float(v) for v in mech[2:]))
    fp, s0, s1, s2, ks, al = _friction_parts(mech, fric)
    res, table_fb, vel_enc, lim, lsb, n_delay = meas
    meas_f = (float(res), bool(table_fb), bool(vel_enc), float(lim), float(lsb), int(n_delay))
    P, w, z, xt = state0
    z_arr = (np.array(z, dtype=float) if mech_f[0] == MAXWELL_SLIP
             else np.array([float(z)]))
    arr = [_NONE if a is None else np.ascontiguousarray(a, dtype=float)
           for a in (R, uc_ff, dist, noise)]
    for name, a in zip(("u_c", "load", "noise"), arr[1:]):
        if a is not _NONE and a.shape != R.shape:     # the loop reads them unchecked
            raise ValueError(f"{name} has shape {a.shape}, expected {R.shape}")
    inputs = (uc_ff is not None, dist is not None, noise is not None)
    return _run_axis_fast(tuple(tuple(float(v) for v in row) for row in S), float(ts_rg),
                          mech_f, tuple(float(v) for v in fp), float(s0), float(s1), float(s2),
                          np.array(ks, dtype=float), np.array(al, dtype=float), meas_f, *arr,
                          inputs, out is not None, float(P), float(w), z_arr, float(xt),
                          *(out if out is not None else (_NONE,) * 8))


#: The array passed for an absent input or output of the compiled loop (never read).
_NONE = np.zeros(1)
