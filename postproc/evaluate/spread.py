"""The main job's spread: the predicted errors on a few plausible machines, not only the nominal.

NMPFP predicts its errors on the machine file's nominal model. A real machine differs: J, B
and the friction levels are known to ±10 % at best, and the table has a pre-sliding travel
(µm of elastic motion before it slides) the model does not have. So the main job also runs
the virtual CNC (:func:`postproc.plant.simulator.simulate`) with the computed u_c and with
none on a small, fixed set of plant scenarios, with exact sensors (no noise, no
quantisation: the spread is deterministic):

* four corners of J×{0.9, 1.1}, B×{0.9, 1.1}, friction levels×{0.9, 1.1}: the half
  fraction whose sign product is +1, so every pair of the three factors meets in all four
  combinations (an orthogonal array) at half the cost of the eight corners;
* LuGre friction (nominal J, B, friction) with ~0.5 µm and ~3 µm of pre-sliding table
  travel at the static level: σ0 = |d_s|·r_g / travel, |d_s| the mean of |d_s⁺| and
  |d_s⁻|, and σ1 = 2ζ·sqrt(σ0·J/(K_a K_t)) with ζ = 0.5, as in
  ``machines/plants/lugre_strict.yaml`` and ``lugre_presliding_0p5um.yaml``.

The scenarios are built here in code, from the machine, so they follow its axes; this is
their one home.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
from dataclasses import dataclass

import numpy as np

from postproc.canon import Compensation
from postproc.config import Machine, Plant, PlantAxis
from postproc.config.plant import LuGreParams
from postproc.evaluate.metrics import AXES
from postproc.evaluate.report import Spread, SpreadScenario
from postproc.plant.simulator import axis_disturbance_V, axis_max_error_um, check_run

#: (J scale, B scale, friction scale) of the corner scenarios (sign product +1).
CORNERS = ((1.1, 1.1, 1.1), (1.1, 0.9, 0.9), (0.9, 1.1, 0.9), (0.9, 0.9, 1.1))
#: Pre-sliding table travel at the static friction level of the LuGre scenarios, µm.
PRESLIDING_UM = (0.5, 3.0)
#: Damping ratio of the LuGre bristle mode.
BRISTLE_ZETA = 0.5
#: Sub-steps per period of the LuGre scenarios: the bristle mode (100-300 Hz on the mill)
#: stays resolved (h·ω_n < 0.4), at half the cost of the plant files' 10.
LUGRE_SUBSTEPS = 5


def _corner_name(J: float, B: float, f: float) -> str:
    return f"J×{J:g} B×{B:g} friction×{f:g}"


def _lugre_axis(machine: Machine, j: int, travel_um: float) -> PlantAxis:
    ax = machine.axes[j]
    s, fr = ax.servo, ax.friction
    ds_V = 0.5 * (abs(fr.ds_pos_V) + abs(fr.ds_neg_V))
    sigma0 = ds_V * s.rg_mm_per_rad / (travel_um * 1e-3)
    sigma1 = 2.0 * BRISTLE_ZETA * math.sqrt(sigma0 * s.J_kg_m2 / (s.Ka_A_per_V * s.Kt_Nm_per_A))
    return PlantAxis(friction_model="lugre", lugre=LuGreParams(sigma0, sigma1, 0.0))


def spread_plants(machine: Machine) -> tuple[Plant, ...]:
    """The plausible machines of the spread, in a fixed order.

    Parameters
    ----------
    machine : Machine
        The machine file; the LuGre scenarios' σ0, σ1 follow its friction and servo.

    Returns
    -------
    tuple of Plant
        The corners of :data:`CORNERS`, then one LuGre plant per :data:`PRESLIDING_UM`;
        exact sensors, ideal DAC, no disturbance. ``Plant.name`` names the scenario.
    """
    plants = [Plant(name=_corner_name(J, B, f),
                    axes=tuple(PlantAxis(inertia_scale=J, damping_scale=B, friction_scale=f)
                               for _ in AXES))
              for J, B, f in CORNERS]
    plants += [Plant(name=f"pre-sliding {t:g} µm", substeps=LUGRE_SUBSTEPS,
                     axes=tuple(_lugre_axis(machine, j, t) for j in range(len(AXES))))
               for t in PRESLIDING_UM]
    return tuple(plants)


def _max_um(error_um: np.ndarray) -> dict[str, float]:
    return {a: float(np.max(np.abs(error_um[:, j]))) for j, a in enumerate(AXES)}


def _runs(reference, machine: Machine, u_c_V: np.ndarray | None) -> list[tuple]:
    """The spread's runs with (or without) u_c: one per plant of :func:`spread_plants` and
    axis, each carrying that axis' (N,) columns only: a task sent to a worker is pickled
    whole, and the feeder thread of a process pool holds its last one."""
    plants = spread_plants(machine)
    for plant in plants:            # the same refusals as simulate's, before any task
        check_run(reference.sample_period_s, machine, plant)
    if u_c_V is not None and np.shape(u_c_V) != (len(reference), 3):
        raise ValueError(f"u_c_V has shape {np.shape(u_c_V)}, expected ({len(reference)}, 3)")
    return [(machine, plant, j, reference.position_mm[:, j],
             None if u_c_V is None else u_c_V[:, j], axis_disturbance_V(plant, j, reference.t_s))
            for plant in plants for j in range(len(AXES))]


def _gather(values: list) -> list[dict[str, float]]:
    """Per plant, its axes' max |R − P| (µm) from the runs of :func:`_runs`, in order."""
    vals = [v.result() if isinstance(v, cf.Future) else v for v in values]
    k = len(AXES)
    return [dict(zip(AXES, vals[i:i + k])) for i in range(0, len(vals), k)]


def _start(runs: list[tuple], executor: cf.Executor | None) -> list:
    if executor is None:
        return [axis_max_error_um(*r) for r in runs]
    return [executor.submit(axis_max_error_um, *r) for r in runs]


def spread_baseline(reference, machine: Machine, executor: cf.Executor | None = None) -> list:
    """Start the spread's runs without compensation, one per plant of :func:`spread_plants`
    and axis.

    They need no u_c, so the main job submits them before NMPFP: they keep busy the workers
    that NMPFP's last chunks leave idle. Pass the result to :func:`machine_spread` or
    :func:`start_spread`.

    Returns
    -------
    list
        Per plant and axis, a future of (or, without ``executor``, the) max |R − P|, µm.
    """
    return _start(_runs(reference, machine, None), executor)


def machine_spread(comp: Compensation, machine: Machine,
                   executor: cf.Executor | None = None, baseline: list | None = None) -> Spread:
    """Simulate the compensation on every plant of :func:`spread_plants`.

    Parameters
    ----------
    comp : Compensation
        The main job's result: its reference (N, 3) mm, u_c (N, 3) V and the nominal
        predicted error with u_c, (N, 3) µm.
    machine : Machine
    executor : concurrent.futures.Executor, optional
        Runs the simulations (one task per plant and axis), e.g. the main job's; None: in
        this process, in order. The result does not depend on it.
    baseline : list, optional
        :func:`spread_baseline` of ``comp.reference``, started earlier; computed here if None.

    Returns
    -------
    Spread
        Per scenario and axis the max |R − P| in µm without and with u_c, and per axis the
        nominal predicted max error.
    """
    return finish_spread(start_spread(comp, machine, executor, baseline))


@dataclass(frozen=True)
class SpreadRuns:
    """The spread's runs, started (:func:`start_spread`); :func:`finish_spread` awaits them."""

    plants: tuple
    none: list
    with_uc: list
    nominal_um: dict
    executor: cf.Executor | None


def start_spread(comp: Compensation, machine: Machine, executor: cf.Executor | None = None,
                 baseline: list | None = None) -> SpreadRuns:
    """Start :func:`machine_spread`'s runs; this process is free until :func:`finish_spread`
    (the main job writes its tables meanwhile). Same parameters as :func:`machine_spread`."""
    if baseline is None:
        baseline = spread_baseline(comp.reference, machine, executor)
    with_uc = _start(_runs(comp.reference, machine, comp.u_c_V), executor)
    return SpreadRuns(spread_plants(machine), baseline, with_uc, _max_um(comp.error_comp_um),
                      executor)


def finish_spread(runs: SpreadRuns) -> Spread:
    """The :class:`Spread` of runs started by :func:`start_spread`, once they are done."""
    with_uc, none = _gather(runs.with_uc), _gather(runs.none)
    if isinstance(runs.executor, cf.ProcessPoolExecutor):
        # its feeder thread keeps the last task it pickled (a run's two columns) until it
        # pickles another: a task of nothing lets them go before the report is made
        runs.executor.submit(int).result()
    scenarios = tuple(SpreadScenario(plant.name, n, u)
                      for plant, n, u in zip(runs.plants, none, with_uc))
    return Spread(nominal_um=runs.nominal_um, scenarios=scenarios)
