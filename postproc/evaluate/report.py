"""The one report of predicted or simulated errors, typed, and its JSON schema.

Both the main job (``none`` and ``nmpfp`` predicted on the nominal model) and
``postproc evaluate`` (any methods, on a plant) build a :class:`Report`; it is rendered
by :func:`postproc.evaluate.format.format_report` (Markdown or terminal text) and
stored by :meth:`Report.to_dict` as JSON (``<stem>.report.json``,
``<stem>.evaluate.json`` for ``evaluate`` on a G-code program)::

    {"input": "circle3d_ref.csv", "machine": "mill", "plant": "nominal",
     "plant_description": {...},            # evaluate: postproc.config.Plant.describe()
     "duration_s": 7.183, "samples": 7184,
     "methods": {"none": {"axes": {"X": {"max_tracking_error_um": ...,
                                         "rms_tracking_error_um": ...}, "Y": ..., "Z": ...},
                          "contour": {"max_um": ..., "rms_um": ...},
                          "kind": "feedforward" | "online", "stats": {...}}},   # evaluate
     "sweeps": {"friction": {"0.9": {"methods": {...}}, ...}},    # evaluate --sweep
     "compensation": {"X": {"max_abs_u_c_V": ..., "max_abs_du_c_V": ...}, ...},  # main job
     "solver": {...},                                                             # main job
     "spread": {"axes": {"X": {"nominal_nmpfp_max_um": ..., "worst_nmpfp_max_um": ...,
                               "worst_nmpfp_scenario": "J×1.1 B×0.9 friction×0.9",
                               "worst_none_max_um": ..., "worst_none_scenario": ...,
                               "worst_over_nominal": ..., "exceeds_2x_nominal": false}, ...},
                "scenarios": {"J×1.1 B×1.1 friction×1.1": {"none_max_um": {"X": ...},
                                                           "nmpfp_max_um": {...}}, ...}},
     "compute_time_s": {...}}                                                     # main job

Errors are in µm: per axis the maximum and rms tracking error e = R − P, and the
maximum and rms contour error ε (distance of the actual point to the path,
:func:`postproc.evaluate.metrics.contour_error_mm`). A missing value (NaN) is written
as JSON ``null`` (see :func:`postproc.outputs.json_text`).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from postproc.evaluate.metrics import (AXES, axis_metrics, contour_errors_of_tracking_um,
                                       contour_metrics, contour_summary)


@dataclass(frozen=True)
class AxisErrors:
    """Tracking error of one axis, µm."""

    max_um: float
    rms_um: float


@dataclass(frozen=True)
class MethodErrors:
    """The errors of one method on one run.

    Attributes
    ----------
    axes : mapping axis name -> AxisErrors
        In the order of :data:`AXES`.
    contour_max_um, contour_rms_um : float
        Contour error, µm.
    kind : str or None
        ``"feedforward"`` or ``"online"`` for an evaluated method; None in the main job.
    stats : mapping or None
        JSON-ready notes of the method (solver statistics, parameters); None in the main job.
    """

    axes: Mapping[str, AxisErrors]
    contour_max_um: float
    contour_rms_um: float
    kind: str | None = None
    stats: Mapping[str, Any] | None = None

    @classmethod
    def measure(cls, reference_mm: np.ndarray, actual_mm: np.ndarray, error_um: np.ndarray,
                kind: str | None = None,
                stats: Mapping[str, Any] | None = None) -> "MethodErrors":
        """Measure the errors of a run.

        Parameters
        ----------
        reference_mm : (N, 3) array
            The reference path R, mm.
        actual_mm : (N, 3) array
            The actual positions P, mm.
        error_um : (N, 3) array
            The tracking error R − P, µm (as the simulation computed it).
        kind, stats
            See the class attributes.
        """
        return cls.of_tracking(error_um, contour_metrics(reference_mm, actual_mm), kind, stats)

    @classmethod
    def of_tracking(cls, error_um: np.ndarray, contour: Mapping[str, float],
                    kind: str | None = None,
                    stats: Mapping[str, Any] | None = None) -> "MethodErrors":
        """The errors of a run from its tracking error (N, 3) µm and its contour error's
        :func:`~postproc.evaluate.metrics.contour_summary`."""
        ax = axis_metrics(error_um)
        return cls({a: AxisErrors(ax[a]["max_tracking_error_um"],
                                  ax[a]["rms_tracking_error_um"]) for a in AXES},
                   contour["max_um"], contour["rms_um"], kind, stats)

    def to_dict(self) -> dict[str, Any]:
        """The schema's ``methods.<name>`` block."""
        out: dict[str, Any] = {
            "axes": {a: {"max_tracking_error_um": e.max_um, "rms_tracking_error_um": e.rms_um}
                     for a, e in self.axes.items()},
            "contour": {"max_um": self.contour_max_um, "rms_um": self.contour_rms_um}}
        if self.kind is not None:
            out["kind"] = self.kind
        if self.stats is not None:
            out["stats"] = dict(self.stats)
        return out


@dataclass(frozen=True)
class Sweep:
    """A robustness sweep: what the methods believe, scaled; the plant unchanged.

    ``parameter`` is ``"friction"`` or ``"inertia"`` (J and B together); ``factors``
    maps each factor (as text, e.g. ``"0.9"``) to the methods' errors.
    """

    parameter: str
    factors: Mapping[str, Mapping[str, MethodErrors]]


@dataclass(frozen=True)
class SpreadScenario:
    """One plausible machine of the main job's spread: max |e| per axis, µm."""

    name: str
    none_um: Mapping[str, float]
    nmpfp_um: Mapping[str, float]


#: The spread's worst case is flagged beyond this multiple of the nominal prediction.
SPREAD_WARN_RATIO = 2.0


@dataclass(frozen=True)
class Spread:
    """The main job's predicted max errors over a spread of plausible machines.

    ``nominal_um`` is NMPFP's own prediction (nominal model, with u_c) per axis;
    ``scenarios`` the virtual-CNC runs of :mod:`postproc.evaluate.spread`.
    """

    nominal_um: Mapping[str, float]
    scenarios: tuple[SpreadScenario, ...]

    def worst(self, axis: str, method: str) -> tuple[float, str]:
        """(max error µm, scenario name) of the worst scenario of one axis and method.

        ``method`` is ``"none"`` or ``"nmpfp"``; the first scenario wins a tie.
        """
        vals = [(getattr(s, f"{method}_um")[axis], s.name) for s in self.scenarios]
        return max(vals, key=lambda v: v[0])

    def exceeds(self, axis: str) -> bool:
        """Whether the worst compensated error is beyond SPREAD_WARN_RATIO × the nominal."""
        return self.worst(axis, "nmpfp")[0] > SPREAD_WARN_RATIO * self.nominal_um[axis]

    def to_dict(self) -> dict[str, Any]:
        """The schema's ``spread`` block."""
        axes = {}
        for a in self.nominal_um:
            w_c, s_c = self.worst(a, "nmpfp")
            w_n, s_n = self.worst(a, "none")
            axes[a] = {"nominal_nmpfp_max_um": self.nominal_um[a],
                       "worst_nmpfp_max_um": w_c, "worst_nmpfp_scenario": s_c,
                       "worst_none_max_um": w_n, "worst_none_scenario": s_n,
                       "worst_over_nominal": (w_c / self.nominal_um[a]
                                              if self.nominal_um[a] > 0 else None),
                       "exceeds_2x_nominal": self.exceeds(a)}
        return {"axes": axes,
                "scenarios": {s.name: {"none_max_um": dict(s.none_um),
                                       "nmpfp_max_um": dict(s.nmpfp_um)}
                              for s in self.scenarios}}


@dataclass(frozen=True)
class Report:
    """The errors of some methods on one input. See the module docstring for the JSON."""

    input: str
    machine: str
    plant: str
    duration_s: float
    samples: int
    methods: Mapping[str, MethodErrors]
    plant_description: Mapping[str, Any] | None = None
    sweeps: tuple[Sweep, ...] = ()
    compensation: Mapping[str, Mapping[str, float]] | None = None
    solver: Mapping[str, Any] | None = None
    spread: Spread | None = None
    compute_time_s: Mapping[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready report (keys in the schema's order; absent parts left out)."""
        out: dict[str, Any] = {"input": self.input, "machine": self.machine,
                               "plant": self.plant}
        if self.plant_description is not None:
            out["plant_description"] = self.plant_description
        out.update({"duration_s": self.duration_s, "samples": self.samples,
                    "methods": {n: m.to_dict() for n, m in self.methods.items()}})
        if self.sweeps:
            out["sweeps"] = {s.parameter: {f: {"methods": {n: m.to_dict() for n, m in e.items()}}
                                           for f, e in s.factors.items()}
                             for s in self.sweeps}
        if self.compensation is not None:
            out["compensation"] = {a: dict(v) for a, v in self.compensation.items()}
        if self.solver is not None:
            out["solver"] = dict(self.solver)
        if self.spread is not None:
            out["spread"] = self.spread.to_dict()
        if self.compute_time_s:
            out["compute_time_s"] = dict(self.compute_time_s)
        return out


def preload() -> threading.Thread:
    """Import, in a background thread, what the main job's report and figure need.

    matplotlib (the figure) and scipy.spatial (the contour error) take most of a short
    part's fixed cost to import. The main job starts this while its process would only wait
    for the executor's workers, and only once they are all started: a process forked while
    another thread holds an import lock could not import that module.

    Returns
    -------
    threading.Thread
        Started, a daemon; importing a module it is importing waits for it.
    """
    def load() -> None:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401
        import scipy.spatial  # noqa: F401

    t = threading.Thread(target=load, name="postproc-preload", daemon=True)
    t.start()
    return t


def reduction_pct(before: float, after: float) -> float:
    """Reduction from ``before`` to ``after`` in percent (0 when before is 0)."""
    return 0.0 if before == 0 else 100.0 * (before - after) / before


def job_report(comp, machine, program_path: Path, spread: Spread | None = None) -> Report:
    """The main job's report of a :class:`postproc.canon.Compensation`.

    ``none`` and ``nmpfp`` are the errors NMPFP predicted on the machine's nominal model
    without and with u_c; ``compensation`` holds per axis max |u_c| and max |Δu_c| (V);
    ``solver`` the optimiser's statistics; ``spread`` (from
    :func:`postproc.evaluate.spread.machine_spread`) the max errors on plausible machines.
    """
    ref = comp.reference
    errors = {"none": comp.error_none_um, "nmpfp": comp.error_comp_um}
    # the actual positions R − e·1e-3 are projected chunk by chunk, never built as (N, 3)
    methods = {}
    for (name, err), c_um in zip(errors.items(),
                                 contour_errors_of_tracking_um(ref.position_mm, errors.values())):
        methods[name] = MethodErrors.of_tracking(err, contour_summary(c_um))
        del c_um                        # before the next one is made
    def max_abs_du(j: int) -> float:
        # per column: the (N, 3) table of differences would be 89 MB on a one-hour program
        u = comp.u_c_V[:, j]
        return float(np.max(np.abs(np.diff(u)))) if len(u) > 1 else 0.0

    return Report(
        input=Path(program_path).name, machine=machine.name, plant="nominal",
        duration_s=round(float(ref.t_s[-1]), 6), samples=len(ref), methods=methods,
        compensation={a: {"max_abs_u_c_V": float(np.max(np.abs(comp.u_c_V[:, j]))),
                          "max_abs_du_c_V": max_abs_du(j)}
                      for j, a in enumerate(AXES)},
        solver=dict(comp.stats), spread=spread)
