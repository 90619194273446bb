"""What ``postproc identify`` writes: the identified machine file, a JSON report, a table.

The machine file is the given one with, per identified axis, ``servo.J_kg_m2``,
``servo.B_kg_m2_per_s`` and the eight Stribeck values of ``friction`` replaced
(``omega_zero_rad_s``, Ω_ω, is kept: it is a threshold of the model, not a property the
log can show), and, on request, ``friction.presliding_um`` from the reversal test. Everything else is kept as it was, but the YAML comments of the given
file are not (the file is re-emitted from its data); a header comment says where the
values came from. It is validated with :func:`postproc.config.parse_machine` before it
is written, and written through a temporary file and a rename.
"""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

from postproc.outputs import json_text, write_text
from postproc.identify.fit import AxisIdentification, Identification
from postproc.config import Machine, parse_machine

FRICTION_KEYS = ("ds_pos_V", "ds_neg_V", "dc_pos_V", "dc_neg_V", "omega1_pos_rad_s",
                 "omega1_neg_rad_s", "omega2_pos_rad_s", "omega2_neg_rad_s")
SERVO_KEYS = ("J_kg_m2", "B_kg_m2_per_s")


def _value(a: AxisIdentification, key: str) -> float:
    if key in SERVO_KEYS:
        return float(getattr(a, key))
    return float(getattr(a.friction, key))


def identified_data(machine: Machine, ident: Identification, presliding: bool = False) -> dict:
    """The machine file's data with the identified values in place (a deep copy).

    Parameters
    ----------
    machine : Machine
        The given machine file (its ``raw`` data is copied).
    ident : Identification
    presliding : bool
        Also write the reversal test's travel as ``friction.presliding_um`` (the
        optimiser's optional pre-sliding branch) on the axes whose log held the test;
        otherwise it is only reported.

    Returns
    -------
    dict
        Ready for YAML; validated by :func:`parse_machine`.
    """
    data = copy.deepcopy(machine.raw)
    for a in ident.axes:
        axis = data["axes"][a.name]
        for k in SERVO_KEYS:
            axis["servo"][k] = float(f"{_value(a, k):.6g}")
        for k in FRICTION_KEYS:
            axis["friction"][k] = float(f"{_value(a, k):.6g}")
        if presliding and a.reversals:
            # the reversal test ran: its travel (0: rigid) is the optimiser's pre-sliding
            axis["friction"]["presliding_um"] = float(a.friction.presliding_um)
    parse_machine(data, f"identified {machine.source}")
    return data


def write_machine_file(path: str | Path, machine: Machine, ident: Identification,
                       presliding: bool = False) -> None:
    """Write the identified machine file (validated, atomically).

    Parameters
    ----------
    path : str or Path
    machine : Machine
    ident : Identification
    presliding : bool
        As :func:`identified_data`.
    """
    data = identified_data(machine, ident, presliding)
    axes = ", ".join(a.name for a in ident.axes)
    header = (f"# Written by 'postproc identify' from {Path(ident.log).name} and "
              f"{Path(machine.source).name}.\n"
              f"# Identified (axes {axes}): servo.J_kg_m2, servo.B_kg_m2_per_s and the Stribeck "
              f"values of eq. (7);\n# everything else is copied from {Path(machine.source).name} "
              f"(without its comments). Units are in the key names.\n")
    write_text(Path(path), header + yaml.safe_dump(data, sort_keys=False,
                                                           allow_unicode=True))


def report_dict(machine: Machine, ident: Identification) -> dict:
    """JSON-serialisable summary: per axis and parameter the value, 1-sigma and prior."""
    out = {"machine": machine.name, "log": ident.log, "axes": {}}
    for a in ident.axes:
        prior = machine.axis(a.name)
        params = {}
        for k in SERVO_KEYS:
            params[k] = {"value": _value(a, k), "sigma": a.sigma[k],
                         "prior": float(getattr(prior.servo, k))}
        for k in FRICTION_KEYS:
            params[k] = {"value": _value(a, k), "sigma": a.sigma[k],
                         "prior": float(getattr(prior.friction, k))}
        s = a.steady
        out["axes"][a.name] = {
            "parameters": params,
            "omega1_equals_omega2": {"pos": a.tied[0], "neg": a.tied[1]},
            "steady_points": {"used": int(s.settled.sum()), "rejected": int((~s.settled).sum()),
                              "residual_rms_V": a.steady_residual_rms_V,
                              "residual_max_V": a.steady_residual_max_V,
                              "rejections": [w for w in s.why if w]},
            "inertia_fit": {"ramps": a.n_ramps, "residual_rms_Nm": a.J_residual_rms_Nm,
                            "B_joint_kg_m2_per_s": a.B_accel_kg_m2_per_s},
            "breakaway_V": {"pos": a.breakaway_V[0], "neg": a.breakaway_V[1]},
            "presliding": {"travel_um": float(a.friction.presliding_um),
                           "prior_um": float(prior.friction.presliding_um),
                           "reversals": [{"amplitude_um": r[0], "dP_um": r[1], "dU_V": r[2]}
                                         for r in a.reversals]},
            "notes": list(a.notes),
        }
    return out


def write_report(path: str | Path, machine: Machine, ident: Identification) -> None:
    """Write :func:`report_dict` as JSON, atomically; an unknown value (a σ the fit
    cannot give) is ``null``."""
    write_text(Path(path), json_text(report_dict(machine, ident)))


def format_table(machine: Machine, ident: Identification) -> str:
    """The identified values with their uncertainties and the prior values, as text."""
    lines = []
    for a in ident.axes:
        prior = machine.axis(a.name)
        s = a.steady
        lines.append(f"axis {a.name}: {int(s.settled.sum())} settled speeds "
                     f"({int((~s.settled).sum())} rejected), steady residual rms "
                     f"{a.steady_residual_rms_V * 1e3:.3g} mV (max "
                     f"{a.steady_residual_max_V * 1e3:.3g} mV); J from {a.n_ramps} ramps, "
                     f"residual rms {a.J_residual_rms_Nm * 1e3:.3g} mN·m")
        lines.append(f"  {'parameter':<18}{'identified':>12}{'± 1σ':>11}{'prior':>11}")
        for k in SERVO_KEYS + FRICTION_KEYS:
            src = prior.servo if k in SERVO_KEYS else prior.friction
            lines.append(f"  {k:<18}{_value(a, k):12.5g}{a.sigma[k]:11.2g}"
                         f"{float(getattr(src, k)):11.5g}")
        lines.append(f"  checks: B from the acceleration passes {a.B_accel_kg_m2_per_s:.4g}; "
                     f"break-away u {a.breakaway_V[0]:+.4g} / {a.breakaway_V[1]:+.4g} V; "
                     f"Ω₁ = Ω₂ kept: +{'yes' if a.tied[0] else 'no'} "
                     f"-{'yes' if a.tied[1] else 'no'}")
        if a.reversals:
            lines.append(f"  pre-sliding: {a.friction.presliding_um:.3g} µm at the static level "
                         f"(prior {prior.friction.presliding_um:.3g}) from "
                         f"{len(a.reversals)} reversals at rest (a µm: ΔP µm / ΔU V "
                         + ", ".join(f"{r[0]:.2g}: {r[1]:.3g} / {r[2]:.3g}" for r in a.reversals)
                         + ")")
        for n in a.notes:
            lines.append(f"  note: {n}")
    return "\n".join(lines)
