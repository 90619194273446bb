"""Eq. (7): the Stribeck friction of one axis, d(k) in V from ω(k) (rad/s) and u_a(k) (V).

    |ω| ≤ Ω_ω:   d = clip(u_a + k_s ω, d_s⁻, d_s⁺)                      stick
    ω > Ω_ω:     d = d_s⁺ e^(−ω/Ω₁⁺) + d_c⁺ (1 − e^(−ω/Ω₂⁺))           sliding, positive
    ω < −Ω_ω:    d = d_s⁻ e^(−ω/Ω₁⁻) + d_c⁻ (1 − e^(−ω/Ω₂⁻))           sliding, negative

k_s is the stick-branch momentum gain of :func:`stick_gain` (0 reads eq. 7 literally;
see :mod:`postproc.drive.model` for why Karnopp's reading is the default).

**Pre-sliding** (optional, ``friction.presliding_um`` of the machine file; absent: the rigid
stick above, bit for bit). A real drive's stick is not rigid: under a load below the
break-away level the table creeps elastically (LuGre's bristles, Maxwell-slip's elements),
by the pre-sliding travel at the static level. The model reads the stick band as a
quasi-static elasto-plastic spring of stiffness k (V per mm of table travel): the bristle
mode (hundreds of Hz) settles within a period, so the table sits where the spring holds the
drive signal the stick band balances, z = clip(u_a)/k (mm), and :func:`creep` moves it by
the change of z while the drive sticks. Sliding, z = d/k (the bristles at their steady
deflection) and it moves nothing. Under the held drive signal of a rest the integrator then closes the
stop error through the spring instead of winding up against a rigid stick.

The law is written here once in each of the forms the code needs:

* scalar, on plain floats, for the per-sample loops — :func:`stribeck_scalar`,
  :func:`sliding_scalar`, :func:`stribeck_level`; ``@jitable``, so the Python loops of
  the virtual CNC call them as they are and the numba kernels compile them in;
* its derivative, :func:`stribeck_derivatives` (d, ∂d/∂ω, ∂d/∂u_a), the coefficients
  of the optimiser's tangent-linear model;
* vectorised over arrays — :func:`stribeck`, :func:`sliding_friction`,
  :func:`sliding_branch` — for the baselines, the identification and the tests.

The scalar functions take the parameters as the flat tuple (or (11,) array) of
:func:`friction_tuple`.
"""

from __future__ import annotations

import math

import numpy as np

from postproc.drive._numba import jitable
from postproc.config import StribeckParams


#: Length of :func:`friction_tuple`.
N_FRICTION = 11


def friction_tuple(p: StribeckParams, stick_gain_V_s_per_rad: float = 0.0) -> tuple[float, ...]:
    """(d_s⁺, d_s⁻, d_c⁺, d_c⁻, Ω_ω, Ω₁⁺, Ω₁⁻, Ω₂⁺, Ω₂⁻, k_stick, k_presliding) of eq. (7).

    ``k_stick`` (V per rad/s) is the stick-branch momentum gain of :func:`stick_gain`:
    0 reads eq. (7) literally. ``k_presliding`` (V per mm of table travel) is the
    pre-sliding stiffness of :func:`creep` (``p.presliding_V_per_mm``): 0 is the rigid stick.
    """
    return (p.ds_pos_V, p.ds_neg_V, p.dc_pos_V, p.dc_neg_V, p.omega_zero_rad_s,
            p.omega1_pos_rad_s, p.omega1_neg_rad_s, p.omega2_pos_rad_s, p.omega2_neg_rad_s,
            float(stick_gain_V_s_per_rad), float(p.presliding_V_per_mm))


def stick_gain(Ad: np.ndarray, Bd: np.ndarray, stick: str) -> float:
    """Momentum gain k_s (V per rad/s) of the stick branch over one step of (Ad, Bd).

    With d = u_a + k_s ω the velocity row of eq. (2), ω' = A_d[1,1] ω + B_d[1](u_a − d),
    gives ω' = 0: the friction that holds a sticking drive still. 0 for ``stick: paper``.
    """
    return float(Ad[1, 1] / Bd[1]) if stick == "karnopp" else 0.0


# --------------------------------------------------------------------------- scalar form
@jitable
def sticking(w: float, fp) -> bool:
    """Whether ω (rad/s) is inside the zero-velocity band |ω| ≤ Ω_ω of eq. (7)."""
    return (-fp[4] <= w) & (w <= fp[4])      # no short circuit: one branch-free test


@jitable
def sliding_scalar(w: float, fp) -> float:
    """Eq. (7)'s sliding branch at ω (rad/s), signed, V; ω ≥ 0 takes the positive one."""
    if w >= 0.0:
        return fp[0] * math.exp(-w / fp[5]) + fp[2] * (1.0 - math.exp(-w / fp[7]))
    return fp[1] * math.exp(-w / fp[6]) + fp[3] * (1.0 - math.exp(-w / fp[8]))


@jitable
def stribeck_level(w: float, fp) -> float:
    """|g(ω)|: magnitude of eq. (7)'s sliding branch at ω ≠ 0, the LuGre Stribeck curve (V)."""
    g = sliding_scalar(w, fp)
    return g if w >= 0.0 else -g


@jitable
def stribeck_scalar(w: float, ua: float, fp) -> float:
    """Eq. (7) for one sample: friction d in V from ω (rad/s) and u_a (V)."""
    if sticking(w, fp):
        # stiction: friction balances the drive (and, with k_s, the step's momentum)
        # up to the break-away levels
        ua = ua + fp[9] * w
        return fp[1] if ua <= fp[1] else (fp[0] if ua >= fp[0] else ua)
    return sliding_scalar(w, fp)


@jitable
def stribeck_derivatives(w: float, ua: float, fp) -> tuple[float, float, float]:
    """Eq. (7) and its partial derivatives: (d, ∂d/∂ω, ∂d/∂u_a), V, V·s/rad, 1.

    The coefficients of the optimiser's tangent-linear model; d equals
    :func:`stribeck_scalar` exactly. On a branch boundary the derivative of the branch
    that was evaluated is returned.
    """
    ds_p, ds_n, ks = fp[0], fp[1], fp[9]
    if sticking(w, fp):
        ua = ua + ks * w
        if ua <= ds_n:
            return ds_n, 0.0, 0.0
        if ua >= ds_p:
            return ds_p, 0.0, 0.0
        return ua, ks, 1.0
    if w >= 0.0:
        dc, w1, w2 = fp[2], fp[5], fp[7]
        ds = ds_p
    else:
        dc, w1, w2 = fp[3], fp[6], fp[8]
        ds = ds_n
    e1 = math.exp(-w / w1)
    e2 = math.exp(-w / w2)
    return ds * e1 + dc * (1.0 - e2), -ds * e1 / w1 + dc * e2 / w2, 0.0


@jitable
def presliding(fp) -> bool:
    """Whether the stick band has a pre-sliding spring (k > 0, :func:`creep`)."""
    return fp[10] > 0.0


@jitable
def creep(w: float, ua: float, d: float, z: float, fp) -> tuple[float, float, float, float]:
    """Pre-sliding over one period: ΔP, z' (mm) and the tangent ∂z'/∂u_a, ∂z'/∂d (1/(V/mm)).

    k = ``fp[10]`` (V/mm, > 0: call only when :func:`presliding`). While the stick branch
    holds the drive (|ω| ≤ Ω_ω and u_a + k_s ω inside the static levels) the spring holds
    the static balance, z' = clip(u_a, d_s⁻, d_s⁺)/k, and the table moves with it,
    ΔP = z' − z; Karnopp's momentum term k_s ω (the impulse that stops the drive within the
    period) is no load on the spring. Sliding, or slipping at the static level inside the
    band, z' = d/k (the bristles at their steady deflection) and ΔP = 0.
    """
    inv_k = 1.0 / fp[10]
    if sticking(w, fp):
        held = ua + fp[9] * w
        if fp[1] < held < fp[0]:
            # stuck (the stick branch holds the drive): the spring takes the static balance
            zn = (fp[1] if ua <= fp[1] else (fp[0] if ua >= fp[0] else ua)) * inv_k
            return zn - z, zn, (inv_k if fp[1] < ua < fp[0] else 0.0), 0.0
    # sliding, or slipping at the static level inside the band
    return 0.0, d * inv_k, 0.0, inv_k


# --------------------------------------------------------------------------- vector form
def sliding_branch(omega_rad_s: np.ndarray, ds_V, dc_V, omega1_rad_s, omega2_rad_s) -> np.ndarray:
    """One sliding branch of eq. (7), d_s e^(−ω/Ω₁) + d_c (1 − e^(−ω/Ω₂)), vectorised, V.

    The parameters may be floats or arrays that broadcast with ω (the identification
    fits them in magnitudes, ω > 0).
    """
    return ds_V * np.exp(-omega_rad_s / omega1_rad_s) + dc_V * (
        1.0 - np.exp(-omega_rad_s / omega2_rad_s))


def sliding_friction(omega_rad_s: np.ndarray, p: StribeckParams) -> np.ndarray:
    """The sliding branches of eq. (7) at ω (no zero-velocity band), (N,) V.

    ω ≥ 0 takes the positive branch (d_s⁺ at ω = 0), ω < 0 the negative one.
    """
    w = np.asarray(omega_rad_s, dtype=float)
    pos = sliding_branch(w, p.ds_pos_V, p.dc_pos_V, p.omega1_pos_rad_s, p.omega2_pos_rad_s)
    neg = sliding_branch(w, p.ds_neg_V, p.dc_neg_V, p.omega1_neg_rad_s, p.omega2_neg_rad_s)
    return np.where(w >= 0, pos, neg)


def stribeck(omega_rad_s: np.ndarray, u_a_V: np.ndarray, p: StribeckParams,
             stick_gain_V_s_per_rad: float = 0.0) -> np.ndarray:
    """Friction of eq. (7), vectorised.

    Parameters
    ----------
    omega_rad_s : (N,) array
        Screw angular velocity ω(k).
    u_a_V : (N,) array
        Total control signal u_a(k) = u(k) + u_c(k).
    p : StribeckParams
    stick_gain_V_s_per_rad : float
        k_s of :func:`stick_gain`; 0 reads the stick branch literally.

    Returns
    -------
    (N,) ndarray
        d(k) in V. Inside the zero-velocity band |ω| ≤ Ω_ω the friction balances
        the applied signal (plus k_s ω) up to the static levels [d_s⁻, d_s⁺]
        (stiction); outside it follows the asymmetric Stribeck branches.
    """
    w = np.asarray(omega_rad_s, dtype=float)
    u = np.asarray(u_a_V, dtype=float)
    stick = np.abs(w) <= p.omega_zero_rad_s
    d_stick = np.clip(u + stick_gain_V_s_per_rad * w, p.ds_neg_V, p.ds_pos_V)
    return np.where(stick, d_stick, sliding_friction(w, p))
