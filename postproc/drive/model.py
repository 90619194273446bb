"""The feed-drive model of the paper, Section 2: eqs. (1)-(6), (8)-(10) and the incremental model (15).

One axis is a rigid-body drive (1), discretised with a zero-order hold (2), under a
P-PI cascade with velocity feedforward (3)-(5). Its closed loop (6) has the state

    x(k) = [P(k), ω(k), q(k-1), R(k-1)]        (mm, rad/s, V, mm)

and is driven by the reference R(k) (mm), the compensation u_c(k) (V) and the
Stribeck friction d(k) (V, eq. 7), which depends on ω(k) and on the total control
signal u_a(k) = F·x(k) + g_R·R(k) + u_c(k) (eq. 8).

**The stick branch in discrete time.** Read literally, eq. (7) sets d = u_a while
|ω| ≤ Ω_ω: the net drive force is zero, so a drive that enters the band with some
speed keeps coasting (slowed only by B) — on Z (r_g = 6.37 mm/rad, B/J = 0.26 /s) up to
1.27 mm/s for seconds, which no stuck ball screw does. An optimiser built on that reading
learns to exploit the coasting (it pushed Z *with* +1.09 V while the reference still
moved the other way) and the compensation fails on any real-like plant: Z's max error
on the LuGre plant became 59 µm, worse than without compensation (54 µm). The default
``stick: karnopp`` reads the branch as a stick constraint (Karnopp's model): inside the
band the friction balances the applied signal *and the momentum of the step*,
d = clip(u_a + k_s ω, d_s⁻, d_s⁺) with k_s = A_d[1,1] / B_d[1], so a sticking drive stops
within one sample unless the static level is exceeded. At rest (ω = 0) this is eq. (7)
exactly; ``stick: paper`` in the machine file selects the literal reading.

The *step contract* shared by this model, the virtual CNC and the optimiser::

    u_a = F @ x + g_R * R_k + u_c_k                 # eq. (8)
    d   = stribeck(ω, u_a)                           # eq. (7)
    x'  = A @ x + B * R_k + D * (u_c_k - d)          # eq. (6)

is written once in :mod:`postproc.drive.step`, eq. (7) in :mod:`postproc.drive.friction`;
this module builds the matrices and runs the step over a reference with typed inputs
and outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from postproc.canon import Reference
from postproc.drive import step
from postproc.drive.friction import friction_tuple, stick_gain
from postproc.config import AxisConfig, Machine, StribeckParams


@dataclass(frozen=True)
class AxisModel:
    """The discrete closed-loop model of one axis.

    Attributes
    ----------
    name : str
        Axis name.
    Ts_s : float
        Sampling period.
    rg_mm_per_rad : float
        Lead-screw gain, to turn ω into table speed.
    Ac, Bc : (2, 2), (2,)
        Continuous plant of eq. (1), input in V.
    Ad, Bd : (2, 2), (2,)
        ZOH discretisation of eq. (2).
    Ki : float
        Discrete integral gain K_v·T_s/T_v of eq. (3).
    A, B, D : (4, 4), (4,), (4,)
        Closed loop of eq. (6).
    F : (4,)
        Row of eq. (8) giving the control signal from the state.
    g_R : float
        Gain of R(k) in eq. (8): (K_v + K_i)(K_f/(T_s r_g) + K_p).
    A_inc, B_inc, D1, D2 : (5, 5), (5,), (5,), (5,)
        Incremental model of eq. (15), state [P, ω, q(k-1), R(k-1), u_c(k)].
    friction : StribeckParams
        Eq. (7).
    """

    name: str
    Ts_s: float
    rg_mm_per_rad: float
    Ac: np.ndarray
    Bc: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    Ki: float
    A: np.ndarray
    B: np.ndarray
    D: np.ndarray
    F: np.ndarray
    g_R: float
    A_inc: np.ndarray
    B_inc: np.ndarray
    D1: np.ndarray
    D2: np.ndarray
    friction: StribeckParams

    @property
    def friction_tuple(self) -> tuple[float, ...]:
        """Eq. (7)'s parameters and the stick gain as the flat tuple the kernels take."""
        return friction_tuple(self.friction, stick_gain(self.Ad, self.Bd, self.friction.stick))

    @property
    def packed(self) -> np.ndarray:
        """The (6, 4) closed loop the kernels take (:func:`postproc.drive.step.pack_matrices`)."""
        return step.pack_matrices(self.A, self.B, self.D, self.F, self.g_R)


def zoh(Ac: np.ndarray, Bc: np.ndarray, Ts_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation, eq. (2), via one matrix exponential.

    Parameters
    ----------
    Ac : (n, n) ndarray
    Bc : (n,) ndarray
    Ts_s : float

    Returns
    -------
    Ad : (n, n) ndarray
        e^{Ac Ts}.
    Bd : (n,) ndarray
        ∫_0^Ts e^{Ac τ} dτ Bc.
    """
    n = Ac.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = Ac
    M[:n, n] = Bc
    E = scipy.linalg.expm(M * Ts_s)
    return E[:n, :n].copy(), E[:n, n].copy()


def axis_model(axis: AxisConfig, Ts_s: float, *, inertia_scale: float = 1.0,
               damping_scale: float = 1.0, friction_scale: float = 1.0) -> AxisModel:
    """Build the discrete closed-loop model of one axis from its machine-file entry.

    Parameters
    ----------
    axis : AxisConfig
        Servo, controller and friction parameters (Table 1).
    Ts_s : float
        Sampling period.
    inertia_scale, damping_scale, friction_scale : float
        Multiply J, B and the friction levels (robustness studies, Section 4.2).

    Returns
    -------
    AxisModel
    """
    s, c = axis.servo, axis.controller
    J = s.J_kg_m2 * inertia_scale
    Bv = s.B_kg_m2_per_s * damping_scale
    rg = s.rg_mm_per_rad
    # eq. (1)
    Ac = np.array([[0.0, rg], [0.0, -Bv / J]])
    Bc = np.array([0.0, s.Ka_A_per_V * s.Kt_Nm_per_A / J])
    Ad, Bd = zoh(Ac, Bc, Ts_s)                                   # eq. (2)
    Kp, Kv, Kf = c.Kp_rad_per_mm_s, c.Kv_V_s_per_rad, c.Kf
    Ki = Kv * Ts_s / c.Tv_s                                      # eq. (3)
    kff = Kf / (Ts_s * rg)                                       # feedforward, eq. (4)
    Kvi = Kv + Ki
    # eq. (6)
    A = np.zeros((4, 4))
    A[0:2, 0:2] = Ad - np.outer(Bd, Kvi * np.array([Kp, 1.0]))
    A[0:2, 2] = Bd
    A[0:2, 3] = -kff * Kvi * Bd
    A[2, :] = [-Kp * Ki, -Ki, 1.0, -Ki * kff]
    g_R = Kvi * (kff + Kp)                                       # eq. (8)
    B = np.concatenate([g_R * Bd, [Ki * (kff + Kp), 1.0]])
    D = np.concatenate([Bd, [0.0, 0.0]])
    F = np.array([-Kp * Kvi, -Kvi, 1.0, -Kvi * kff])             # eq. (8)
    # eq. (15): u_c(k) joins the state; Δu_c and d enter separately.
    A_inc = np.zeros((5, 5))
    A_inc[:4, :4] = A
    A_inc[:4, 4] = D
    A_inc[4, 4] = 1.0
    B_inc = np.concatenate([B, [0.0]])
    D1 = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    D2 = np.concatenate([-Bd, [0.0, 0.0, 0.0]])
    return AxisModel(name=axis.name, Ts_s=Ts_s, rg_mm_per_rad=rg, Ac=Ac, Bc=Bc, Ad=Ad, Bd=Bd,
                     Ki=Ki, A=A, B=B, D=D, F=F, g_R=g_R, A_inc=A_inc, B_inc=B_inc, D1=D1, D2=D2,
                     friction=axis.friction.scaled(friction_scale))


def machine_models(machine: Machine) -> tuple[AxisModel, ...]:
    """The nominal model of every axis of ``machine`` (X, Y, Z)."""
    return tuple(axis_model(a, machine.sample_period_s) for a in machine.axes)


@dataclass(frozen=True)
class AxisResponse:
    """Closed-loop response of one axis to R(k), all arrays (N,).

    ``position_mm[k]`` is P(k), the position at the sample where R(k) is commanded,
    so the tracking error is ``R - position_mm``.
    """

    position_mm: np.ndarray
    omega_rad_s: np.ndarray
    u_V: np.ndarray          # controller output u(k) (without u_c)
    friction_V: np.ndarray   # d(k)
    q_V: np.ndarray          # integrator state q(k)
    # with pre-sliding (friction.presliding_um), the bristle z(k+1) (mm) after each step
    # (postproc.drive.friction.creep); None for the rigid stick
    bristle_mm: np.ndarray | None = None


def initial_state(R0_mm: float) -> np.ndarray:
    """State [P, ω, q, R(-1)] of an axis at rest on the first reference point."""
    return np.array([R0_mm, 0.0, 0.0, R0_mm])


def simulate_axis(model: AxisModel, R_mm: np.ndarray, u_c_V: np.ndarray | None = None,
                  *, friction: bool = True, x0: np.ndarray | None = None) -> AxisResponse:
    """Closed-loop simulation of one axis, eqs. (6)-(8) (or (9) without friction).

    Parameters
    ----------
    model : AxisModel
    R_mm : (N,) array
        Reference positions R(k).
    u_c_V : (N,) array, optional
        Compensation u_c(k); zero when omitted.
    friction : bool
        False simulates the ideal friction-free system of eq. (9).
    x0 : (4,) or (5,) array, optional
        Initial state [P(0), ω(0), q(-1), R(-1)] (and the bristle z(0), mm, with
        pre-sliding; :func:`postproc.drive.step.at_rest_state` otherwise); at rest on R(0)
        by default.

    Returns
    -------
    AxisResponse
    """
    R, uc, x, fp = _axis_inputs(model, R_mm, u_c_V, friction, x0)
    z = np.empty(R.shape[0]) if step.state_width(fp) == 5 else None
    P, w, u, d, q = step.simulate(model.packed, fp, R, uc, x, z)
    return AxisResponse(position_mm=P, omega_rad_s=w, u_V=u, friction_V=d, q_V=q, bristle_mm=z)


def simulate_axis_position(model: AxisModel, R_mm: np.ndarray, u_c_V: np.ndarray | None = None,
                           *, friction: bool = True, x0: np.ndarray | None = None,
                           out: np.ndarray | None = None) -> np.ndarray:
    """``simulate_axis(...).position_mm``, bit for bit, without the rest of the response.

    One (N,) array where :func:`simulate_axis` makes five (and an (N,) of zeros without
    u_c): for the callers that keep the position only.

    Parameters
    ----------
    model, R_mm, u_c_V, friction, x0
        As in :func:`simulate_axis`.
    out : (N,) float64 contiguous array, optional, written
        Receives P(k); a new array if None.

    Returns
    -------
    (N,) ndarray
        P(k), mm.
    """
    R, uc, x, fp = _axis_inputs(model, R_mm, u_c_V, friction, x0)
    return step.simulate_position(model.packed, fp, R, uc, x, out)


def _axis_inputs(model: AxisModel, R_mm, u_c_V, friction: bool, x0):
    """(R, u_c or None, x0, friction tuple or None) of a run of :func:`simulate_axis`."""
    R = np.ascontiguousarray(R_mm, dtype=float)
    uc = None if u_c_V is None else np.ascontiguousarray(u_c_V, dtype=float)  # checked by step
    x = initial_state(R[0]) if x0 is None else np.asarray(x0, dtype=float)
    return R, uc, x, model.friction_tuple if friction else None


@dataclass(frozen=True)
class Response:
    """Closed-loop response of all axes, arrays (N, 3), columns X Y Z."""

    position_mm: np.ndarray
    omega_rad_s: np.ndarray
    u_V: np.ndarray
    friction_V: np.ndarray
    error_um: np.ndarray     # tracking error R - P


def simulate(reference: Reference, models: tuple[AxisModel, ...],
             u_c_V: np.ndarray | None = None, *, friction: bool = True) -> Response:
    """Simulate every axis of the nominal model on a reference.

    Parameters
    ----------
    reference : Reference
    models : tuple of 3 AxisModel
    u_c_V : (N, 3) array, optional
    friction : bool

    Returns
    -------
    Response
    """
    n = len(reference)
    out = {k: np.empty((n, 3)) for k in ("position_mm", "omega_rad_s", "u_V", "friction_V")}
    for j, m in enumerate(models):
        r = simulate_axis(m, reference.position_mm[:, j],
                          None if u_c_V is None else u_c_V[:, j], friction=friction)
        out["position_mm"][:, j] = r.position_mm
        out["omega_rad_s"][:, j] = r.omega_rad_s
        out["u_V"][:, j] = r.u_V
        out["friction_V"][:, j] = r.friction_V
    error_um = (reference.position_mm - out["position_mm"]) * 1e3
    return Response(error_um=error_um, **out)


def friction_induced_error(model: AxisModel, R_mm: np.ndarray,
                           u_c_V: np.ndarray | None = None) -> np.ndarray:
    """e_d(k) = P(k) - P*(k) of eq. (10), in mm, (N,)."""
    actual = simulate_axis(model, R_mm, u_c_V, friction=True)
    ideal = simulate_axis(model, R_mm, None, friction=False)
    return actual.position_mm - ideal.position_mm
