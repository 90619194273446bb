"""The closed-loop step of one axis, eqs. (6)-(8): the contract shared by the nominal
model, the optimiser's rollouts and the virtual CNC.

    u   = F @ x + g_R * R_k                      # eq. (8) without u_c   control()
    d   = stribeck(ω, u + u_c_k)                 # eq. (7)               postproc.drive.friction
    x'  = A @ x + B * R_k + D * (u_c_k - d)      # eq. (6)               advance()

with x = [P, ω, q(k-1), R(k-1)] (mm, rad/s, V, mm); :func:`step` is the three in a row.
With pre-sliding (:func:`postproc.drive.friction.creep`, k = fp[10] > 0) the state gains
the bristle z (mm), x = [P, ω, q(k-1), R(k-1), z], and P' gains the creep ΔP while the
drive sticks; without it the state is 4 long and nothing of it is computed.
The virtual CNC runs :func:`control` and :func:`integrator` (q, row 3 of eq. 6) on the
*measured* state and integrates its own mechanics; the optimiser differentiates the
step, :func:`tangent_control` and :func:`tangent_advance`, which are written in plain
arithmetic so the same two functions build the sparse cvxpy subproblem's equality
constraints (on vectors of variables) and run in the compiled rollout (on floats).

The matrices travel as the (6, 4) array of :func:`pack_matrices` and, inside the loops,
as the nested tuple of :func:`step_coefficients` (plain floats: no array loads per
step). All functions here are ``@jitable`` (:mod:`postproc.drive._numba`).
"""

from __future__ import annotations

import numpy as np

from postproc.drive._numba import compiled, jitable
from postproc.drive.friction import N_FRICTION, creep, presliding, stribeck_scalar


def pack_matrices(A: np.ndarray, B: np.ndarray, D: np.ndarray, F: np.ndarray,
                  g_R: float) -> np.ndarray:
    """The (6, 4) packed model: A[0:3], [B[0:3], g_R], [D[0:2], 0, 0], F.

    Parameters
    ----------
    A, B, D, F : (4, 4), (4,), (4,), (4,) ndarray
        Closed loop of eq. (6) and the control row of eq. (8).
    g_R : float
        Gain of R(k) in eq. (8).

    Returns
    -------
    (6, 4) ndarray
    """
    M = np.zeros((6, 4))
    M[0:3] = A[0:3]
    M[3, 0:3] = B[0:3]
    M[3, 3] = g_R
    M[4, 0:2] = D[0:2]
    M[5] = F
    return M


@jitable
def step_coefficients(M):
    """The rows of a packed model (:func:`pack_matrices`) as a tuple of six 4-tuples of floats."""
    return ((float(M[0, 0]), float(M[0, 1]), float(M[0, 2]), float(M[0, 3])),
            (float(M[1, 0]), float(M[1, 1]), float(M[1, 2]), float(M[1, 3])),
            (float(M[2, 0]), float(M[2, 1]), float(M[2, 2]), float(M[2, 3])),
            (float(M[3, 0]), float(M[3, 1]), float(M[3, 2]), float(M[3, 3])),
            (float(M[4, 0]), float(M[4, 1]), float(M[4, 2]), float(M[4, 3])),
            (float(M[5, 0]), float(M[5, 1]), float(M[5, 2]), float(M[5, 3])))


@jitable
def control(S, x_p, x_w, x_q, x_r, r):
    """Eq. (8) without u_c: the controller output u(k) (V) from the state and R(k) (mm)."""
    f0, f1, f2, f3 = S[5]
    return f0 * x_p + f1 * x_w + f2 * x_q + f3 * x_r + S[3][3] * r


@jitable
def integrator(S, x_p, x_w, x_q, x_r, r):
    """q(k) (V): the integrator row of eq. (6) (eq. 3), from the state and R(k)."""
    a20, a21, a22, a23 = S[2]
    return a20 * x_p + a21 * x_w + a22 * x_q + a23 * x_r + S[3][2] * r


@jitable
def advance(S, x_p, x_w, x_q, x_r, r, v):
    """Eq. (6): (P, ω, q) after one period, v = u_c(k) − d(k) (V); R(k) becomes R(k-1)."""
    a00, a01, a02, a03 = S[0]
    a10, a11, a12, a13 = S[1]
    b0, b1 = S[3][0], S[3][1]
    d0, d1 = S[4][0], S[4][1]
    n_p = a00 * x_p + a01 * x_w + a02 * x_q + a03 * x_r + b0 * r + d0 * v
    n_w = a10 * x_p + a11 * x_w + a12 * x_q + a13 * x_r + b1 * r + d1 * v
    return n_p, n_w, integrator(S, x_p, x_w, x_q, x_r, r)


@jitable
def step(S, fp, friction, x_p, x_w, x_q, x_r, r, uc):
    """One period of eqs. (8), (7), (6).

    Parameters
    ----------
    S : tuple
        :func:`step_coefficients`.
    fp : tuple or (11,) array
        Eq. (7)'s parameters (:func:`postproc.drive.friction.friction_tuple`).
    friction : bool
        False: the friction-free system of eq. (9) (d = 0).
    x_p, x_w, x_q, x_r : float
        State [P(k), ω(k), q(k-1), R(k-1)].
    r, uc : float
        R(k) (mm) and u_c(k) (V).

    Returns
    -------
    u, d, P', ω', q' : float
        Controller output u(k), friction d(k), and the next state's first three entries.
    """
    u = control(S, x_p, x_w, x_q, x_r, r)
    d = stribeck_scalar(x_w, u + uc, fp) if friction else 0.0
    n_p, n_w, n_q = advance(S, x_p, x_w, x_q, x_r, r, uc - d)
    return u, d, n_p, n_w, n_q


@jitable
def tangent_control(S, sp, sw, sq, duc):
    """δu_a of eq. (8) for a perturbation (δP, δω, δq, δu_c) (δR = 0).

    Plain arithmetic: floats in the compiled rollout, cvxpy expressions in the subproblem.
    """
    f0, f1, f2, _ = S[5]
    return f0 * sp + f1 * sw + f2 * sq + duc


@jitable
def tangent_advance(S, sp, sw, sq, dv):
    """(δP', δω', δq') of eq. (6) for (δP, δω, δq) and δv = δu_c − δd (δR = 0)."""
    a00, a01, a02, _ = S[0]
    a10, a11, a12, _ = S[1]
    a20, a21, a22, _ = S[2]
    d0, d1 = S[4][0], S[4][1]
    return (a00 * sp + a01 * sw + a02 * sq + d0 * dv,
            a10 * sp + a11 * sw + a12 * sq + d1 * dv,
            a20 * sp + a21 * sw + a22 * sq)


def _simulate_impl(S, fp, friction, R, uc, has_uc, x0, full, P_out, w_out, u_out, d_out,
                   q_out, z_out):
    # has_uc False: u_c = 0 (uc is not read); full False: only P_out (and nothing of z_out)
    # is written, the other outputs may be of any length: the same arithmetic either way
    x_p, x_w, x_q, x_r = x0[0], x0[1], x0[2], x0[3]
    presl = friction and presliding(fp)
    x_z = x0[4] if presl else 0.0
    for k in range(R.shape[0]):
        r = R[k]
        c = uc[k] if has_uc else 0.0
        u, dk, n_p, n_w, n_q = step(S, fp, friction, x_p, x_w, x_q, x_r, r, c)
        if presl:
            dp, x_z, _, _ = creep(x_w, u + c, dk, x_z, fp)
            n_p += dp
            if full:
                z_out[k] = x_z
        P_out[k] = x_p
        if full:
            w_out[k] = x_w
            u_out[k] = u
            d_out[k] = dk
            q_out[k] = n_q
        x_p, x_w, x_q, x_r = n_p, n_w, n_q, r


_simulate_fast = compiled(_simulate_impl)

_NO_FRICTION = np.ones(N_FRICTION)
_NO_FRICTION[10] = 0.0


def state_width(fp) -> int:
    """Length of the state the step carries: 5 with pre-sliding (the bristle z), else 4."""
    return 5 if fp is not None and presliding(fp) else 4


def at_rest_state(M: np.ndarray, fp, x: np.ndarray) -> np.ndarray:
    """``x`` (4 or 5 entries, or rows of them) widened to :func:`state_width`.

    A 4-entry state of a pre-sliding model gets the bristle that holds the drive at rest
    there, z = clip(F·x + g_R·R(k-1), d_s⁻, d_s⁺)/k (the stick band's balance with the
    reference still, R(k) = R(k-1)): 0 for a drive at rest on R with its integrator empty.
    """
    x = np.asarray(x, dtype=float)
    width = state_width(fp)
    if x.shape[-1] >= width:
        return x
    out = np.zeros(x.shape[:-1] + (width,))
    out[..., :4] = x
    ua = x @ M[5] + M[3, 3] * x[..., 3]
    out[..., 4] = np.clip(ua, fp[1], fp[0]) / fp[10]
    return out


def simulate(M: np.ndarray, fp: tuple[float, ...] | None, R: np.ndarray, uc: np.ndarray | None,
             x0: np.ndarray, z_out: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """Run the closed loop of eq. (6) with friction (7) over a whole reference.

    Parameters
    ----------
    M : (6, 4) ndarray
        Packed model, :func:`pack_matrices`.
    fp : tuple or None
        Friction parameters; None for the friction-free system of eq. (9).
    R : (N,) array
        Reference (mm).
    uc : (N,) array or None
        Compensation (V); None: zero.
    x0 : (4,) or (5,) array
        State [P(0), ω(0), q(-1), R(-1)] (and z(0) with pre-sliding; a 4-entry state gets
        :func:`at_rest_state`'s bristle).
    z_out : (N,) array, optional, written
        With pre-sliding, the bristle z(k+1) (mm) after each step (untouched without).

    Returns
    -------
    P, omega, u, d, q : (N,) arrays
        P(k), ω(k), controller output u(k), friction d(k), integrator q(k).
    """
    R, uc, fpa, x = _run_inputs(M, fp, R, uc, x0)
    n = R.shape[0]
    out = tuple(np.empty(n) for _ in range(5))
    if fp is None or state_width(fpa) == 4:
        z = _NO_Z
    elif z_out is None:
        z = np.empty(n)
    elif z_out.shape != (n,):
        raise ValueError(f"z_out has shape {z_out.shape}, expected ({n},)")
    else:
        z = z_out
    _simulate_fast(step_coefficients(M), fpa, fp is not None, R, _NO_Z if uc is None else uc,
                   uc is not None, x, True, *out, z)
    return out


def simulate_position(M: np.ndarray, fp: tuple[float, ...] | None, R: np.ndarray,
                      uc: np.ndarray | None, x0: np.ndarray,
                      out: np.ndarray | None = None) -> np.ndarray:
    """P(k) of :func:`simulate`'s run, bit for bit, and nothing else of it.

    The same compiled loop, told to write the position only: one (N,) array where
    :func:`simulate` makes five (a one-hour program at 1 kHz: 30 MB instead of 150 MB),
    for the callers that keep only the position.

    Parameters
    ----------
    M, fp, R, uc, x0
        As in :func:`simulate`.
    out : (N,) float64 array, optional, written
        Receives P; a new array if None.

    Returns
    -------
    (N,) ndarray
        P(k), mm (``out`` if given).
    """
    R, uc, fpa, x = _run_inputs(M, fp, R, uc, x0)
    n = R.shape[0]
    if out is None:
        out = np.empty(n)
    elif out.shape != (n,) or out.dtype != np.float64 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a contiguous float64 ({n},) array, got "
                         f"{out.dtype} {out.shape}")
    _simulate_fast(step_coefficients(M), fpa, fp is not None, R, _NO_Z if uc is None else uc,
                   uc is not None, x, False, out, _NO_Z, _NO_Z, _NO_Z, _NO_Z, _NO_Z)
    return out


def _run_inputs(M, fp, R, uc, x0):
    """The checked, contiguous inputs of the compiled loop: (R, uc or None, fp array, x0)."""
    R = np.ascontiguousarray(R, dtype=float)
    if uc is not None:
        uc = np.ascontiguousarray(uc, dtype=float)
        if uc.shape != R.shape:
            raise ValueError(f"u_c_V has shape {uc.shape}, expected {R.shape}")
    fpa = _NO_FRICTION if fp is None else np.asarray(fp, dtype=float)
    x = np.asarray(x0, dtype=float) if fp is None else at_rest_state(M, fpa, x0)
    return R, uc, fpa, x


_NO_Z = np.zeros(1)
