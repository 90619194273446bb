"""Robustness of the compensation: every part × every plant × every method, max error per axis.

Run:  PYTHONPATH=. python benchmarks/robustness.py [--parts fan,pocket] [--plants lugre_strict]
      PYTHONPATH=. python benchmarks/robustness.py --smoke

Each part (``samples/<part>.nc``, planned as the main job plans it) is compensated ONCE per
feedforward method (``none``, ``coulomb``, ``nmpfp``: the methods registry of
:mod:`postproc.evaluate.methods`, planned with the machine file only), and that one table is
played on every plant (``machines/plants/<plant>.yaml``) by the virtual CNC; the online
methods (``tefc``, ``lfc``) are stepped inside each plant's loop. It prints, per part, plant
and moving axis, the max tracking error of every method, NMPFP's reduction against ``none``
and whether the issue-14 target holds there (≥ 70 % and below every baseline).

``--presliding UM`` sets every axis' ``friction.presliding_um`` of the machine (the optimiser's
pre-sliding branch, :func:`postproc.drive.friction.creep`; the baselines do not read it);
``--presliding true`` plans NMPFP once per plant with the plant's own travel at the static
level (:func:`plant_presliding_um`: the static level over the initial pre-sliding stiffness;
0 for a Stribeck plant), ``--presliding identified`` with what identify's reversal test finds
on it (:func:`identified_presliding_um`).

``--cache DIR`` keeps each NMPFP table in ``DIR`` (keyed by the reference, the machine's axes
and its ``nmpfp`` settings), so a second run on other plants does not solve again;
``--nmpfp KEY=VALUE`` overrides a setting of the machine file's ``nmpfp`` section (to
measure a design without editing the file). ``--smoke`` runs a tiny program (a move, a 1 s
rest, a start on another axis) on one plant, for CI.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import hashlib
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from postproc.config import Machine, load_machine, load_plant
from postproc.evaluate.methods import METHODS, MethodPlan
from postproc.evaluate.metrics import AXES, axis_metrics
from postproc.job import program_reference
from postproc.plant.simulator import simulate

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("circle3d", "fan", "pocket", "drill_pocket", "butterfly")
PLANTS = ("lugre_strict", "lugre_exact_levels", "backlash_cutting", "maxwell_slip_strict",
          "lugre_presliding_0p5um", "lugre_presliding_8um")
METHOD_NAMES = ("none", "coulomb", "tefc", "lfc", "nmpfp")
BASELINES = ("coulomb", "tefc", "lfc")
#: The issue-14 target: NMPFP's reduction of the max error against no compensation.
TARGET_REDUCTION = 0.70

SMOKE_PROGRAM = """G21 G90 G17
G1 X1 F600
G4 P1
G1 Y0.5
G1 X0 Y0
M2
"""


def _parse_value(text: str):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def with_nmpfp(machine: Machine, overrides: list[str]) -> Machine:
    """The machine with ``KEY=VALUE`` overrides of its ``nmpfp`` settings."""
    if not overrides:
        return machine
    fields = {f.name for f in dataclasses.fields(machine.nmpfp)}
    values = {}
    for o in overrides:
        key, sep, val = o.partition("=")
        if not sep or key not in fields:
            raise SystemExit(f"--nmpfp: expected KEY=VALUE with KEY one of {sorted(fields)}, "
                             f"got {o!r}")
        v = _parse_value(val)
        values[key] = tuple(v) if isinstance(v, list) else v
    return dataclasses.replace(machine, nmpfp=dataclasses.replace(machine.nmpfp, **values))


def with_presliding(machine: Machine, travel_um) -> Machine:
    """The machine with ``friction.presliding_um`` of each axis set (a number or 3 numbers)."""
    t = np.broadcast_to(np.asarray(travel_um, dtype=float), (3,))
    axes = tuple(dataclasses.replace(a, friction=dataclasses.replace(
        a.friction, presliding_um=float(v))) for a, v in zip(machine.axes, t))
    return dataclasses.replace(machine, axes=axes)


def plant_presliding_um(plant, machine: Machine) -> tuple[float, float, float]:
    """Each axis' pre-sliding travel at the static level on ``plant``, µm: the mean static
    level (× the plant's friction scale) over the initial stiffness (LuGre σ0, Maxwell-slip
    Σ k_i) times r_g; 0 for a Stribeck plant (a rigid stick)."""
    out = []
    for a, pa in zip(machine.axes, plant.axes):
        f = a.friction
        ds = 0.5 * (abs(f.ds_pos_V) + abs(f.ds_neg_V)) * pa.friction_scale
        if pa.lugre is not None:
            k = pa.lugre.sigma0_V_per_rad
        elif pa.maxwell_slip is not None:
            k = float(sum(pa.maxwell_slip.stiffness_V_per_rad))
        else:
            out.append(0.0)
            continue
        out.append(ds / k * a.servo.rg_mm_per_rad * 1e3)
    return tuple(out)


def identified_presliding_um(plant, machine: Machine) -> tuple[float, float, float]:
    """The travel ``postproc identify`` finds on ``plant``: the plan's reversal test played
    on the plant, fitted as identify fits it (:func:`postproc.identify.fit.fit_presliding`),
    with the plant's static levels (machine × friction scale) standing for the fitted d_s."""
    from postproc.identify.fit import fit_presliding, reversal_swings
    from postproc.identify.log import IdentLog
    from postproc.identify.plan import REVERSAL, make_plan, plan_reference

    plan = make_plan(machine)
    plan = dataclasses.replace(plan, passes=tuple(p for p in plan.passes if p.kind == REVERSAL))
    ref = plan_reference(plan)
    r = simulate(ref, machine, plant)
    log = IdentLog(ref.t_s, ref.position_mm.copy(), r.measured_mm, r.u_a_V,
                   np.ones(3, dtype=bool), machine.sample_period_s, plant.name)
    out = []
    for j, (a, pa) in enumerate(zip(machine.axes, plant.axes)):
        ds = 0.5 * (abs(a.friction.ds_pos_V) + abs(a.friction.ds_neg_V)) * pa.friction_scale
        out.append(round(fit_presliding(reversal_swings(log, j), ds)[0], 3))
    return tuple(out)


def _cache_key(reference, machine: Machine, name: str) -> str:
    """The reference, the machine's axes and nmpfp settings, and the optimiser's code."""
    h = hashlib.sha256()
    for src in sorted((ROOT / "postproc" / "nmpfp").glob("*.py")) + sorted(
            (ROOT / "postproc" / "drive").glob("*.py")):
        h.update(src.read_bytes())
    h.update(np.ascontiguousarray(reference.position_mm).tobytes())
    h.update(repr((machine.axes, machine.nmpfp, machine.sample_period_s, name)).encode())
    return h.hexdigest()[:20]


def feedforward_plan(name: str, reference, machine: Machine, cache: Path | None
                     ) -> tuple[MethodPlan, float]:
    """Plan a method (an NMPFP table from ``cache`` when it holds it); (plan, seconds)."""
    path = None
    if cache is not None and name == "nmpfp":
        path = cache / f"{Path(reference.source).stem}.{name}.{_cache_key(reference, machine, name)}.npz"
        if path.exists():
            with np.load(path) as z:
                return MethodPlan(z["u_c_V"].copy()), 0.0
    t0 = time.perf_counter()
    plan = METHODS[name](reference, machine)
    dt = time.perf_counter() - t0
    if path is not None:
        cache.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, u_c_V=plan.u_c_V)
        tmp.replace(path)
    return plan, dt


def measure_part(reference, machine: Machine, plants, methods, cache: Path | None = None,
                 log=print) -> dict:
    """Max |e| per plant, method and axis (µm), each feedforward table planned once.

    Returns
    -------
    dict
        ``{"moving": [axis, ...], "plan_s": {method: s},
        "plants": {plant: {method: {axis: max_um}}}}``.
    """
    fixed = {}
    plan_s = {}
    for name in methods:
        plan, dt = feedforward_plan(name, reference, machine, cache)
        if plan.kind == "online":
            continue                 # re-planned for every run below (it carries state)
        fixed[name], plan_s[name] = plan, dt
        log(f"  planned {name} in {dt:.1f} s")
    moving = [a for j, a in enumerate(AXES) if np.ptp(reference.position_mm[:, j]) > 0.0]
    table = {}
    for plant in plants:
        row = {}
        for name in methods:
            # an online compensator carries state: a fresh one for every run
            plan = fixed.get(name) or METHODS[name](reference, machine)
            resp = simulate(reference, machine, plant, plan.u_c_V, plan.online)
            m = axis_metrics(resp.error_um)
            row[name] = {a: m[a]["max_tracking_error_um"] for a in AXES}
        table[plant.name] = row
    return {"moving": moving, "plan_s": plan_s, "plants": table}


def verdict(row: dict, axis: str) -> tuple[float, bool]:
    """NMPFP's reduction on one axis and whether the target holds (≥ 70 %, below every
    baseline present)."""
    none, nm = row["none"][axis], row["nmpfp"][axis]
    red = 1.0 - nm / none if none > 0 else float("nan")
    ok = red >= TARGET_REDUCTION and all(nm < row[b][axis] for b in BASELINES if b in row)
    return red, ok


def format_table(results: dict, methods) -> str:
    """The whole table: part × plant × moving axis, one column per method."""
    head = ["part", "plant", "axis", *methods]
    if "nmpfp" in methods and "none" in methods:
        head += ["nmpfp red.", "target"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    n_ok = n_all = 0
    for part, res in results.items():
        for plant, row in res["plants"].items():
            for a in res["moving"]:
                cells = [part, plant, a] + [f"{row[m][a]:.1f}" for m in methods]
                if "nmpfp" in methods and "none" in methods:
                    red, ok = verdict(row, a)
                    n_ok += ok
                    n_all += 1
                    cells += [f"{100 * red:.0f} %", "ok" if ok else "MISS"]
                lines.append("| " + " | ".join(cells) + " |")
    if n_all:
        lines.append(f"\ntarget met on {n_ok} of {n_all} part × plant × axis cells")
    return "\n".join(lines) + "\n"


def start_report(reference, machine: Machine, plant, u_c_V: np.ndarray, window_s: float = 0.2,
                 log=print) -> list[dict]:
    """The state at every start after a rest: the plant's against the nominal model's.

    At each chunk start of :func:`postproc.nmpfp.compensate.split_at_rests` (n_p samples
    before the axis moves again) it logs, for the model (eq. 6 with u_c, as NMPFP predicts
    it) and for the plant: the position error R − P (µm), the integrator q (V), the friction
    d (V) and, on a LuGre plant, the bristle's table deflection z·r_g (µm); then the max |e|
    of both in the ``window_s`` after the motion resumes and when it happens (ms after the
    start).
    """
    from postproc.drive.model import machine_models, simulate_axis
    from postproc.nmpfp.compensate import split_at_rests

    cfg = machine.nmpfp
    resp = simulate(reference, machine, plant, u_c_V)
    rows = []
    Ts = machine.sample_period_s
    n_w = int(round(window_s / Ts))
    for j, (m, a) in enumerate(zip(machine_models(machine), AXES)):
        R = reference.position_mm[:, j]
        model = simulate_axis(m, R, u_c_V[:, j])
        pa = plant.axes[j]
        # the plant's integrator, rerun from what its board measured (eq. 3 on P_meas, ω_meas)
        meas = resp.measured_mm[:, j]
        if plant.velocity_feedback == "encoder":
            wm = np.concatenate([[0.0], np.diff(meas)]) / (Ts * m.rg_mm_per_rad)
        else:
            wm = resp.omega_rad_s[:, j]
        a20, a21, a22, a23 = m.A[2]
        b2 = m.B[2]
        q = np.empty(len(R))
        qk, rprev = 0.0, R[0]
        for k in range(len(R)):
            qk = a20 * meas[k] + a21 * wm[k] + a22 * qk + a23 * rprev + b2 * R[k]
            q[k] = qk
            rprev = R[k]
        s0 = pa.lugre.sigma0_V_per_rad if pa.lugre is not None else 0.0
        kmax = int(np.argmax(np.abs(resp.error_um[:, j])))
        log(f"  {a}: max |e| on the plant {resp.error_um[kmax, j]:+.1f} um at t = {kmax * Ts:.3f} s")
        moving = np.flatnonzero(np.diff(R) != 0.0)
        for s, _ in split_at_rests(R, cfg)[1:]:
            go = s + cfg.n_p                   # the first sample that moves again
            stop = int(moving[moving < s][-1]) + 1 if np.any(moving < s) else 0
            last_dir = int(np.sign(R[stop] - R[stop - 1])) if stop > 0 else 0
            lo, hi = go, min(go + n_w, len(R))
            e_m = (R - model.position_mm) * 1e3
            e_p = resp.error_um[:, j]
            km = lo + int(np.argmax(np.abs(e_m[lo:hi])))
            kp = lo + int(np.argmax(np.abs(e_p[lo:hi])))
            row = {"axis": a, "t_s": round(go * Ts, 3),
                   "direction": int(np.sign(R[min(go + 50, len(R) - 1)] - R[go])),
                   "last_direction": last_dir, "rest_s": round((go - stop) * Ts, 3),
                   "at_stop": {k: {"d_V": float(dd[min(stop + i, len(R) - 1)]),
                                   "u_c_V": float(u_c_V[min(stop + i, len(R) - 1), j])}
                               for k, i, dd in (("model", 20, model.friction_V),
                                                ("plant", 20, resp.friction_V[:, j]))},
                   "model": {"e_um": e_m[s], "q_V": model.q_V[s - 1], "d_V": model.friction_V[s - 1]},
                   "plant": {"e_um": e_p[s], "q_V": q[s - 1], "d_V": resp.friction_V[s - 1, j],
                             "z_um": (resp.friction_V[s - 1, j] / s0 * m.rg_mm_per_rad * 1e3
                                      if s0 > 0 else float("nan"))},
                   "after": {"model_max_um": e_m[km], "model_at_ms": km - go,
                             "plant_max_um": e_p[kp], "plant_at_ms": kp - go,
                             "u_c_V": u_c_V[kp, j]}}
            rows.append(row)
            md, pl, af = row["model"], row["plant"], row["after"]
            st = row["at_stop"]
            log(f"  {a} t={row['t_s']:7.3f} rest {row['rest_s']:5.2f} s dir {row['last_direction']:+d}"
                f"{row['direction']:+d} | stop+20: u_c {st['model']['u_c_V']:+.3f} model d "
                f"{st['model']['d_V']:+.3f} plant d {st['plant']['d_V']:+.3f} | in the rest: "
                f"u_c {u_c_V[stop:s, j].min():+.3f}..{u_c_V[stop:s, j].max():+.3f} plant q "
                f"{q[stop:s].min():+.3f}..{q[stop:s].max():+.3f}")
            log(f"      model e {md['e_um']:6.2f} "
                f"q {md['q_V']:+.3f} d {md['d_V']:+.3f} | plant e {pl['e_um']:6.2f} q {pl['q_V']:+.3f} "
                f"d {pl['d_V']:+.3f} z {pl['z_um']:+.2f} um | after: model {af['model_max_um']:+6.1f} "
                f"@{af['model_at_ms']} ms, plant {af['plant_max_um']:+6.1f} @{af['plant_at_ms']} ms "
                f"(u_c {af['u_c_V']:+.3f})")
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", default="circle3d,fan,pocket",
                    help=f"comma-separated samples/<part>.nc, of {', '.join(PARTS)}")
    ap.add_argument("--plants", default=",".join(PLANTS),
                    help="comma-separated machines/plants/<plant>.yaml")
    ap.add_argument("--methods", default=",".join(METHOD_NAMES))
    ap.add_argument("--machine", type=Path, default=ROOT / "machines" / "mill.yaml")
    ap.add_argument("--nmpfp", action="append", default=[], metavar="KEY=VALUE",
                    help="override an nmpfp setting of the machine file (may be repeated)")
    ap.add_argument("--presliding", default=None, metavar="UM|true|identified",
                    help="the optimiser's pre-sliding travel (µm, every axis), or 'true': "
                         "each plant's own (σ0), or 'identified': what identify's reversal "
                         "test finds on each plant; NMPFP planned per plant")
    ap.add_argument("--cache", type=Path, default=None, help="folder keeping the NMPFP tables")
    ap.add_argument("--json", type=Path, default=None, help="also write the table as JSON")
    ap.add_argument("--diagnose", action="store_true",
                    help="log the plant's and the model's state at every start after a rest "
                         "(NMPFP's table on each plant)")
    ap.add_argument("--smoke", action="store_true",
                    help="a tiny program on one plant, for CI: checks the benchmark runs")
    args = ap.parse_args(argv)
    machine = with_nmpfp(load_machine(args.machine), args.nmpfp)
    per_plant = args.presliding in ("true", "identified")
    if args.presliding is not None and not per_plant:
        machine = with_presliding(machine, float(args.presliding))
    methods = tuple(m.strip() for m in args.methods.split(",") if m.strip())
    for m in methods:
        if m not in METHODS:
            raise SystemExit(f"--methods: unknown method {m!r}; known: {', '.join(METHODS)}")
    plant_names = ["lugre_presliding_0p5um"] if args.smoke else \
        [p.strip() for p in args.plants.split(",") if p.strip()]
    plants = [load_plant(ROOT / "machines" / "plants" / f"{p}.yaml", machine) for p in plant_names]
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        if args.smoke:
            prog = Path(tmp) / "smoke.nc"
            prog.write_text(SMOKE_PROGRAM)
            programs = {"smoke": prog}
        else:
            programs = {p.strip(): ROOT / "samples" / f"{p.strip()}.nc"
                        for p in args.parts.split(",") if p.strip()}
        for part, path in programs.items():
            print(f"{part}:", flush=True)
            reference = program_reference(path, machine)
            if args.diagnose:
                plan, _ = feedforward_plan("nmpfp", reference, machine, args.cache)
                for plant in plants:
                    print(f" {plant.name}:")
                    start_report(reference, machine, plant, plan.u_c_V)
                continue
            if per_plant:
                res = None
                for plant in plants:
                    t = (plant_presliding_um(plant, machine) if args.presliding == "true"
                         else identified_presliding_um(plant, machine))
                    print(f" {plant.name}: presliding_um {', '.join(f'{v:.2f}' for v in t)}")
                    r = measure_part(reference, with_presliding(machine, t), [plant], methods,
                                     args.cache)
                    if res is None:
                        res = r
                    else:
                        res["plants"].update(r["plants"])
                results[part] = res
                continue
            results[part] = measure_part(reference, machine, plants, methods, args.cache)
    print(format_table(results, methods), end="")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
