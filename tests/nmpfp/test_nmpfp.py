"""Tests of the NMPFP optimiser (Section 3): prediction, Jacobian, subproblem, SCP, NLP,
whole trajectories. Short references only (one reversal, < 0.5 s) to keep CI fast;
the full circle is measured by benchmarks/nmpfp.py."""

from __future__ import annotations

import concurrent.futures as cf
import copy
import dataclasses
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from postproc.canon import Reference
from postproc.errors import MachineFileError
from postproc.config import load_machine, parse_machine
from postproc.drive.friction import stick_gain, stribeck
from postproc.drive.model import machine_models, simulate_axis
from postproc.nmpfp import kernels
from postproc.nmpfp.compensate import (_settled, compensate, ramp_to_zero, solve_chunk,
                                       split_at_rests)
from postproc.nmpfp.nlp import solve_window_nlp
from postproc.nmpfp.predict import Predictor
from postproc.nmpfp.qp import CvxpyQP, CvxpySparseQP, DaqpQP, PiqpQP
from postproc.nmpfp.scp import best_start, solve_window

ROOT = Path(__file__).resolve().parents[2]
MACHINE = load_machine(ROOT / "machines" / "mill.yaml")
CFG = dataclasses.replace(MACHINE.nmpfp, rest_weight=0.0)   # predictor tests: eq. (14)
MODELS = machine_models(MACHINE)

warnings.filterwarnings("ignore", message="Reading from a sparse CVXPY expression")


def reversal_mm(n_rest: int = 50, n_move: int = 400, n_hold: int = 150,
                amp_mm: float = 0.5) -> np.ndarray:
    """Rest, one smooth out-and-back move (one velocity reversal at its middle), rest."""
    t = np.arange(n_move) / n_move
    move = amp_mm * 0.5 * (1.0 - np.cos(2.0 * np.pi * t))
    return np.concatenate([np.zeros(n_rest), move, np.zeros(n_hold)])


def short_reference() -> Reference:
    R = np.column_stack([reversal_mm(amp_mm=0.5), -reversal_mm(amp_mm=0.4),
                         reversal_mm(amp_mm=0.8)])
    n = R.shape[0]
    return Reference(t_s=np.arange(n) * 1e-3, position_mm=R, line=np.zeros(n, dtype=np.int64),
                     sample_period_s=1e-3)


def obvious_rollout(model, x0, uc0, R, du):
    """Eq. (15) in matrix form with eq. (7) vectorised: the reference for the kernel."""
    xt = np.concatenate([x0, [uc0]])
    P = np.empty(R.shape[0])
    for i, r in enumerate(R):
        ua = model.F @ xt[:4] + model.g_R * r + xt[4]                    # eq. (8)
        d = stribeck(np.array([xt[1]]), np.array([ua]), model.friction,
                     stick_gain(model.Ad, model.Bd, model.friction.stick))[0]
        dui = du[i] if i < du.shape[0] else 0.0                          # eq. (13)
        xt = model.A_inc @ xt + model.B_inc * r + model.D1 * dui + model.D2 * d
        P[i] = xt[0]
    return P


def window_at(axis: int, k: int, R_mm: np.ndarray, uc=None):
    """State, u_c(k), R and P* of a window at sample k of the uncompensated run."""
    m = MODELS[axis]
    n_p = CFG.n_p
    Rp = np.concatenate([R_mm, np.full(n_p + 1, R_mm[-1])])
    uc = np.zeros_like(Rp) if uc is None else np.concatenate([uc, np.full(n_p + 1, uc[-1])])
    act = simulate_axis(m, Rp, uc)
    ideal = simulate_axis(m, Rp, friction=False)
    x0 = np.array([act.position_mm[k], act.omega_rad_s[k], act.q_V[k - 1], Rp[k - 1]])
    return x0, float(uc[k]), Rp[k:k + n_p], ideal.position_mm[k + 1:k + n_p + 1], act


# --------------------------------------------------------------------------- prediction
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rollout_matches_matrix_form_and_simulation(axis):
    m = MODELS[axis]
    pred = Predictor.from_model(m, CFG)
    rng = np.random.default_rng(axis)
    R = reversal_mm()[100:100 + CFG.n_p] + 0.1
    x0 = np.array([R[0] - 0.01, 0.5, 0.1, R[0] - 0.002])
    du = rng.uniform(-1, 1, CFG.n_c) * CFG.du_max_V
    P = np.empty(CFG.n_p)
    kernels.rollout(pred.M, pred.fp, R, 0.2, du, x0, P)
    np.testing.assert_allclose(P, obvious_rollout(m, x0, 0.2, R, du), rtol=0, atol=1e-12)
    # and the same as the simulator with the u_c the increments build (eq. 15)
    uc = 0.2 + np.concatenate([[0.0], np.cumsum(du)[:-1]])
    sim = simulate_axis(m, R, uc, x0=x0)
    np.testing.assert_allclose(P[:-1], sim.position_mm[1:], rtol=0, atol=1e-12)


def _fd_jacobian(pred, x0, uc0, R, Ps, z, h):
    G = np.empty((pred.n_p, pred.n_c))
    for j in range(pred.n_c):
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        G[:, j] = (pred.errors(x0, uc0, R, Ps, zp) - pred.errors(x0, uc0, R, Ps, zm)) / (2 * h)
    return G


@pytest.mark.parametrize("axis,k", [(0, 130), (1, 140), (2, 400)])
def test_jacobian_matches_finite_differences_while_sliding(axis, k):
    """Away from branch switches (|ω| > Ω_ω all along the window) G is exact."""
    R = reversal_mm(n_rest=50, n_move=1200, amp_mm=3.0) * (-1) ** axis
    x0, uc0, Rw, Ps, act = window_at(axis, k, R)
    band = MODELS[axis].friction.omega_zero_rad_s
    pred = Predictor.from_model(MODELS[axis], CFG)
    z = np.random.default_rng(1).uniform(-0.2, 0.2, CFG.n_c)
    # the window stays on one sliding branch (checked, so the test means what it says)
    G = np.zeros((CFG.n_p, CFG.n_c))
    pred.errors(x0, uc0, Rw, Ps, z, G)
    P = np.empty(CFG.n_p)
    kernels.rollout(pred.M, pred.fp, Rw, uc0, z * CFG.du_max_V, x0, P)
    w = np.diff(np.concatenate([[x0[0]], P])) / MODELS[axis].rg_mm_per_rad / 1e-3
    assert np.all(np.abs(w) > 1.5 * band)
    Gfd = _fd_jacobian(pred, x0, uc0, Rw, Ps, z, 1e-5)
    assert np.abs(G).max() > 1e-3
    np.testing.assert_allclose(G, Gfd, rtol=0, atol=1e-6 * np.abs(G).max())
    assert np.all(np.triu(G) == 0.0)          # causality: Δu_c(k+j) acts from k+j+2


def test_jacobian_matches_finite_differences_through_the_reversal():
    """Across stiction and both sliding branches, G matches FD wherever no branch switches."""
    R = reversal_mm()
    x0, uc0, Rw, Ps, act = window_at(0, 200, R)
    pred = Predictor.from_model(MODELS[0], CFG)
    z = np.zeros(CFG.n_c)
    G = np.zeros((CFG.n_p, CFG.n_c))
    pred.errors(x0, uc0, Rw, Ps, z, G)
    Gfd = _fd_jacobian(pred, x0, uc0, Rw, Ps, z, 1e-7)
    assert np.abs(G).max() > 1e-3
    np.testing.assert_allclose(G, Gfd, rtol=0, atol=1e-4 * np.abs(G).max())


# --------------------------------------------------------------------------- subproblem
def _linearisation(axis=0, k=200, z=None):
    x0, uc0, Rw, Ps, _ = window_at(axis, k, reversal_mm())
    pred = Predictor.from_model(MODELS[axis], CFG)
    G = np.zeros((CFG.n_p, CFG.n_c))
    dd = np.zeros((CFG.n_p, 2))
    E = pred.errors(x0, uc0, Rw, Ps, np.zeros(CFG.n_c) if z is None else z, G, dd)
    return E, G, dd, pred


def test_cvxpy_subproblems_are_dpp():
    qp = CvxpyQP(CFG.n_p, CFG.n_c, CFG.prox_weight)
    assert qp.problem.is_dcp(dpp=True)
    assert qp.G.sparse_idx is not None       # lower-triangular parameter, not dense
    pred = Predictor.from_model(MODELS[0], CFG)
    sparse = CvxpySparseQP(pred.M, CFG.n_p, CFG.n_c, CFG.du_max_V, CFG.prox_weight)
    assert sparse.problem.is_dcp(dpp=True)


@pytest.mark.parametrize("axis,k,rho", [(0, 200, 2.0), (0, 200, 0.3), (1, 150, 1.0),
                                        (2, 250, 0.5)])
def test_all_subproblem_back_ends_give_the_same_predicted_errors(axis, k, rho):
    z = np.random.default_rng(k).uniform(-0.3, 0.3, CFG.n_c)
    E, G, dd, pred = _linearisation(axis, k, z)
    assert np.abs(E).max() > 10.0             # a window with something to compensate
    assert np.any(dd[:, 1] == 1.0) and np.any(dd[:, 0] != 0.0)   # sticks and slides
    lo = np.maximum(-1.0, z - rho) - z
    hi = np.minimum(1.0, z + rho) - z
    steps = [
        CvxpySparseQP(pred.M, CFG.n_p, CFG.n_c, CFG.du_max_V, CFG.prox_weight).solve(
            E, G, lo, hi, dd),
        CvxpyQP(CFG.n_p, CFG.n_c, CFG.prox_weight).solve(E, G, lo, hi),
        DaqpQP(CFG.n_p, CFG.n_c, CFG.prox_weight).solve(E, G, lo, hi),
        PiqpQP(CFG.n_p, CFG.n_c, CFG.prox_weight).solve(E, G, lo, hi)]
    assert all(ok for _, ok in steps)
    d_ref = steps[-1][0]
    for d, _ in steps:
        assert np.abs(G @ (d - d_ref)).max() <= 1e-3
        assert np.all(d >= lo) and np.all(d <= hi)
    # and the step is worth taking: the linear model falls a lot (less inside a trust
    # region narrower than the box: at rho = 0.3 a step may move u_c only 9 mV per sample)
    assert np.sum((E + G @ d_ref) ** 2) < (0.5 if rho >= 1.0 else 0.8) * np.sum(E ** 2)


# --------------------------------------------------------------------------- SCP / NLP
@settings(max_examples=15, deadline=None)
@given(k=st.integers(60, 440), axis=st.integers(0, 2), seed=st.integers(0, 2**16))
def test_scp_keeps_the_box_and_never_increases_the_true_cost(k, axis, seed):
    x0, uc0, Rw, Ps, _ = window_at(axis, k, reversal_mm())
    pred = Predictor.from_model(MODELS[axis], CFG)
    z_warm = np.random.default_rng(seed).uniform(-1.5, 1.5, CFG.n_c)   # even outside
    res = solve_window(pred, PiqpQP(CFG.n_p, CFG.n_c, CFG.prox_weight), CFG, x0, uc0, Rw, Ps,
                       z_warm, np.zeros((CFG.n_p, CFG.n_c)))
    assert np.all(np.abs(res.z) <= 1.0)
    E = pred.errors(x0, uc0, Rw, Ps, res.z)
    assert res.cost_um2 == pytest.approx(float(E @ E), rel=1e-12)
    assert res.cost_um2 <= res.cost0_um2
    assert not res.failed


class _FailingQP:
    def solve(self, E, G, lo, hi, dd=None, weights=None):
        return np.zeros_like(lo), False


def test_failed_subproblem_falls_back_to_the_best_start_point():
    """Fallback: the shifted previous solution, or a start candidate if that is better."""
    x0, uc0, Rw, Ps, _ = window_at(0, 200, reversal_mm())
    pred = Predictor.from_model(MODELS[0], CFG)
    z_warm = np.linspace(-0.5, 0.5, CFG.n_c)
    res = solve_window(pred, _FailingQP(), CFG, x0, uc0, Rw, Ps, z_warm,
                       np.zeros((CFG.n_p, CFG.n_c)))
    assert res.failed
    z_best, J_best = best_start(pred, x0, uc0, Rw, Ps, z_warm, None)
    np.testing.assert_array_equal(res.z, z_best)
    E_warm = pred.errors(x0, uc0, Rw, Ps, z_warm)
    assert res.cost_um2 == J_best <= float(E_warm @ E_warm)


def test_scp_is_at_least_as_good_as_the_nlp_reference():
    """Same windows, same start points: SCP cost within 1 % of trust-constr's (or better)."""
    cfg = dataclasses.replace(CFG, n_p=40, n_c=40, n_apply=10, rest_samples=80)
    R = reversal_mm(n_rest=20, n_move=200, n_hold=40, amp_mm=0.2)
    m = MODELS[0]
    pred = Predictor.from_model(m, cfg)
    qp = CvxpySparseQP(pred.M, cfg.n_p, cfg.n_c, cfg.du_max_V, cfg.prox_weight)
    compared = 0
    for k in (60, 90, 110, 130, 160):
        x0, uc0, Rw, Ps, _ = window_at(0, k, R)
        Rw, Ps = Rw[:cfg.n_p], Ps[:cfg.n_p]
        z0 = np.zeros(cfg.n_c)
        scp = solve_window(pred, qp, cfg, x0, uc0, Rw, Ps, z0, np.zeros((cfg.n_p, cfg.n_c)))
        nlp = solve_window_nlp(pred, cfg, x0, uc0, Rw, Ps, z0)
        assert scp.cost0_um2 == nlp.cost0_um2
        if nlp.cost0_um2 > 1.0:
            compared += 1
        assert scp.cost_um2 <= 1.01 * nlp.cost_um2 + 1e-3
    assert compared >= 3


# --------------------------------------------------------------------------- whole trajectories
def test_split_at_rests_cuts_long_rests_n_p_before_the_motion_resumes():
    R = np.concatenate([np.zeros(10), np.linspace(0, 1, 50), np.ones(400),
                        np.linspace(1, 0, 50), np.zeros(100), np.linspace(0, 1, 30)])
    chunks = split_at_rests(R, CFG)
    # R[59] … R[460] are still (402 samples), R[461] moves: the cut leaves the new chunk
    # n_p still samples before its motion; the second rest (101 samples) is too short
    assert chunks == [(0, 460 - CFG.n_p), (460 - CFG.n_p, R.shape[0])]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=1, max_size=60))
def test_ramp_to_zero_respects_the_rate(values):
    u = np.concatenate([np.zeros(200), np.asarray(values)])
    u = np.clip(np.cumsum(np.clip(np.diff(np.concatenate([[0.0], u])), -0.03, 0.03)), -2, 2)
    r = ramp_to_zero(u, 0.03)
    assert r >= 0 and u[-1] == 0.0
    assert np.abs(np.diff(u)).max() <= 0.03 + 1e-12


def test_compensate_short_reversal_reduces_errors_and_keeps_the_rate_bound():
    ref = short_reference()
    comp = compensate(ref, MACHINE)              # the default: SCP, cvxpy + Clarabel
    assert comp.u_c_V.shape == (len(ref), 3)
    assert np.all(np.isfinite(comp.u_c_V))
    assert np.abs(np.diff(comp.u_c_V, axis=0)).max() <= CFG.du_max_V + 1e-9
    # the reported errors are those of the nominal model with this u_c (eq. 6-8)
    for j, m in enumerate(MODELS):
        P = simulate_axis(m, ref.position_mm[:, j], comp.u_c_V[:, j]).position_mm
        np.testing.assert_allclose(comp.error_comp_um[:, j], (ref.position_mm[:, j] - P) * 1e3)
        P0 = simulate_axis(m, ref.position_mm[:, j]).position_mm
        np.testing.assert_allclose(comp.error_none_um[:, j], (ref.position_mm[:, j] - P0) * 1e3)
    red = 1 - np.abs(comp.error_comp_um).max(0) / np.abs(comp.error_none_um).max(0)
    assert np.all(red >= 0.6), red
    assert comp.stats["axes"]["X"]["windows"] == -(-len(ref) // CFG.n_apply)
    import json
    json.dumps(comp.stats)


@pytest.mark.slow
def test_results_do_not_depend_on_the_executor():
    R = np.concatenate([reversal_mm(n_hold=400), reversal_mm(n_rest=0, amp_mm=-0.3)])
    n = R.shape[0]
    ref = Reference(t_s=np.arange(n) * 1e-3, position_mm=np.column_stack([R, R * 0.5, -R]),
                    line=np.zeros(n, dtype=np.int64), sample_period_s=1e-3)
    # planned from the model's own rest states (the re-solve in order)
    mach = dataclasses.replace(MACHINE, nmpfp=dataclasses.replace(MACHINE.nmpfp,
                                                                  start_scenarios=("model",)))
    a = compensate(ref, mach, solver="piqp")
    assert a.stats["axes"]["X"]["chunks"] == 2
    # the second chunk starts where the first really left the drive (not assumed at rest)
    s = split_at_rests(R, CFG)[1][0]
    for j, m in enumerate(MODELS):
        r = simulate_axis(m, ref.position_mm[:s + 1, j], a.u_c_V[:s + 1, j])
        x = np.array([r.position_mm[s], r.omega_rad_s[s], r.q_V[s - 1], ref.position_mm[s - 1, j]])
        c = solve_chunk(m, mach.nmpfp, ref.position_mm[s:, j].copy(), "piqp", j, s, True,
                        None if _settled(x, ref.position_mm[s, j]) else x)
        np.testing.assert_array_equal(a.u_c_V[s:, j], c.u_c_V)
    with cf.ThreadPoolExecutor(max_workers=3) as ex:
        b = compensate(ref, mach, solver="piqp", executor=ex)
    np.testing.assert_array_equal(a.u_c_V, b.u_c_V)
    assert np.abs(np.diff(a.u_c_V, axis=0)).max() <= CFG.du_max_V + 1e-9


def test_unknown_solver_is_rejected():
    with pytest.raises(ValueError, match="unknown NMPFP solver"):
        compensate(short_reference(), MACHINE, solver="ipopt")


def test_machine_file_rejects_a_rest_shorter_than_two_horizons():
    raw = copy.deepcopy(MACHINE.raw)
    raw["nmpfp"]["rest_samples"] = 150
    with pytest.raises(MachineFileError, match="rest_samples"):
        parse_machine(raw, "m.yaml")


def _contour_um(R_mm, P_mm, span=300):
    """Distance from each actual point to the reference polyline (obvious version)."""
    a, ab = R_mm[:-1], np.diff(R_mm, axis=0)
    L2 = np.maximum((ab * ab).sum(1), 1e-30)
    out = np.empty(len(P_mm))
    for k in range(len(P_mm)):
        lo, hi = max(0, k - span), min(len(ab), k + span)
        ap = P_mm[k] - a[lo:hi]
        t = np.clip((ap * ab[lo:hi]).sum(1) / L2[lo:hi], 0.0, 1.0)
        out[k] = np.sqrt((((ap - t[:, None] * ab[lo:hi]) ** 2).sum(1)).min())
    return out * 1e3


def test_circle_acceptance_on_the_nominal_model():
    """Issue 5 acceptance on samples/circle3d_ref.csv (about 10 s on one core)."""
    d = np.loadtxt(ROOT / "samples" / "circle3d_ref.csv", delimiter=",", skiprows=1)
    ref = Reference(t_s=d[:, 0], position_mm=d[:, 1:4], line=d[:, 4].astype(np.int64),
                    sample_period_s=1e-3)
    comp = compensate(ref, MACHINE)
    e0, e1 = np.abs(comp.error_none_um), np.abs(comp.error_comp_um)
    assert np.all(1 - e1.max(0) / e0.max(0) >= 0.75)
    assert np.all(1 - np.sqrt((e1 ** 2).mean(0)) / np.sqrt((e0 ** 2).mean(0)) >= 0.70)
    R = ref.position_mm
    c0 = _contour_um(R, R - comp.error_none_um * 1e-3).max()
    c1 = _contour_um(R, R - comp.error_comp_um * 1e-3).max()
    assert 1 - c1 / c0 >= 0.65
    assert np.abs(np.diff(comp.u_c_V, axis=0)).max() <= CFG.du_max_V + 1e-9
    assert sum(v["failed_windows"] for v in comp.stats["axes"].values()) == 0


def test_default_process_pool_gives_the_same_result():
    ref = short_reference()
    a = compensate(ref, MACHINE, solver="piqp", jobs=2)
    b = compensate(ref, MACHINE, solver="piqp", jobs=1)
    np.testing.assert_array_equal(a.u_c_V, b.u_c_V)


def test_polish_never_raises_the_window_cost():
    pred = Predictor.from_model(MODELS[0], CFG)
    qp = PiqpQP(CFG.n_p, CFG.n_c, CFG.prox_weight)
    polished = dataclasses.replace(CFG, polish_iterations=20)
    gained = 0
    for k in (150, 200, 250):
        x0, uc0, Rw, Ps, _ = window_at(0, k, reversal_mm())
        G = np.zeros((CFG.n_p, CFG.n_c))
        a = solve_window(pred, qp, CFG, x0, uc0, Rw, Ps, np.zeros(CFG.n_c), G)
        b = solve_window(pred, qp, polished, x0, uc0, Rw, Ps, np.zeros(CFG.n_c), G)
        E = pred.errors(x0, uc0, Rw, Ps, b.z)
        assert b.cost_um2 == pytest.approx(float(E @ E), rel=1e-12)
        assert b.cost_um2 <= a.cost_um2 and np.all(np.abs(b.z) <= 1.0)
        gained += b.cost_um2 < a.cost_um2
    assert gained >= 1


# --------------------------------------------------------------------------- DAQP warm start
@pytest.mark.parametrize("axis,k", [(0, 200), (1, 150), (2, 250)])
def test_daqp_warm_start_finds_the_cold_optimum_and_reset_forgets_it(axis, k):
    """The active-set guess (the previous SCP iteration's) changes where DAQP starts, not where
    it ends: a warm solve equals the cold one to rounding, from a right or a wrong guess
    (a wrong active set would move steps by O(1))."""
    z = np.random.default_rng(k).uniform(-0.3, 0.3, CFG.n_c)
    E, G, dd, pred = _linearisation(axis, k, z)
    lo, hi = np.maximum(-1.0, z - 2.0) - z, np.minimum(1.0, z + 2.0) - z
    cold, ok = DaqpQP(CFG.n_p, CFG.n_c, CFG.prox_weight).solve(E, G, lo, hi)
    assert ok
    qp = DaqpQP(CFG.n_p, CFG.n_c, CFG.prox_weight)
    qp.solve(E, G, lo, hi)
    assert qp._sense.any()                               # it remembers the active bounds
    again, _ = qp.solve(E, G, lo, hi)                    # right guess
    # to rounding: H is conditioned ~1e8 (λ = 1e-4), the free steps carry ~1e-7
    np.testing.assert_allclose(again, cold, rtol=0, atol=1e-6)
    other, _ = qp.solve(-E, G, lo, hi)                   # a wrong guess for this problem
    ref, _ = DaqpQP(CFG.n_p, CFG.n_c, CFG.prox_weight).solve(-E, G, lo, hi)
    np.testing.assert_allclose(other, ref, rtol=0, atol=1e-6)
    assert np.abs(G @ (other - ref)).max() <= 1e-4                  # µm
    qp.reset()
    assert not qp._sense.any()


def test_target_offset_moves_the_cost_target_and_zero_changes_nothing():
    """o = 0 is eq. (14) bit for bit; o = P_plant − P_model of a run (a plant with 30 %
    more friction than the model) makes the next run on that plant track better."""
    ref = short_reference()
    a = compensate(ref, MACHINE, solver="piqp")
    b = compensate(ref, MACHINE, solver="piqp", target_offset_mm=np.zeros((len(ref), 3)))
    np.testing.assert_array_equal(a.u_c_V, b.u_c_V)
    plant = [dataclasses.replace(m, friction=m.friction.scaled(1.3, False)) for m in MODELS]
    R = ref.position_mm
    o = np.column_stack([simulate_axis(p, R[:, j], a.u_c_V[:, j]).position_mm
                         - simulate_axis(m, R[:, j], a.u_c_V[:, j]).position_mm
                         for j, (p, m) in enumerate(zip(plant, MODELS))])
    c = compensate(ref, MACHINE, solver="piqp", target_offset_mm=o)
    before = np.array([np.abs(R[:, j] - simulate_axis(p, R[:, j], a.u_c_V[:, j]).position_mm).max()
                       for j, p in enumerate(plant)])
    after = np.array([np.abs(R[:, j] - simulate_axis(p, R[:, j], c.u_c_V[:, j]).position_mm).max()
                      for j, p in enumerate(plant)])
    assert np.all(after < 0.8 * before), (before, after)
    assert np.abs(np.diff(c.u_c_V, axis=0)).max() <= CFG.du_max_V + 1e-9
    with pytest.raises(ValueError, match="target_offset_mm"):
        compensate(ref, MACHINE, target_offset_mm=np.zeros((3, 3)))
