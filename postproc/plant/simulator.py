"""The virtual CNC: a machine's controller driving a plant, all three axes.

    Reference R(k) ──P-PI (the machine file)──▶ u(k) ─┐
    method: feedforward u_c(k) or online compensator ─┴▶ DAC ──▶ plant (plant file) ──▶ P(k)
            ▲                                                         │
            └──────────── measured position (quantized, noisy) ◀──────┘

The controller and the compensation run at the machine's period with a zero-order
hold; the plant is integrated at ``plant.substeps`` sub-steps per period. The per-sample
loop lives in :mod:`postproc.plant.kernels` (compiled without an online compensator, the
Python reference loop with one); this module turns the typed machine and plant into its
flat parameter tuples.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

from postproc.canon import Reference
from postproc.errors import MachineFileError
from postproc.config import NOMINAL, AxisConfig, Machine, Plant, PlantAxis
from postproc.drive.friction import friction_tuple, stick_gain
from postproc.drive.model import axis_model, zoh
from postproc.drive.step import step_coefficients
from postproc.plant import kernels


class OnlineCompensator(Protocol):
    """A compensator stepped inside the control loop, seeing what the board sees."""

    def step(self, R_mm: float, P_meas_mm: float) -> float:
        """u_c(k) in V from the reference R(k) and the measured position P(k), both mm."""
        ...


@dataclass(frozen=True)
class PlantResponse:
    """Virtual-CNC run of all axes, arrays (N, 3), columns X Y Z, at the sample instants.

    Attributes
    ----------
    position_mm : table position (what the tool does)
    motor_mm : motor-side position r_g·θ
    omega_rad_s : screw speed
    u_V : controller output u(k)
    u_c_V : compensation applied (feedforward + online)
    u_a_V : DAC output
    friction_V : friction d, as an equivalent voltage
    measured_mm : fed-back position
    error_um : tracking error R − position, µm
    """

    position_mm: np.ndarray
    motor_mm: np.ndarray
    omega_rad_s: np.ndarray
    u_V: np.ndarray
    u_c_V: np.ndarray
    u_a_V: np.ndarray
    friction_V: np.ndarray
    measured_mm: np.ndarray
    error_um: np.ndarray


def axis_tuples(axis: AxisConfig, pa: PlantAxis, Ts_s: float, substeps: int
                ) -> tuple[tuple, tuple, tuple]:
    """Flat (ctrl, mech, fric) tuples of :func:`postproc.plant.kernels.run_axis` for one axis.

    The controller comes from the machine file (it is exactly known); the mechanics and
    friction from the machine file scaled by the plant's factors.
    """
    m = axis_model(axis, Ts_s)          # controller rows are those of the model: one step contract
    ctrl = (step_coefficients(m.packed), Ts_s * m.rg_mm_per_rad)
    s = axis.servo
    J = s.J_kg_m2 * pa.inertia_scale
    Bv = s.B_kg_m2_per_s * pa.damping_scale
    K = s.Ka_A_per_V * s.Kt_Nm_per_A
    rg = s.rg_mm_per_rad
    h = Ts_s / substeps
    Ad, Bd = zoh(np.array([[0.0, rg], [0.0, -Bv / J]]), np.array([0.0, K / J]), h)
    if substeps == 1 and pa.inertia_scale == 1.0 and pa.damping_scale == 1.0:
        Ad, Bd = m.Ad, m.Bd             # bit-identical to the model's eq. (2)
    kind = {"lugre": kernels.LUGRE, "maxwell_slip": kernels.MAXWELL_SLIP}.get(
        pa.friction_model, kernels.STRIBECK)
    mech = (kind, substeps, h, J, Bv, K, rg, float(Ad[0, 0]), float(Ad[0, 1]), float(Ad[1, 1]),
            float(Bd[0]), float(Bd[1]), 0.5 * pa.backlash_mm)
    friction = axis.friction.scaled(pa.friction_scale)
    # the stick rule of the model, applied per sub-step (its gain is the sub-step's)
    fp = friction_tuple(friction, stick_gain(Ad, Bd, friction.stick))
    ms = pa.maxwell_slip
    if ms is not None:
        return ctrl, mech, (fp, ms.stiffness_V_per_rad, ms.weight, ms.sigma1_V_s_per_rad,
                            ms.sigma2_V_s_per_rad)
    lg = pa.lugre
    sig = ((lg.sigma0_V_per_rad, lg.sigma1_V_s_per_rad, lg.sigma2_V_s_per_rad)
           if lg is not None else (0.0, 0.0, 0.0))
    fric = (fp, *sig)
    return ctrl, mech, fric


def disturbance_V(pa: PlantAxis, t_s: np.ndarray) -> np.ndarray:
    """Load disturbance of one axis at the sample times, (N,) V."""
    d = pa.disturbance
    if not d.active:
        return np.zeros(len(t_s))
    wave = np.sin(2 * np.pi * d.frequency_Hz * t_s) if d.frequency_Hz > 0 else np.ones(len(t_s))
    on = (t_s >= d.start_s) & (t_s < d.end_s)
    return np.where(on, d.mean_V + d.amplitude_V * wave, 0.0)


def noise_mm(plant: Plant, axis_index: int, n: int) -> np.ndarray:
    """Seeded Gaussian measurement noise of one axis, (n,) mm; the same seed gives the same run."""
    std = plant.axes[axis_index].noise_std_mm
    if std == 0.0:
        return np.zeros(n)
    return std * np.random.default_rng([plant.seed, axis_index]).standard_normal(n)


def simulate(reference: Reference, machine: Machine, plant: Plant = NOMINAL,
             u_c_V: np.ndarray | None = None,
             online: Sequence[OnlineCompensator | None] | None = None) -> PlantResponse:
    """Run the virtual CNC on a reference.

    Parameters
    ----------
    reference : Reference
        R(k), (N, 3) mm at the machine's period.
    machine : Machine
        Controller and nominal parameters.
    plant : Plant
        The real machine relative to ``machine``; nominal by default.
    u_c_V : (N, 3) array, optional
        Feedforward compensation computed before the run.
    online : sequence of 3 compensators (or None per axis), optional
        Stepped inside the loop at the control period.

    Returns
    -------
    PlantResponse
    """
    n = len(reference)
    out = {f: np.empty((n, 3)) for f in RESPONSE_FIELDS}
    for j, res in axis_runs(reference, machine, plant, u_c_V, online):
        for f, arr in zip(RESPONSE_FIELDS, res):
            out[f][:, j] = arr
        del res                         # before the next axis' outputs exist
    error_um = (reference.position_mm - out["position_mm"]) * 1e3
    return PlantResponse(error_um=error_um, **out)


def max_error_um(reference: Reference, machine: Machine, plant: Plant = NOMINAL,
                 u_c_V: np.ndarray | None = None) -> np.ndarray:
    """max |R − P| per axis of the run :func:`simulate` makes, (3,) µm.

    The same run, axis after axis (:func:`axis_max_error_um`), each reduced inside the
    compiled loop: none of its (N,) outputs is made, where :func:`simulate` keeps eight
    (N, 3) tables (a one-hour program at 1 kHz: 0.7 GB).
    """
    n = len(reference)
    check_run(reference.sample_period_s, machine, plant)
    if u_c_V is not None and np.shape(u_c_V) != (n, 3):
        raise ValueError(f"u_c_V has shape {np.shape(u_c_V)}, expected ({n}, 3)")
    uc = None if u_c_V is None else np.asarray(u_c_V, dtype=float)
    return np.array([axis_max_error_um(machine, plant, j, reference.position_mm[:, j],
                                       None if uc is None else uc[:, j],
                                       axis_disturbance_V(plant, j, reference.t_s))
                     for j in range(len(machine.axes))])


def axis_max_error_um(machine: Machine, plant: Plant, j: int, R_mm: np.ndarray,
                      u_c_V: np.ndarray | None = None,
                      disturbance_V: np.ndarray | None = None) -> float:
    """max |R − P| of one axis' run of the virtual CNC, µm (that axis of :func:`max_error_um`).

    It takes the axis' columns only, so that a task sent to another process carries
    (N,) arrays, not the whole reference and u_c.

    Parameters
    ----------
    machine : Machine
    plant : Plant
    j : int
        The axis (0, 1, 2 for X, Y, Z).
    R_mm : (N,) ndarray
        The axis' reference R(k), mm, at the machine's period.
    u_c_V : (N,) ndarray, optional
        Its feedforward compensation, V; none by default.
    disturbance_V : (N,) ndarray, optional
        Its load disturbance at the sample times (:func:`axis_disturbance_V`); None: none.

    Returns
    -------
    float
    """
    # reduced in the compiled loop: none of the run's eight (N,) outputs is made, nor zeros
    # for the inputs it lacks; max |e|·1e3 is max |e·1e3| bit for bit (rounding is monotonic)
    ctrl, mech, fric, meas, R, state0 = _axis_args(machine, plant, j, R_mm)
    noise = (noise_mm(plant, j, R.shape[0]) if plant.axes[j].noise_std_mm != 0.0 else None)
    return float(kernels.max_error_compiled(
        ctrl, mech, fric, meas, R, None if u_c_V is None else np.asarray(u_c_V, dtype=float),
        None if disturbance_V is None else np.asarray(disturbance_V, dtype=float), noise,
        state0) * 1e3)


#: The per-axis outputs of :func:`axis_runs`, in order (fields of :class:`PlantResponse`).
RESPONSE_FIELDS = ("position_mm", "motor_mm", "omega_rad_s", "u_V", "u_c_V", "u_a_V",
                   "friction_V", "measured_mm")


def axis_runs(reference: Reference, machine: Machine, plant: Plant = NOMINAL,
              u_c_V: np.ndarray | None = None,
              online: Sequence[OnlineCompensator | None] | None = None):
    """The virtual CNC's run, one axis at a time (the parameters of :func:`simulate`).

    Yields
    ------
    (int, tuple of (N,) ndarray)
        The axis index and its outputs in the order of :data:`RESPONSE_FIELDS`.
    """
    n = len(reference)
    check_run(reference.sample_period_s, machine, plant)
    if u_c_V is not None and np.shape(u_c_V) != (n, 3):
        raise ValueError(f"u_c_V has shape {np.shape(u_c_V)}, expected ({n}, 3)")
    for j in range(len(machine.axes)):
        # not bound to a name here: this axis' outputs are gone before the next axis runs
        yield j, _run_axis(machine, plant, j, reference.position_mm[:, j],
                           None if u_c_V is None else np.asarray(u_c_V, dtype=float)[:, j],
                           axis_disturbance_V(plant, j, reference.t_s),
                           None if online is None else online[j])


def check_run(sample_period_s: float, machine: Machine, plant: Plant) -> None:
    """Refuse a run the virtual CNC cannot make: a reference at another period than the
    machine's (ValueError), or a plant output delay it cannot resolve (MachineFileError)."""
    Ts = machine.sample_period_s
    if abs(sample_period_s - Ts) > 1e-12:
        raise ValueError(f"reference period {sample_period_s} s differs from the "
                         f"machine's {Ts} s")
    h = Ts / plant.substeps
    if plant.output_delay_s > Ts * (1 + 1e-9):
        raise MachineFileError(f"must be at most the machine's period {Ts:g} s", plant.source,
                               "plant.output_delay_s", plant.output_delay_s)
    if plant.output_delay_s > 0 and int(round(plant.output_delay_s / h)) == 0:
        raise MachineFileError(f"is below half a sub-step ({h:g} s): raise plant.substeps",
                               plant.source, "plant.output_delay_s", plant.output_delay_s)


def axis_disturbance_V(plant: Plant, j: int, t_s: np.ndarray) -> np.ndarray | None:
    """:func:`disturbance_V` of axis ``j``, or None where it has none (the kernel's zeros)."""
    pa = plant.axes[j]
    return disturbance_V(pa, t_s) if pa.disturbance.active else None


def _run_axis(machine: Machine, plant: Plant, j: int, R_mm: np.ndarray,
              u_c_V: np.ndarray | None, d_V: np.ndarray | None,
              comp: OnlineCompensator | None) -> tuple:
    """One axis' run (the kernel's outputs, :data:`RESPONSE_FIELDS`) from its (N,) columns;
    the run is checked by the caller (:func:`check_run`)."""
    ctrl, mech, fric, meas, R, state0 = _axis_args(machine, plant, j, R_mm)
    n = R.shape[0]
    uc = np.zeros(n) if u_c_V is None else np.ascontiguousarray(u_c_V, dtype=float)
    d = np.zeros(n) if d_V is None else np.ascontiguousarray(d_V, dtype=float)
    # an online compensator is Python, stepped in the Python loop; else the compiled one
    run = kernels.run_axis if comp is not None else kernels.run_axis_compiled
    return run(ctrl, mech, fric, meas, R, uc, d, noise_mm(plant, j, n), comp, state0)


def _axis_args(machine: Machine, plant: Plant, j: int, R_mm: np.ndarray) -> tuple:
    """(ctrl, mech, fric, meas, R, state0) of axis ``j``'s run (:func:`kernels.run_axis`):
    R contiguous, the state at rest on R(0)."""
    Ts = machine.sample_period_s
    h = Ts / plant.substeps
    n_delay = int(round(plant.output_delay_s / h))
    axis, pa = machine.axes[j], plant.axes[j]
    ctrl, mech, fric = axis_tuples(axis, pa, Ts, plant.substeps)
    lsb = 2.0 * pa.dac_limit_V / 2.0 ** pa.dac_bits if pa.dac_bits > 0 else 0.0
    meas = (pa.encoder_resolution_mm, pa.position_feedback == "table",
            plant.velocity_feedback == "encoder", pa.dac_limit_V, lsb, n_delay)
    R = np.ascontiguousarray(R_mm, dtype=float)
    r0 = float(R[0])
    z0 = ((0.0,) * len(pa.maxwell_slip.stiffness_V_per_rad)
          if pa.maxwell_slip is not None else 0.0)
    return ctrl, mech, fric, meas, R, (r0, 0.0, z0, r0)
