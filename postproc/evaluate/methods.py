"""Evaluation: run compensation methods on the virtual CNC and report the errors.

A *method* knows the machine file (the model the optimiser uses) and plans the
compensation of one run (:class:`MethodPlan`): either a feedforward sequence u_c(k)
computed before the run (``nmpfp``, ``coulomb``), or online compensators stepped
inside the control loop at the controller's period with what the board sees
(``tefc``, ``lfc``), or both. ``none`` is the bare P-PI controller (the paper's
Table 2, first row). Each plan is run on the plant (:mod:`postproc.plant`; the
nominal model when none is given) and summarised as per-axis maximum and rms
tracking error and the 3D contour error.

Robustness sweeps (Section 4.2) scale what the *methods* believe (J and B together,
or the friction levels) while the plant stays the same.

The methods form one explicit registry, :data:`METHODS`: a name, the label of its row
in the report (the paper's Table 2) and the function that plans it. A new method is one
function and one line there.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from postproc.canon import Reference
from postproc.errors import InputError
from postproc.config import NOMINAL, Machine, Plant, replace_axis
from postproc.evaluate import baselines
from postproc.evaluate.metrics import AXES, contour_error_mm
from postproc.evaluate.report import MethodErrors, Report, Sweep
from postproc.plant.simulator import OnlineCompensator, PlantResponse, simulate


@dataclass(frozen=True)
class MethodPlan:
    """What a method contributes to one run.

    Attributes
    ----------
    u_c_V : (N, 3) array
        Feedforward added to the control signal (zeros for a purely online method).
    online : tuple of 3 compensators (or None per axis), or None
        Stepped inside the loop: ``step(R_mm, P_meas_mm) -> u_c_V``.
    stats : dict
        JSON-serialisable notes (solver statistics, parameters).
    """

    u_c_V: np.ndarray
    online: tuple[OnlineCompensator | None, ...] | None = None
    stats: dict[str, Any] = field(default_factory=dict)

    @property
    def kind(self) -> str:
        return "online" if self.online is not None else "feedforward"


#: How a method plans a run: (reference, machine it believes) -> plan of the run.
Planner = Callable[[Reference, Machine], MethodPlan]


@dataclass(frozen=True)
class Method:
    """A method of the registry: its report label and its planner.

    Calling it plans a run: ``METHODS["coulomb"](reference, machine) -> MethodPlan``.
    """

    label: str
    plan: Planner

    def __call__(self, reference: Reference, machine: Machine) -> MethodPlan:
        return self.plan(reference, machine)


def _none(reference: Reference, machine: Machine) -> MethodPlan:
    return MethodPlan(np.zeros((len(reference), 3)))


def _coulomb(reference: Reference, machine: Machine) -> MethodPlan:
    return MethodPlan(baselines.coulomb(reference, machine))


def _tefc(reference: Reference, machine: Machine) -> MethodPlan:
    p = baselines.TefcParams()
    comps = tuple(baselines.Tefc(a, machine.sample_period_s, float(reference.position_mm[0, j]), p)
                  for j, a in enumerate(machine.axes))
    return MethodPlan(np.zeros((len(reference), 3)), comps, {"e_full_mm": p.e_full_mm})


def _lfc(reference: Reference, machine: Machine) -> MethodPlan:
    p = baselines.LfcParams()
    comps = tuple(baselines.Lfc(a, machine.sample_period_s, float(reference.position_mm[0, j]), p)
                  for j, a in enumerate(machine.axes))
    return MethodPlan(np.zeros((len(reference), 3)), comps,
                      {"presliding_mm": p.presliding_mm, "damping_ratio": p.damping_ratio,
                       "sigma0_V_per_rad": {a: c.sigma0_V_per_rad for a, c in zip(AXES, comps)}})


def _nmpfp_with(solver: str | None) -> Planner:
    """``solver`` None: the main job's default back end."""
    def method(reference: Reference, machine: Machine) -> MethodPlan:
        # Lazy: the optimiser (and cvxpy) load only when an NMPFP method is asked for.
        from postproc.nmpfp.compensate import compensate
        comp = (compensate(reference, machine) if solver is None
                else compensate(reference, machine, solver=solver))
        return MethodPlan(np.asarray(comp.u_c_V, dtype=float), stats=dict(comp.stats))
    return method


#: The registry: name -> Method. The main job's report uses "none" and "nmpfp" too.
METHODS: dict[str, Method] = {
    "none": Method("P-PI", _none),
    "coulomb": Method("P-PI + Coulomb", _coulomb),
    "tefc": Method("P-PI + TEFC", _tefc),
    "lfc": Method("P-PI + LFC", _lfc),
    "nmpfp": Method("P-PI + NMPFP", _nmpfp_with(None)),
    # the paper's NLP: minutes per second of motion
    "nmpfp-nlp": Method("P-PI + NMPFP (NLP)", _nmpfp_with("trust-constr")),
}


def label(name: str) -> str:
    """The report's row label of method ``name`` (Table 2 style)."""
    m = METHODS.get(name)
    return m.label if m is not None else f"P-PI + {name}"

#: Sweep parameters: what the methods believe, scaled; the plant is unchanged.
SWEEPS = ("friction", "inertia")


def parse_methods(text: str) -> tuple[str, ...]:
    """Split a ``--methods`` value, rejecting unknown names."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise InputError("--methods: give at least one method")
    for n in names:
        if n not in METHODS:
            raise InputError(f"--methods: unknown method {n!r}; known: {', '.join(METHODS)}")
    return names


def parse_sweep(text: str) -> tuple[str, tuple[float, ...]]:
    """``friction=0.9,1.0,1.1`` -> ("friction", (0.9, 1.0, 1.1))."""
    name, sep, values = text.partition("=")
    name = name.strip()
    if not sep or name not in SWEEPS:
        raise InputError(f"--sweep: expected NAME=v1,v2,... with NAME one of "
                         f"{', '.join(SWEEPS)} (got {text!r})")
    try:
        vals = tuple(float(v) for v in values.split(",") if v.strip())
    except ValueError:
        raise InputError(f"--sweep {name}: values must be numbers (got {values!r})") from None
    if not vals or any(not (0.0 < v < 10.0) for v in vals):
        raise InputError(f"--sweep {name}: give scale factors between 0 and 10 (got {values!r})")
    return name, vals


def believed_machine(machine: Machine, sweep: str, factor: float) -> Machine:
    """The machine file as a method believes it: J and B, or the friction levels, scaled.

    Section 4.2 of the paper: 90 %, 100 %, 110 % of J and B (together), or of the friction.
    """
    for a in machine.axes:
        if sweep == "friction":
            a2 = replace(a, friction=a.friction.scaled(factor))
        else:
            a2 = replace(a, servo=replace(a.servo, J_kg_m2=a.servo.J_kg_m2 * factor,
                                          B_kg_m2_per_s=a.servo.B_kg_m2_per_s * factor))
        machine = replace_axis(machine, a2)
    return machine


@dataclass(frozen=True)
class Run:
    """One method on the plant: its plan and the plant's response (for figures)."""

    plan: MethodPlan
    response: PlantResponse
    contour_um: np.ndarray      # (N,)


def run_method(name: str, reference: Reference, machine: Machine, plant: Plant,
               believed: Machine | None = None) -> Run:
    """Plan method ``name`` with the machine it believes and run it on the plant."""
    plan = METHODS[name](reference, believed if believed is not None else machine)
    resp = simulate(reference, machine, plant, plan.u_c_V, plan.online)
    contour = contour_error_mm(reference.position_mm, resp.position_mm) * 1e3
    return Run(plan, resp, contour)


def _summary(reference: Reference, run: Run) -> MethodErrors:
    return MethodErrors.measure(reference.position_mm, run.response.position_mm,
                                run.response.error_um, run.plan.kind, run.plan.stats)


def evaluate(reference: Reference, machine: Machine, methods: tuple[str, ...],
             plant: Plant = NOMINAL, sweeps: Sequence[tuple[str, tuple[float, ...]]] = (),
             runs: dict[str, Run] | None = None,
             sweep_runs: dict[tuple[str, float, str], Run] | None = None) -> Report:
    """Run each method on the plant and summarise its errors.

    Parameters
    ----------
    reference : Reference
    machine : Machine
        The machine file: the controller, and what the methods know.
    methods : tuple of str
        Names from :data:`METHODS`.
    plant : Plant
        The machine as simulated; nominal by default.
    sweeps : sequence of (name, factors)
        Robustness sweeps, see :func:`believed_machine`.
    runs : dict, optional
        Filled with name -> :class:`Run` of the unswept runs (for figures).
    sweep_runs : dict, optional
        Filled with (sweep, factor, name) -> :class:`Run`.

    Returns
    -------
    Report
        The errors (JSON schema in :mod:`postproc.evaluate.report`).
    """
    results = {}
    for name in methods:
        run = run_method(name, reference, machine, plant)
        if runs is not None:
            runs[name] = run
        results[name] = _summary(reference, run)
    blocks = []
    for sweep, factors in sweeps:
        block = {}
        for f in factors:
            believed = believed_machine(machine, sweep, f)
            entry = {}
            for name in methods:
                run = run_method(name, reference, machine, plant, believed)
                if sweep_runs is not None:
                    sweep_runs[(sweep, f, name)] = run
                entry[name] = _summary(reference, run)
            block[f"{f:g}"] = entry
        blocks.append(Sweep(sweep, block))
    return Report(input=Path(reference.source).name, machine=machine.name, plant=plant.name,
                  plant_description=plant.describe(),
                  duration_s=round(float(reference.t_s[-1]), 6), samples=len(reference),
                  methods=results, sweeps=tuple(blocks))


# Controllers' own mechanisms (postproc.writers): NMPFP as TwinCAT's velocity-keyed lists
# keep it, and Sinumerik's pulse at the velocity zero crossings, fitted on circle tests.
def _controller(signal: Callable[[Reference, Machine], tuple[np.ndarray, dict]]) -> Planner:
    def method(reference: Reference, machine: Machine) -> MethodPlan:
        u_c, stats = signal(reference, machine)
        return MethodPlan(u_c, stats=stats)
    return method


def _register_controllers() -> None:
    from postproc.writers import sinumerik_pulse, twincat
    METHODS["twincat"] = Method("P-PI + NMPFP TwinCAT list", _controller(twincat.evaluation_signal))
    METHODS["sinumerik"] = Method("P-PI + Sinumerik pulse",
                                  _controller(sinumerik_pulse.evaluation_signal))


_register_controllers()
