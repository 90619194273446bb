"""Benchmark of the NMPFP optimiser on the sample references, on one process.

    PYTHONPATH=. python benchmarks/nmpfp.py [REF.csv ...] [--solvers daqp,clarabel,piqp]
                                            [--nlp-windows 40]
                                            [--friction-scales 0.9,1.0,1.1]
                                            [--input-weight 0.1]

For each reference (default: samples/circle3d_ref.csv, and samples/fan_ref.csv and
samples/butterfly_ref.csv when present) and each SCP back end it prints the real-time
factor (seconds of motion per second of compute, all three axes, wall and CPU),
p50/p99 per-window latency, subproblems per window,
the tracking-error reductions versus no compensation on the nominal model (max, rms,
max contour), the worst |Δu_c| − Δū, and — on a sample of the same windows, from the
same start points — the SCP/NLP (trust-constr) cost and time ratio.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

# The subproblems are 100×100: BLAS threads only contend (4× slower on a loaded machine).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from postproc.canon import Reference  # noqa: E402
from postproc.evaluate.metrics import contour_error_mm  # noqa: E402
from postproc.reference_io import read_reference_csv  # noqa: E402
from postproc.config import load_machine  # noqa: E402
from postproc.nmpfp.compensate import compensate, feedforward_target  # noqa: E402
from postproc.drive import step  # noqa: E402
from postproc.drive.model import initial_state, machine_models, simulate_axis  # noqa: E402
from postproc.nmpfp.nlp import solve_window_nlp  # noqa: E402
from postproc.nmpfp.predict import Predictor  # noqa: E402
from postproc.nmpfp.qp import make_qp  # noqa: E402
from postproc.nmpfp.scp import solve_window  # noqa: E402


def nlp_comparison(ref: Reference, machine, u_c: np.ndarray, solver: str, n_windows: int):
    """SCP vs trust-constr on a sample of the windows the SCP run visited (on eq. 14's
    cost: one friction model, no input or rest weight, whatever the run used)."""
    cfg = dataclasses.replace(machine.nmpfp, friction_scales=(1.0,), input_weight=0.0,
                              rest_weight=0.0)
    n_p, n_c, n_a = cfg.n_p, cfg.n_c, cfg.n_apply
    rows = []
    for j, m in enumerate(machine_models(machine)):
        R = ref.position_mm[:, j]
        Rp = np.concatenate([R, np.full(n_p + n_a, R[-1])])
        ucp = np.concatenate([u_c[:, j], np.full(n_p + n_a, u_c[-1, j])])
        act = simulate_axis(m, Rp, ucp)
        P_s, w_s, u_s = step.simulate(m.packed, None, Rp, np.zeros_like(Rp),
                                      initial_state(R[0]))[:3]
        ff = np.concatenate([feedforward_target(m, w_s, u_s), np.zeros(n_c + 1)])
        pred = Predictor.from_model(m, cfg)
        qp = make_qp(solver, n_p, n_c, cfg.prox_weight, pred.M, cfg.du_max_V)
        G = np.zeros((pred.n_rows, n_c))
        # the windows with the most to gain, where the solvers actually work
        starts = np.arange(n_a, R.shape[0], n_a)
        ed = np.abs(act.position_mm - P_s)
        score = np.array([ed[k + 1:k + n_p + 1].sum() for k in starts])
        pick = np.sort(starts[np.argsort(-score, kind="stable")[:n_windows]])
        fr = m.friction
        for k in pick:
            x0 = np.array([act.position_mm[k], act.omega_rad_s[k], act.q_V[k - 1], Rp[k - 1]])
            targets = np.empty((4, n_c))
            targets[0] = ff[k + 1:k + n_c + 1]
            targets[1:] = np.array([fr.ds_pos_V, fr.ds_neg_V, 0.0])[:, None]
            z0 = np.zeros(n_c)
            args = (x0, float(ucp[k]), Rp[k:k + n_p], P_s[k + 1:k + n_p + 1], z0)
            t0 = time.thread_time()
            a = solve_window(pred, qp, cfg, *args, G, targets, u_s[k:k + n_p])
            t1 = time.thread_time()
            b = solve_window_nlp(pred, cfg, *args, targets, u_s[k:k + n_p])
            t2 = time.thread_time()
            rows.append((a.cost0_um2, a.cost_um2, b.cost_um2, t1 - t0, t2 - t1))
    return np.array(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("references", nargs="*", type=Path)
    ap.add_argument("--machine", type=Path, default=ROOT / "machines" / "mill.yaml")
    ap.add_argument("--solvers", default="daqp,clarabel,piqp",
                    help="SCP back ends (the first is the default, clarabel the reference)")
    ap.add_argument("--nlp-windows", type=int, default=20, help="per axis; 0 skips the NLP")
    ap.add_argument("--friction-scales", default=None,
                    help="override nmpfp.friction_scales (the robust cost), e.g. 0.9,1.0,1.1")
    ap.add_argument("--input-weight", type=float, default=None,
                    help="override nmpfp.input_weight (um^2 per V^2)")
    ap.add_argument("--smoke", action="store_true",
                    help="for CI: the circle's first 1.5 s, daqp, 2 NLP windows (checks it runs)")
    args = ap.parse_args(argv)
    if args.smoke:
        args.solvers, args.nlp_windows = "daqp", 2
        args.references = args.references or [ROOT / "samples" / "circle3d_ref.csv"]
    refs = args.references or [ROOT / "samples" / f for f in ("circle3d_ref.csv", "fan_ref.csv",
                                                              "butterfly_ref.csv")
                               if (ROOT / "samples" / f).exists()]
    machine = load_machine(args.machine)
    over = {}
    if args.friction_scales:
        over["friction_scales"] = tuple(float(v) for v in args.friction_scales.split(","))
    if args.input_weight is not None:
        over["input_weight"] = args.input_weight
    if over:
        machine = dataclasses.replace(machine, nmpfp=dataclasses.replace(machine.nmpfp, **over))
        print(f"nmpfp overrides: {over}")
    du_max = machine.nmpfp.du_max_V
    for path in refs:
        ref = read_reference_csv(path, machine.sample_period_s)
        if args.smoke:
            n = 1500
            ref = dataclasses.replace(ref, t_s=ref.t_s[:n], position_mm=ref.position_mm[:n],
                                      line=ref.line[:n])
        print(f"== {path.name}: {len(ref)} samples, {len(ref) * ref.sample_period_s:.3f} s")
        for solver in args.solvers.split(","):
            t0 = time.perf_counter()
            c = compensate(ref, machine, solver=solver, jobs=1)
            wall = time.perf_counter() - t0
            s = c.stats
            lat = np.array([[v["latency_p50_ms"], v["latency_p99_ms"], v["cpu_latency_p50_ms"],
                             v["cpu_latency_p99_ms"]] for v in s["axes"].values()])
            cpu = sum(v["cpu_time_s"] for v in s["axes"].values())
            print(f"-- solver {solver}: real-time factor {s['real_time_factor']:.2f} wall, "
                  f"{s['motion_s'] / cpu:.2f} CPU (optimiser {s['wall_time_s']:.2f} s wall, "
                  f"{cpu:.2f} s CPU in the windows; with error simulation {wall:.2f} s)")
            for name, v in s["axes"].items():
                en, ec = c.error_none_um[:, "XYZ".index(name)], c.error_comp_um[:, "XYZ".index(name)]
                print(f"   {name}: max {np.abs(en).max():6.1f} -> {np.abs(ec).max():5.1f} um "
                      f"({100 * (1 - np.abs(ec).max() / np.abs(en).max()):5.1f} %), rms "
                      f"{np.sqrt(np.mean(en**2)):5.2f} -> {np.sqrt(np.mean(ec**2)):5.2f} um "
                      f"({100 * (1 - np.sqrt(np.mean(ec**2)) / np.sqrt(np.mean(en**2))):5.1f} %)"
                      f" | e_d max {v['friction_error_none_max_um']:.1f} -> "
                      f"{v['friction_error_comp_max_um']:.1f} um | windows {v['windows']}, "
                      f"subproblems/window mean {v['iterations_mean']:.2f} max "
                      f"{v['iterations_max']}, latency p50/p99 {v['latency_p50_ms']:.2f}/"
                      f"{v['latency_p99_ms']:.2f} ms wall, {v['cpu_latency_p50_ms']:.2f}/"
                      f"{v['cpu_latency_p99_ms']:.2f} ms CPU, failed {v['failed_windows']}, "
                      f"solve {v['solve_time_s']:.2f} s")
            R = ref.position_mm
            ce0 = contour_error_mm(R, R - c.error_none_um * 1e-3) * 1e3
            ce1 = contour_error_mm(R, R - c.error_comp_um * 1e-3) * 1e3
            print(f"   contour: max {ce0.max():.1f} -> {ce1.max():.1f} um "
                  f"({100 * (1 - ce1.max() / ce0.max()):.1f} %), rms "
                  f"{np.sqrt(np.mean(ce0**2)):.2f} -> {np.sqrt(np.mean(ce1**2)):.2f} um")
            excess = np.abs(np.diff(c.u_c_V, axis=0)).max() - du_max
            print(f"   max |du_c| - du_max = {excess:.3e} V; "
                  f"window latency p50 {np.median(lat[:, 0]):.2f} ms, p99 (worst axis) "
                  f"{lat[:, 1].max():.2f} ms wall; CPU p50 {np.median(lat[:, 2]):.2f} ms, "
                  f"p99 {lat[:, 3].max():.2f} ms")
            if args.nlp_windows > 0:
                rows = nlp_comparison(ref, machine, c.u_c_V, solver, args.nlp_windows)
                rel = (rows[:, 1] - rows[:, 2]) / np.maximum(rows[:, 2], 1e-9)
                print(f"   vs NLP (trust-constr) on {len(rows)} windows: cost SCP/NLP total "
                      f"{rows[:, 1].sum() / rows[:, 2].sum():.4f}, worst window "
                      f"{100 * rel.max():+.2f} % (start cost total {rows[:, 0].sum():.0f} um^2,"
                      f" SCP {rows[:, 1].sum():.0f}, NLP {rows[:, 2].sum():.0f}); CPU time "
                      f"SCP {rows[:, 3].mean() * 1e3:.2f} ms, NLP {rows[:, 4].mean() * 1e3:.1f}"
                      f" ms per window, ratio NLP/SCP {rows[:, 4].sum() / rows[:, 3].sum():.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
