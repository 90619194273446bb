"""Tests of the friction-scale robust cost (``nmpfp.friction_scales``, postproc.nmpfp.predict):
the stacked predictor, its Jacobian, the multi-model subproblems and the machine-file key."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from postproc.errors import MachineFileError
from postproc.config import load_machine, parse_machine
from postproc.nmpfp.compensate import solve_chunk
from postproc.drive.model import machine_models, simulate_axis
from postproc.nmpfp.predict import Predictor
from postproc.nmpfp.qp import CvxpyQP, CvxpySparseQP, PiqpQP

ROOT = Path(__file__).resolve().parents[2]
MACHINE = load_machine(ROOT / "machines" / "mill.yaml")
SCALES = (0.9, 1.0, 1.1)
CFG1 = dataclasses.replace(MACHINE.nmpfp, rest_weight=0.0)   # the paper's cost, eq. (14)
CFG3 = dataclasses.replace(CFG1, friction_scales=SCALES)
MODELS = machine_models(MACHINE)


def reversal_mm(n_rest=50, n_move=400, n_hold=150, amp_mm=0.5):
    t = np.arange(n_move) / n_move
    return np.concatenate([np.zeros(n_rest), amp_mm * 0.5 * (1.0 - np.cos(2.0 * np.pi * t)),
                           np.zeros(n_hold)])


def window(axis, k, scale=1.0):
    """State of the model with friction × scale at sample k of the uncompensated reversal."""
    m = dataclasses.replace(MODELS[axis], friction=MODELS[axis].friction.scaled(scale))
    R = np.concatenate([reversal_mm(), np.zeros(CFG1.n_p + 1)])
    act = simulate_axis(m, R)
    ideal = simulate_axis(m, R, friction=False)
    x0 = np.array([act.position_mm[k], act.omega_rad_s[k], act.q_V[k - 1], R[k - 1]])
    return x0, R[k:k + CFG1.n_p], ideal.position_mm[k + 1:k + CFG1.n_p + 1]


@pytest.mark.parametrize("axis", [0, 2])
def test_stacked_errors_are_each_models_errors_over_sqrt_m(axis):
    k = 250
    xs = np.array([window(axis, k, s)[0] for s in SCALES])
    _, Rw, Ps = window(axis, k)
    z = np.random.default_rng(axis).uniform(-1, 1, CFG1.n_c)
    p3 = Predictor.from_model(MODELS[axis], CFG3)
    assert p3.n_models == 3 and p3.nominal == 1 and p3.n_rows == 3 * CFG1.n_p
    E3 = p3.errors(xs, 0.1, Rw, Ps, z)
    for i, s in enumerate(SCALES):
        m = dataclasses.replace(MODELS[axis], friction=MODELS[axis].friction.scaled(s))
        Ei = Predictor.from_model(m, CFG1).errors(xs[i], 0.1, Rw, Ps, z)
        np.testing.assert_allclose(E3[i * CFG1.n_p:(i + 1) * CFG1.n_p], Ei / np.sqrt(3),
                                   rtol=1e-12, atol=1e-12)
    # the models differ at a reversal, or the robust cost would be the nominal one
    assert np.abs(E3[:CFG1.n_p] - E3[2 * CFG1.n_p:]).max() > 1e-3
    # one scale is the paper's predictor exactly
    p1 = Predictor.from_model(MODELS[axis], CFG1)
    np.testing.assert_array_equal(p1.errors(xs[1], 0.1, Rw, Ps, z),
                                  Predictor(p1.M, p1.fp, p1.n_p, p1.n_c, p1.du_max_V)
                                  .errors(xs[1], 0.1, Rw, Ps, z))


def test_stacked_jacobian_matches_finite_differences():
    axis, k = 1, 240
    xs = np.array([window(axis, k, s)[0] for s in SCALES])
    _, Rw, Ps = window(axis, k)
    p3 = Predictor.from_model(MODELS[axis], CFG3)
    z = np.random.default_rng(3).uniform(-0.5, 0.5, CFG1.n_c)
    G = np.zeros((p3.n_rows, CFG1.n_c))
    E = p3.errors(xs, 0.0, Rw, Ps, z, G)
    h = 1e-6
    for j in (0, 5, 40):
        dz = np.zeros_like(z)
        dz[j] = h
        fd = (p3.errors(xs, 0.0, Rw, Ps, z + dz) - E) / h
        np.testing.assert_allclose(G[:, j], fd, atol=1e-3 * max(1.0, np.abs(fd).max()))


def solve_three_ways(cfg, axis, k, uc0_V):
    """The window's subproblem under ``cfg`` (scales SCALES) by the dense PIQP reference and
    the sparse and condensed cvxpy forms: (reference step, [sparse, condensed] steps with
    their ok flags, cost function)."""
    xs = np.array([window(axis, k, s)[0] for s in SCALES])
    _, Rw, Ps = window(axis, k)
    p = Predictor.from_model(MODELS[axis], cfg)
    G = np.zeros((p.n_rows, CFG1.n_c))
    dd = np.empty((p.n_rows, 2))
    E = p.errors(xs, uc0_V, Rw, Ps, np.zeros(CFG1.n_c), G, dd)
    lo, hi = -np.ones(CFG1.n_c), np.ones(CFG1.n_c)
    lam = CFG1.prox_weight
    weights = p.input_weights(xs, Rw) if p.weighted else None
    ref, ok = PiqpQP(CFG1.n_p, CFG1.n_c, lam).solve(E, G, lo, hi, dd)
    assert ok
    steps = [qp.solve(E, G, lo, hi, dd, weights)
             for qp in (CvxpySparseQP(p.M, CFG1.n_p, CFG1.n_c, CFG1.du_max_V, lam,
                                      n_models=p.n_models, weighted=p.weighted),
                        CvxpyQP(CFG1.n_p, CFG1.n_c, lam, n_models=p.n_blocks))]
    cost = lambda x: np.sum((E + G @ x) ** 2) + lam * np.sum(x ** 2)   # noqa: E731
    return ref, steps, cost


def test_multi_model_subproblems_agree():
    """Sparse (dynamics as constraints), condensed and dense forms of the robust QP."""
    ref, steps, cost = solve_three_ways(CFG3, 0, 250, 0.0)
    for d, ok in steps:
        assert ok
        assert cost(d) == pytest.approx(cost(ref), rel=1e-4, abs=1e-4)
        assert cost(d) < 0.9 * cost(np.zeros_like(d))


@pytest.mark.parametrize("axis", [0, 2])
def test_robust_chunk_lowers_the_mean_cost_over_the_scales(axis):
    """On one reversal, the averaged cost lowers the friction-induced error energy averaged
    over the three friction models compared with the nominal cost (what it optimises,
    window by window), and costs more on the nominal model alone (the price)."""
    R = reversal_mm(amp_mm=0.8)
    mean, nominal = {}, {}
    for name, cfg in (("nominal", CFG1), ("robust", CFG3)):
        uc = solve_chunk(MODELS[axis], cfg, R, "piqp", axis).u_c_V
        errs = []
        for s in SCALES:
            m = dataclasses.replace(MODELS[axis], friction=MODELS[axis].friction.scaled(s))
            ideal = simulate_axis(m, R, friction=False).position_mm
            errs.append(np.sum((simulate_axis(m, R, uc).position_mm - ideal) ** 2))
        mean[name], nominal[name] = np.mean(errs), errs[1]
        assert np.all(np.abs(np.diff(uc)) <= cfg.du_max_V * (1 + 1e-9))
    assert mean["robust"] < mean["nominal"]
    assert nominal["robust"] > nominal["nominal"]


@pytest.mark.parametrize("value, word", [([], "1 to 5"), ([0.9, 1.1], "within 0.05 of 1"),
                                         ([1.0, 1.0], "distinct"), ([0.3, 1.0], r"\[0.5, 2\]"),
                                         ("1.0", "list"), ([1.0, True], "list")])
def test_friction_scales_validated(value, word):
    raw = copy.deepcopy(MACHINE.raw)
    raw["nmpfp"]["friction_scales"] = value
    with pytest.raises(MachineFileError, match=word) as info:
        parse_machine(raw, "m.yaml")
    assert "nmpfp.friction_scales" in str(info.value)


def test_friction_scales_default_is_the_papers_cost():
    assert MACHINE.nmpfp.friction_scales == (1.0,)
    raw = copy.deepcopy(MACHINE.raw)
    raw["nmpfp"]["friction_scales"] = [0.9, 1, 1.1]
    assert parse_machine(raw, "m.yaml").nmpfp.friction_scales == SCALES


# --------------------------------------------------------------------------- input weight
def test_input_weight_rows_are_the_weighted_compensation():
    axis, k = 0, 250
    cfg = dataclasses.replace(CFG1, input_weight=0.25)
    x0, Rw, Ps = window(axis, k)
    p = Predictor.from_model(MODELS[axis], cfg)
    assert p.n_blocks == 2 and p.n_rows == 2 * CFG1.n_p
    z = np.random.default_rng(7).uniform(-1, 1, CFG1.n_c)
    G = np.zeros((p.n_rows, CFG1.n_c))
    dd = np.empty((p.n_rows, 2))
    E = p.errors(x0, 0.2, Rw, Ps, z, G, dd)
    # the slow, obvious u_c(k … k+n_p-1) of eq. (15), held after n_c (eq. 13)
    uc = 0.2 + CFG1.du_max_V * np.concatenate([[0.0], np.cumsum(z)])[:CFG1.n_p]
    np.testing.assert_allclose(E[CFG1.n_p:], 0.5 * uc, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(E[:CFG1.n_p], Predictor.from_model(MODELS[axis], CFG1)
                                  .errors(x0, 0.2, Rw, Ps, z))
    h = 1e-6
    for j in (0, 30):
        dz = np.zeros_like(z)
        dz[j] = h
        fd = (p.errors(x0, 0.2, Rw, Ps, z + dz) - E) / h
        np.testing.assert_allclose(G[:, j], fd, atol=1e-3 * max(1.0, np.abs(fd).max()))
    assert np.all(dd[CFG1.n_p:] == 0.0)


@pytest.mark.parametrize("k, rest_weight", [(240, 0.0), (420, 1.0)])
def test_input_weight_subproblems_agree(k, rest_weight):
    """The sparse, condensed and dense subproblems solve the same weighted QP; at k = 420
    the reference stops inside the window, so the weights change along it."""
    cfg = dataclasses.replace(CFG3, input_weight=0.1, rest_weight=rest_weight)
    ref, steps, cost = solve_three_ways(cfg, 2, k, 0.3)
    for d, ok in steps:
        assert ok and cost(d) == pytest.approx(cost(ref), rel=1e-4, abs=1e-4)
    # u_c(k) = 0.3 V is weighted: the step lowers it
    assert ref[0] < 0


def test_rest_weights_are_the_still_samples():
    """√μ_i = √(μ + μ_rest) where R(k+i) = R(k+i-1), else √μ, with R(k-1) from the state."""
    cfg = dataclasses.replace(CFG1, input_weight=0.25, rest_weight=2.0)
    p = Predictor.from_model(MODELS[0], cfg)
    for k in (10, 60, 420, 449, 450, 451, 470):
        x0, Rw, _ = window(0, k)
        R_prev = x0[3]
        want = []
        for r in Rw:          # the slow, obvious loop
            want.append(np.sqrt(0.25 + 2.0) if r == R_prev else 0.5)
            R_prev = r
        np.testing.assert_array_equal(p.input_weights(x0, Rw), want)
    # both kinds occur in these windows, or the test would not mean much
    x0, Rw, _ = window(0, 420)
    assert len(set(p.input_weights(x0, Rw).tolist())) == 2


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rest_weight_returns_u_c_to_zero_on_a_still_reference(axis):
    """A 250-sample hold (shorter than rest_samples, so no chunk ramp): with the paper's cost
    u_c wanders inside the static band, where eq. (7) sticks and nothing costs; with the rest
    weight it is zero there (but where it buys error), and the predicted errors are no worse."""
    R = np.concatenate([reversal_mm(n_hold=250), reversal_mm(n_rest=0, amp_mm=-0.3, n_hold=150)])
    hold = slice(480, 661)                 # the reference is still over 451 … 699
    assert np.all(np.diff(R[hold]) == 0.0)
    ideal = simulate_axis(MODELS[axis], R, friction=False).position_mm
    uc, emax = {}, {}
    for rw in (0.0, 1.0):
        cfg = dataclasses.replace(CFG1, rest_weight=rw)
        uc[rw] = solve_chunk(MODELS[axis], cfg, R.copy(), "piqp", axis).u_c_V
        P = simulate_axis(MODELS[axis], R, uc[rw]).position_mm
        emax[rw] = np.abs(P - ideal).max() * 1e3
    # (median: on Z the optimiser still spends u_c on a settling error for a few samples)
    assert np.median(np.abs(uc[0.0][hold])) > 0.1
    assert np.median(np.abs(uc[1.0][hold])) <= 0.01
    assert emax[1.0] <= emax[0.0] + 0.1, emax
    assert MACHINE.nmpfp.rest_weight == 1.0       # and it is the machine file's setting


def test_input_weight_validated():
    raw = copy.deepcopy(MACHINE.raw)
    raw["nmpfp"]["input_weight"] = -0.1
    with pytest.raises(MachineFileError, match="input_weight"):
        parse_machine(raw, "m.yaml")
    assert MACHINE.nmpfp.input_weight == 0.0


# --------------------------------------------------------------------------- start points
def test_at_rest_no_start_candidate_wins_on_rounding():
    """Reference still over the whole horizon: in the stick model every u_c inside the
    static band costs the same (J ~ 1e-19 µm², rounding), so u_c must stay put instead of
    jumping to a break-away level (which on a real drive moves it by pre-sliding)."""
    from postproc.drive import step
    from postproc.drive.model import initial_state
    from postproc.nmpfp.scp import best_start, solve_window, tracking_increments

    m = MODELS[0]
    R = np.full(CFG1.n_p, 20.0)
    x0 = initial_state(20.0)
    Ps = step.simulate(m.packed, None, np.full(CFG1.n_p + 1, 20.0), np.zeros(CFG1.n_p + 1),
                       x0)[0][1:]
    fr = m.friction
    targets = np.array([np.full(CFG1.n_c, v) for v in (fr.ds_pos_V, fr.ds_neg_V, 0.0)])
    pred = Predictor.from_model(m, CFG1)
    z, J = best_start(pred, x0, 0.0, R, Ps, np.zeros(CFG1.n_c), targets, None,
                      CFG1.tolerance_um2)
    assert J < 1e-12 and np.all(z == 0.0)
    res = solve_window(pred, PiqpQP(CFG1.n_p, CFG1.n_c, CFG1.prox_weight), CFG1, x0, 0.0, R, Ps,
                       np.zeros(CFG1.n_c), np.zeros((CFG1.n_p, CFG1.n_c)), targets)
    assert np.all(res.z == 0.0)
    # and the candidates do cost the same there (what made the choice arbitrary)
    for t in targets:
        zt = tracking_increments(0.0, t, CFG1.du_max_V)
        E = pred.errors(x0, 0.0, R, Ps, zt)
        assert float(E @ E) < 1e-12


def test_static_levels_scale_only_the_break_away_levels():
    """friction_scales_levels: static -> each model's d_s± scaled, d_c± as in Table 1."""
    cfg = dataclasses.replace(CFG1, friction_scales=(0.97, 1.0, 1.03),
                              friction_scales_levels="static")
    p = Predictor.from_model(MODELS[2], cfg)
    f = MODELS[2].friction
    np.testing.assert_allclose(p.fps[:, 0], [0.97 * f.ds_pos_V, f.ds_pos_V, 1.03 * f.ds_pos_V])
    np.testing.assert_allclose(p.fps[:, 1], [0.97 * f.ds_neg_V, f.ds_neg_V, 1.03 * f.ds_neg_V])
    np.testing.assert_array_equal(p.fps[:, 2], f.dc_pos_V)
    np.testing.assert_array_equal(p.fps[:, 3], f.dc_neg_V)
    s = f.scaled(1.03, static_only=True)
    assert (s.ds_pos_V, s.dc_pos_V) == (pytest.approx(1.03 * f.ds_pos_V), f.dc_pos_V)
    # and the same for the start states of chunk restarts
    xs = dataclasses.replace(MODELS[2], friction=s)
    assert xs.friction.dc_neg_V == f.dc_neg_V


def test_friction_scales_levels_validated():
    raw = copy.deepcopy(MACHINE.raw)
    raw["nmpfp"]["friction_scales_levels"] = "coulomb"
    with pytest.raises(MachineFileError, match=r"nmpfp\.friction_scales_levels.*'all' or "
                                               r"'static'.*'coulomb'"):
        parse_machine(raw, "m.yaml")


# --------------------------------------------------------------------------- start scenarios
def test_start_scenarios_are_the_models_state_and_settled_held_levels():
    from postproc.nmpfp.compensate import start_scenarios
    cfg = dataclasses.replace(CFG3, start_scenarios=("model", 0.0, 0.5))
    R = np.concatenate([np.zeros(10), np.linspace(0.0, -0.2, 50), np.full(400, -0.2)])
    s = 300
    x = np.array([[-0.2 + 1e-3 * i, 0.0, 0.3 + 0.1 * i, -0.2] for i in range(3)])
    xs = start_scenarios(x, R, s, MODELS[0], cfg)
    assert xs.shape == (9, 4)
    np.testing.assert_array_equal(xs[:3], x)                       # "model": its own state
    dc_neg = Predictor.from_model(MODELS[0], cfg).fps[:, 3]        # the last motion went −
    assert np.all(dc_neg < 0)
    for b, h in ((1, 0.0), (2, 0.5)):
        blk = xs[3 * b:3 * b + 3]
        np.testing.assert_array_equal(blk[:, [0, 1, 3]], [[-0.2, 0.0, -0.2]] * 3)
        np.testing.assert_allclose(blk[:, 2], h * dc_neg)
    # after a motion in + the held level is d_c+; without a "model" entry x is not needed
    xs_up = start_scenarios(None, -R, s, MODELS[0], dataclasses.replace(cfg,
                                                                        start_scenarios=(0.5,)))
    np.testing.assert_allclose(xs_up[:, 2], 0.5 * Predictor.from_model(MODELS[0], cfg).fps[:, 2])


@pytest.mark.parametrize("axis", [0, 2])
def test_scenario_predictor_stacks_each_start_state(axis):
    k = 250
    x_a = window(axis, k)[0]
    _, Rw, Ps = window(axis, k)
    x_b = x_a.copy()
    x_b[2] += 0.3                                   # the same drive, its integrator elsewhere
    z = np.random.default_rng(axis).uniform(-1, 1, CFG1.n_c)
    p1 = Predictor.from_model(MODELS[axis], CFG1)
    p2 = p1.with_start_scenarios(2, nominal_scenario=1)
    assert p2.n_models == 2 and p2.nominal == 1 and p1.with_start_scenarios(1) is p1
    E2 = p2.errors(np.array([x_a, x_b]), 0.1, Rw, Ps, z)
    for i, x in enumerate((x_a, x_b)):
        np.testing.assert_allclose(E2[i * CFG1.n_p:(i + 1) * CFG1.n_p],
                                   p1.errors(x, 0.1, Rw, Ps, z) / np.sqrt(2), rtol=1e-12,
                                   atol=1e-12)
    assert np.abs(E2[:CFG1.n_p] - E2[CFG1.n_p:]).max() > 1e-3


@pytest.mark.parametrize("value, word", [([], "1 to 5"), (["model", "model"], "distinct"),
                                         ([1.5], "list"), (["rest"], "list"), ("model", "list"),
                                         ([True], "list")])
def test_start_scenarios_validated(value, word):
    raw = copy.deepcopy(MACHINE.raw)
    raw["nmpfp"]["start_scenarios"] = value
    with pytest.raises(MachineFileError, match=word) as info:
        parse_machine(raw, "m.yaml")
    assert "nmpfp.start_scenarios" in str(info.value)


def test_start_scenarios_key_reads_model_and_numbers():
    raw = copy.deepcopy(MACHINE.raw)
    raw["nmpfp"]["start_scenarios"] = ["model", 0, 0.5]
    assert parse_machine(raw, "m.yaml").nmpfp.start_scenarios == ("model", 0.0, 0.5)


def _two_starts():
    from postproc.canon import Reference
    R = np.concatenate([reversal_mm(n_hold=400), reversal_mm(n_rest=0, amp_mm=-0.3)])
    n = R.shape[0]
    return R, Reference(t_s=np.arange(n) * 1e-3, position_mm=np.column_stack([R, R * 0.5, -R]),
                        line=np.zeros(n, dtype=np.int64), sample_period_s=1e-3)


@pytest.mark.slow
def test_settled_scenarios_are_solved_ahead_and_model_ones_again():
    """Settled start scenarios depend on the reference only: every chunk is solved once,
    from them; with "model" among them every later chunk is solved again from the stack."""
    from postproc.nmpfp.compensate import compensate, split_at_rests, start_scenarios
    R, ref = _two_starts()
    cfg = dataclasses.replace(MACHINE.nmpfp, start_scenarios=(0.0, 0.5))
    mach = dataclasses.replace(MACHINE, nmpfp=cfg)
    a = compensate(ref, mach, solver="piqp")
    assert a.stats["chunks_resolved"] == 0
    s = split_at_rests(R, cfg)[1][0]
    for j, m in enumerate(MODELS):
        xs = start_scenarios(None, ref.position_mm[:, j], s, m, cfg)
        c = solve_chunk(m, cfg, ref.position_mm[s:, j].copy(), "piqp", j, s, True, xs)
        np.testing.assert_array_equal(a.u_c_V[s:, j], c.u_c_V)
        # the prediction takes the rest to end settled too: the chunk simulated from there
        x_rest = np.array([R[s - 1] * (1, 0.5, -1)[j], 0.0, 0.0, R[s - 1] * (1, 0.5, -1)[j]])
        P = simulate_axis(m, ref.position_mm[s:, j], a.u_c_V[s:, j], x0=x_rest).position_mm
        np.testing.assert_allclose(a.error_comp_um[s:, j], (ref.position_mm[s:, j] - P) * 1e3)
    import concurrent.futures as cf
    with cf.ThreadPoolExecutor(max_workers=2) as ex:
        np.testing.assert_array_equal(compensate(ref, mach, solver="piqp", executor=ex).u_c_V,
                                      a.u_c_V)
    # the held scenario changes the start: a plan from the settled rest alone differs
    one = compensate(ref, dataclasses.replace(
        MACHINE, nmpfp=dataclasses.replace(cfg, start_scenarios=(0.0,))), solver="piqp")
    assert np.abs(one.u_c_V[s:] - a.u_c_V[s:]).max() > 1e-3
    assert np.abs(np.diff(a.u_c_V, axis=0)).max() <= cfg.du_max_V + 1e-9
    b = compensate(ref, dataclasses.replace(
        MACHINE, nmpfp=dataclasses.replace(cfg, start_scenarios=("model", 0.0))), solver="piqp")
    assert b.stats["chunks_resolved"] == 3


def test_identical_scenarios_give_the_single_state_plan():
    """Two copies of one start state average to that state's cost: the same plan."""
    R, _ = _two_starts()
    m = MODELS[0]
    cfg = dataclasses.replace(CFG1, start_scenarios=(0.0, 0.5), rest_weight=1.0)
    Rc = R[:700].copy()
    x = np.array([[Rc[0], 0.0, 0.1, Rc[0]]])
    one = solve_chunk(m, cfg, Rc, "piqp", 0, 0, True, x)
    two = solve_chunk(m, cfg, Rc, "piqp", 0, 0, True, np.concatenate([x, x]))
    np.testing.assert_allclose(two.u_c_V, one.u_c_V, atol=1e-6)
