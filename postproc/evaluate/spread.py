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

import numpy as np

from postproc.canon import Compensation
from postproc.config import Machine, Plant, PlantAxis
from postproc.config.plant import LuGreParams
from postproc.evaluate.metrics import AXES
from postproc.evaluate.report import Spread, SpreadScenario
from postproc.plant.simulator import max_error_um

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


def _scenario_max_um(reference, machine: Machine, plant: Plant,
                     u_c_V: np.ndarray | None) -> dict[str, float]:
    """One simulation of the spread, reduced in the worker to its max |R − P| per axis
    (axis by axis: the run's full tables are never built)."""
    return dict(zip(AXES, (float(v) for v in max_error_um(reference, machine, plant, u_c_V))))


def spread_baseline(reference, machine: Machine, executor: cf.Executor | None = None) -> list:
    """Start the spread's runs without compensation, one per plant of :func:`spread_plants`.

    They need no u_c, so the main job submits them before NMPFP: they keep busy the workers
    that NMPFP's last chunks leave idle. Pass the result to :func:`machine_spread`.

    Returns
    -------
    list
        Per plant, a future of (or, without ``executor``, the) max |R − P| per axis, µm.
    """
    runs = [(reference, machine, plant, None) for plant in spread_plants(machine)]
    if executor is None:
        return [_scenario_max_um(*r) for r in runs]
    return [executor.submit(_scenario_max_um, *r) for r in runs]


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
        Runs the simulations, e.g. the main job's; None: in this process, in order. The
        result does not depend on it.
    baseline : list, optional
        :func:`spread_baseline` of ``comp.reference``, started earlier; computed here if None.

    Returns
    -------
    Spread
        Per scenario and axis the max |R − P| in µm without and with u_c, and per axis the
        nominal predicted max error.
    """
    plants = spread_plants(machine)
    if baseline is None:
        baseline = spread_baseline(comp.reference, machine, executor)
    runs = [(comp.reference, machine, plant, comp.u_c_V) for plant in plants]
    if executor is None:
        with_uc = [_scenario_max_um(*r) for r in runs]
    else:
        with_uc = [f.result() for f in [executor.submit(_scenario_max_um, *r) for r in runs]]
    none = [b.result() if isinstance(b, cf.Future) else b for b in baseline]
    scenarios = tuple(SpreadScenario(plant.name, n, u)
                      for plant, n, u in zip(plants, none, with_uc))
    return Spread(nominal_um=_max_um(comp.error_comp_um), scenarios=scenarios)
