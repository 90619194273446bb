"""Hot loops of the optimiser, behind a flat-array interface.

The closed loop with Stribeck friction is a nonlinear recursion: each sample needs
the previous one, so it cannot be vectorised over time. These loops work on plain
floats and flat arrays (no dataclasses, no per-step numpy calls, which cost more
than the arithmetic at this size) and are compiled with numba. The physics they step
is the drive's, compiled in: the step of eqs. (6)-(8) and its tangent-linear form
(:mod:`postproc.drive.step`), eq. (7) and its derivative
(:mod:`postproc.drive.friction`). The obvious matrix form of eqs. (2)-(8) is kept in
tests/drive/test_model.py as the reference these must match.

Friction parameters travel as the (11,) array of
:func:`postproc.drive.friction.friction_tuple`, the model as the (6, 4) array of
:func:`postproc.drive.step.pack_matrices`.
"""

from __future__ import annotations

import numpy as np

from postproc.drive._numba import compiled
from postproc.drive.friction import (creep, presliding, sticking, stribeck_derivatives,
                                     stribeck_scalar)
from postproc.drive.step import (advance, control, step_coefficients, tangent_advance,
                                 tangent_control)


# --------------------------------------------------------------------------- optimiser rollout
def _rollout_impl(M, fp, R, uc0, du, x0, P_out, G_out, want_jac, x_end, dd_out):
    """Flat loop behind :func:`rollout` (compiled with numba when available)."""
    n_p = R.shape[0]
    n_c = du.shape[0]
    S = step_coefficients(M)
    x_p, x_w, x_q, x_r = x0[0], x0[1], x0[2], x0[3]
    # pre-sliding: the bristle z (mm) is the state's fifth entry (postproc.drive.friction.creep)
    presl = presliding(fp)
    x_z = x0[4] if presl else 0.0
    uc = uc0
    # state sensitivities ∂(P, ω, q, z)/∂Δu_c(j); ∂R(k-1)/∂Δu = 0, ∂u_c(k+i)/∂Δu_c(j) = [j < i]
    sp = np.zeros(n_c)
    sw = np.zeros(n_c)
    sq = np.zeros(n_c)
    sz = np.zeros(n_c)
    for i in range(n_p):
        r = R[i]
        ua = control(S, x_p, x_w, x_q, x_r, r) + uc                        # eq. (8)
        dk, dd_w, dd_u = stribeck_derivatives(x_w, ua, fp)                  # eq. (7)
        n_p_, n_w, n_q = advance(S, x_p, x_w, x_q, x_r, r, uc - dk)         # eq. (6)
        stuck = False
        gz_u = 0.0
        gz_d = 0.0
        if presl:
            dp, x_z, gz_u, gz_d = creep(x_w, ua, dk, x_z, fp)
            stuck = gz_d == 0.0          # the spring moves the table (postproc.drive.friction)
            n_p_ += dp
        if want_jac:
            dd_out[i, 0] = dd_w
            dd_out[i, 1] = dd_u
            # tangent-linear step of eqs. (15), (7), (8); only columns j < i are non-zero
            for j in range(i if i < n_c else n_c):
                ducj = 1.0   # u_c(k+i) = u_c(k) + Σ_{j<i} Δu_c(k+j)
                dua = tangent_control(S, sp[j], sw[j], sq[j], ducj)
                ddk = dd_w * sw[j] + dd_u * dua
                dv = ducj - ddk
                p_, w_, q_ = tangent_advance(S, sp[j], sw[j], sq[j], dv)
                if presl:
                    z_ = gz_u * dua + gz_d * ddk
                    if stuck:
                        p_ += z_ - sz[j]
                    sz[j] = z_
                sp[j] = p_
                sw[j] = w_
                sq[j] = q_
                G_out[i, j] = p_
        x_p, x_w, x_q, x_r = n_p_, n_w, n_q, r
        P_out[i] = x_p
        if i < n_c:
            uc += du[i]                                                     # eq. (15)
    x_end[0] = x_p
    x_end[1] = x_w
    x_end[2] = x_q
    x_end[3] = x_r
    if presl:
        x_end[4] = x_z
    return uc


_rollout_fast = compiled(_rollout_impl)


def rollout(M: np.ndarray, fp: np.ndarray, R: np.ndarray, uc0: float, du: np.ndarray,
            x0: np.ndarray, P_out: np.ndarray, G_out: np.ndarray | None = None,
            x_end: np.ndarray | None = None, dd_out: np.ndarray | None = None) -> float:
    """Predict P(k+1 … k+n_p) of the friction model for increments Δu_c, eqs. (13), (15), (16).

    Parameters
    ----------
    M : (6, 4) ndarray
        Packed model, :func:`postproc.drive.step.pack_matrices`.
    fp : (11,) ndarray
        Friction parameters, :func:`postproc.drive.friction.friction_tuple` order.
    R : (n_p,) ndarray
        R(k … k+n_p-1), mm.
    uc0 : float
        u_c(k), V (already applied; Δu_c(k) takes effect at k+1).
    du : (n_c,) ndarray
        Δu_c(k … k+n_c-1), V; u_c is held after k+n_c (eq. 13).
    x0 : (4,) ndarray, or (5,) with pre-sliding (``fp[10]`` > 0)
        [P(k), ω(k), q(k-1), R(k-1)] (and the bristle z(k), mm).
    P_out : (n_p,) ndarray, written
        P(k+1 … k+n_p), mm.
    G_out : (n_p, n_c) ndarray, optional, written
        Exact tangent-linear sensitivity ∂P(k+1+i)/∂Δu_c(k+j), mm/V (zero for j ≥ i,
        by causality). Not touched when None.
    x_end : (4,) or (5,) ndarray, optional, written
        The state [P, ω, q, R] (and z) after the last step (the next window's start).
    dd_out : (n_p, 2) ndarray, optional, written with G_out
        ∂d/∂ω and ∂d/∂u_a of eq. (7) at every step (the tangent-linear model's
        time-varying coefficients, for the sparse subproblem).

    Returns
    -------
    float
        u_c after the last step, V.
    """
    xe = np.empty(5) if x_end is None else x_end
    if G_out is None:
        return _rollout_fast(M, fp, R, uc0, du, x0, P_out, _NO_JAC, False, xe, _NO_DD)
    G_out[:] = 0.0
    dd = np.empty((R.shape[0], 2)) if dd_out is None else dd_out
    return _rollout_fast(M, fp, R, uc0, du, x0, P_out, G_out, True, xe, dd)


_NO_JAC = np.zeros((1, 1))
_NO_DD = np.zeros((1, 2))


def _window_errors_impl(M, fp, R, uc0, z, du_max, x0, Pstar, s, weighted, E_out, G_out,
                        want_jac, dd_out):
    """Flat loop behind :meth:`postproc.nmpfp.predict.Window.errors` for one friction model:
    :func:`rollout`, then eq. (16)'s scaling to µm and the input-weight block, the same
    arithmetic in the same order as the array form (tests/nmpfp/test_predict.py)."""
    n_p = R.shape[0]
    n_c = z.shape[0]
    du = z * du_max
    P = np.empty(n_p)
    xe = np.empty(5)
    if want_jac:
        for i in range(n_p):
            for j in range(n_c):
                G_out[i, j] = 0.0
    _rollout_fast(M, fp, R, uc0, du, x0, P, G_out, want_jac, xe, dd_out)
    if want_jac:
        fac = 1e3 * du_max
        for i in range(n_p):
            for j in range(n_c):
                G_out[i, j] *= fac
    for i in range(n_p):
        E_out[i] = (P[i] - Pstar[i]) * 1e3
    if weighted:
        _weight_rows_fast(uc0, z, du_max, s, n_p, E_out, G_out, want_jac, dd_out)


def _weight_rows_impl(uc0, z, du_max, s, r0, E_out, G_out, want_jac, dd_out):
    """The input-weight rows r0 … r0+n_p-1 of E (and G, zero ∂d rows):
    √μ_i·u_c(k+i), u_c(k+i) = u_c(k) + Δū Σ_{j<i} z_j, held after n_c (eq. 13)."""
    n_p = s.shape[0]
    n_c = z.shape[0]
    acc = 0.0
    for i in range(n_p):
        if i > 0:
            acc += z[i - 1] if i - 1 < n_c else 0.0
        E_out[r0 + i] = s[i] * (uc0 + du_max * acc)
        if want_jac:
            g = s[i] * du_max
            for j in range(n_c):
                G_out[r0 + i, j] = g if j < i else 0.0
            dd_out[r0 + i, 0] = 0.0
            dd_out[r0 + i, 1] = 0.0


_weight_rows_fast = compiled(_weight_rows_impl)
_window_errors_fast = compiled(_window_errors_impl)


def weight_rows(uc0: float, z: np.ndarray, du_max: float, s: np.ndarray, r0: int,
                E_out: np.ndarray, G_out: np.ndarray | None = None,
                dd_out: np.ndarray | None = None) -> None:
    """Write the input-weight rows of a window's E from row ``r0`` (and of G and the ∂d
    table when given): √μ_i·u_c(k+i) for i = 0 … n_p-1, ``s`` (n_p,) the √μ_i; the one
    home of those rows, also behind :func:`window_errors`."""
    if G_out is None:
        _weight_rows_fast(float(uc0), z, float(du_max), s, int(r0), E_out, _NO_JAC, False,
                          _NO_DD)
    else:
        _weight_rows_fast(float(uc0), z, float(du_max), s, int(r0), E_out, G_out, True,
                          dd_out)


def window_errors(M: np.ndarray, fp: np.ndarray, R: np.ndarray, uc0: float, z: np.ndarray,
                  du_max: float, x0: np.ndarray, Pstar: np.ndarray, s: np.ndarray | None,
                  E_out: np.ndarray, G_out: np.ndarray | None = None,
                  dd_out: np.ndarray | None = None) -> None:
    """E(z) of one friction model over a window, eqs. (13)-(16), and optionally G = ∂E/∂z.

    Parameters
    ----------
    M, fp, R, uc0, x0
        As :func:`rollout`.
    z : (n_c,) ndarray
        Δu_c(k … k+n_c-1) / Δū.
    du_max : float
        Δū, V.
    Pstar : (n_p,) ndarray
        P*(k+1 … k+n_p), mm.
    s : (n_p,) ndarray or None
        √μ_i of the input-weight rows (:meth:`postproc.nmpfp.predict.Predictor.input_weights`);
        None: no such rows.
    E_out : (n_p,) or (2·n_p,) ndarray, written
        1e3·(P − P*) in µm, then √μ_i·u_c(k+i) when ``s`` is given.
    G_out : (len(E_out), n_c) ndarray, optional, written
        ∂E/∂z, µm (or √μ·V) per unit z.
    dd_out : (len(E_out), 2) ndarray, written with G_out
        ∂d/∂ω, ∂d/∂u_a of eq. (7) (zeros in the input-weight block).
    """
    weighted = s is not None
    s_ = s if weighted else _NO_S
    if G_out is None:
        _window_errors_fast(M, fp, R, float(uc0), z, float(du_max), x0, Pstar, s_, weighted,
                            E_out, _NO_JAC, False, _NO_DD)
    else:
        _window_errors_fast(M, fp, R, float(uc0), z, float(du_max), x0, Pstar, s_, weighted,
                            E_out, G_out, True, dd_out)


_NO_S = np.zeros(1)


def _tracking_impl(uc0, target, du_max, z_out):
    """Flat loop behind :func:`tracking_increments` (numba-compiled when available)."""
    u = uc0
    for i in range(target.shape[0]):
        step = (target[i] - u) / du_max
        step = 1.0 if step > 1.0 else (-1.0 if step < -1.0 else step)
        z_out[i] = step
        u += step * du_max


_tracking_fast = compiled(_tracking_impl)


def tracking_increments(uc0_V: float, target_V: np.ndarray, du_max_V: float) -> np.ndarray:
    """A start point for the SCP: u_c(k+1 …) following ``target_V`` at the Δū rate.

    Parameters
    ----------
    uc0_V : float
        u_c(k), V.
    target_V : (n_c,) ndarray
        u_c(k+1 … k+n_c) to follow, V.
    du_max_V : float
        Δū, V.

    Returns
    -------
    (n_c,) ndarray
        z = Δu_c/Δū in [−1, 1], as close to the target as the rate limit allows.
    """
    z = np.empty(target_V.shape[0])
    _tracking_fast(float(uc0_V), np.ascontiguousarray(target_V, dtype=float),
                   float(du_max_V), z)
    return z


def _inverse_candidate_impl(M, fp, R, uc0, x0, du_max, eps, z_out, ustar, replay):
    """Flat loop behind :func:`inverse_candidate` (numba-compiled when available)."""
    n_p = R.shape[0]
    n_c = z_out.shape[0]
    S = step_coefficients(M)
    x_p, x_w, x_q, x_r = x0[0], x0[1], x0[2], x0[3]
    uc = uc0
    target = uc0
    for i in range(n_p):
        r = R[i]
        u = control(S, x_p, x_w, x_q, x_r, r)
        push = ustar[i] if replay else u
        extra = ustar[i] - u if replay else 0.0
        dk = stribeck_scalar(x_w, u + uc, fp)
        if sticking(x_w, fp):
            # the friction the push has to overcome
            if push > eps:
                target = fp[0] + extra
            elif push < -eps:
                target = fp[1] + extra
        else:
            target = dk + extra
        x_p, x_w, x_q = advance(S, x_p, x_w, x_q, x_r, r, uc - dk)
        x_r = r
        if i < n_c:
            step = (target - uc) / du_max
            step = 1.0 if step > 1.0 else (-1.0 if step < -1.0 else step)
            z_out[i] = step
            uc += step * du_max
    return uc


_inverse_candidate_fast = compiled(_inverse_candidate_impl)


def inverse_candidate(M: np.ndarray, fp: np.ndarray, R: np.ndarray, uc0: float, x0: np.ndarray,
                      du_max: float, z_out: np.ndarray, u_star: np.ndarray | None = None,
                      eps: float = 1e-3) -> None:
    """A start point for the SCP: closed-loop friction inversion at the Δū rate.

    Rolls the friction model forward while u_c chases, as fast as |Δu_c| ≤ Δū allows,
    the friction the drive is about to meet: d(ω) of eq. (7) while sliding; inside the
    zero-velocity band the break-away level d_s⁺ or d_s⁻ in the direction the
    controller pushes (held while |u| < eps). Unlike a target computed from the ideal
    motion, it follows the actual controller output, so it sees an integrator wound up
    against stiction. With ``u_star`` (the ideal system's controller output u*(k) of
    eq. (9)) it instead replays the ideal drive force: u_c = d + u* − u, undoing the
    wind-up as well (the push direction is then that of u*).

    Parameters
    ----------
    M, fp, R, uc0, x0
        As :func:`rollout`.
    du_max : float
        Δū, V.
    z_out : (n_c,) ndarray, written
        The increments Δu_c / Δū of the candidate.
    u_star : (n_p,) ndarray, optional
        u*(k … k+n_p-1), V.
    eps : float
        Dead zone on u, V.
    """
    replay = u_star is not None
    us = u_star if replay else R
    _inverse_candidate_fast(M, fp, R, float(uc0), x0, float(du_max), float(eps), z_out, us,
                            replay)
