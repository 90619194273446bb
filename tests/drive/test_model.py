"""The feed-drive model of Section 2 against analytic values and the literal equations."""

from pathlib import Path

import numpy as np
import pytest
import scipy.signal

from dataclasses import replace

from postproc.drive import step
from postproc.drive.friction import (friction_tuple, stick_gain, stribeck, stribeck_derivatives,
                                     stribeck_scalar)
from postproc.drive.model import (axis_model, initial_state, simulate_axis,
                                  simulate_axis_position, zoh)

TS = 0.001


def reference_loop(axis, R, uc, friction=True):
    """Eqs. (2)-(5) and (7), step by step, exactly as written in the paper."""
    s, c = axis.servo, axis.controller
    Ac = np.array([[0.0, s.rg_mm_per_rad], [0.0, -s.B_kg_m2_per_s / s.J_kg_m2]])
    Bc = np.array([[0.0], [s.Ka_A_per_V * s.Kt_Nm_per_A / s.J_kg_m2]])
    Ad, Bd, *_ = scipy.signal.cont2discrete((Ac, Bc, np.eye(2), np.zeros((2, 1))), TS, "zoh")
    Ki = c.Kv_V_s_per_rad * TS / c.Tv_s
    n = len(R)
    x = np.array([R[0], 0.0])
    q_prev, R_prev = 0.0, R[0]
    P = np.empty(n)
    # the stick branch absorbs the step's momentum (stick: karnopp) or not (stick: paper)
    ks = Ad[1, 1] / Bd[1, 0] if axis.friction.stick == "karnopp" else 0.0
    fp = friction_tuple(axis.friction, ks)
    for k in range(n):
        P[k] = x[0]
        ev = (c.Kf * (R[k] - R_prev) / (TS * s.rg_mm_per_rad)
              + c.Kp_rad_per_mm_s * (R[k] - x[0]) - x[1])                 # eq. (4)
        q = q_prev + Ki * ev                                              # eq. (3)
        u = c.Kv_V_s_per_rad * ev + q                                     # eq. (5)
        d = stribeck_scalar(x[1], u + uc[k], fp) if friction else 0.0   # eq. (7)
        x = Ad @ x + Bd[:, 0] * (u + uc[k] - d)                           # eq. (2)
        q_prev, R_prev = q, R[k]
    return P


def reversal(n=1500, amp=2.0):
    t = np.arange(n) * TS
    return amp * np.sin(2 * np.pi * 1.0 * t)


@pytest.mark.parametrize("axis_name", ["X", "Y", "Z"])
def test_zoh_matches_scipy_cont2discrete(mill, axis_name):
    m = axis_model(mill.axis(axis_name), TS)
    Ad, Bd, *_ = scipy.signal.cont2discrete((m.Ac, m.Bc[:, None], np.eye(2), np.zeros((2, 1))),
                                            TS, "zoh")
    np.testing.assert_allclose(m.Ad, Ad, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(m.Bd, Bd[:, 0], rtol=1e-13, atol=1e-15)
    # and our own zoh() on a system with a known closed form: double integrator
    Ad2, Bd2 = zoh(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([0.0, 1.0]), 0.01)
    np.testing.assert_allclose(Ad2, [[1.0, 0.01], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(Bd2, [0.01**2 / 2, 0.01], atol=1e-15)


@pytest.mark.parametrize("axis_name", ["X", "Y", "Z"])
@pytest.mark.parametrize("friction", [True, False])
def test_closed_loop_matches_step_by_step_equations(mill, axis_name, friction):
    axis = mill.axis(axis_name)
    m = axis_model(axis, TS)
    R = reversal()
    uc = 0.05 * np.sin(np.arange(len(R)) * 0.01)
    P_ref = reference_loop(axis, R, uc, friction)
    P = simulate_axis(m, R, uc, friction=friction).position_mm
    np.testing.assert_allclose(P, P_ref, rtol=0, atol=1e-12)
    # the response is not trivial: friction makes a visible error at the reversal
    if friction:
        assert np.max(np.abs(R - P)) > 5e-3


def test_incremental_model_equals_closed_loop(mill):
    """Eq. (15) with Δu_c is eq. (6) with u_c = cumulative sum of Δu_c."""
    m = axis_model(mill.axis("Y"), TS)
    rng = np.random.default_rng(0)
    R = reversal(600)
    du = rng.uniform(-0.03, 0.03, len(R))
    uc = np.concatenate([[0.0], np.cumsum(du)[:-1]])    # u_c(k+1) = u_c(k) + Δu_c(k)
    resp = simulate_axis(m, R, uc)
    xt = np.array([R[0], 0.0, 0.0, R[0], 0.0])
    fp = m.friction_tuple
    F_inc = np.concatenate([m.F, [1.0]])
    for k in range(len(R)):
        assert abs(xt[0] - resp.position_mm[k]) < 1e-12
        ua = F_inc @ xt + m.g_R * R[k]
        d = stribeck_scalar(xt[1], ua, fp)
        xt = m.A_inc @ xt + m.B_inc * R[k] + m.D1 * du[k] + m.D2 * d


@pytest.mark.parametrize("axis_name", ["X", "Y", "Z"])
def test_following_error_without_feedforward_is_v_over_kp_rg(mill, axis_name):
    axis = mill.axis(axis_name)
    axis = replace(axis, controller=replace(axis.controller, Kf=0.0))
    m = axis_model(axis, TS)
    v = 10.0  # mm/s
    R = v * np.arange(20000) * TS
    r = simulate_axis(m, R, friction=False)
    expected = v / (axis.controller.Kp_rad_per_mm_s * axis.servo.rg_mm_per_rad)
    assert abs((R - r.position_mm)[-1] - expected) < 1e-6 * expected + 1e-9


@pytest.mark.parametrize("axis_name", ["X", "Y", "Z"])
def test_following_error_with_feedforward_and_friction_settles_to_zero(mill, axis_name):
    m = axis_model(mill.axis(axis_name), TS)
    v = 10.0
    R = v * np.arange(30000) * TS
    r = simulate_axis(m, R, friction=True)
    e = R - r.position_mm
    assert abs(e[-1]) < 1e-7          # the integrator carries the Coulomb friction
    assert np.max(np.abs(e)) > 1e-3   # ... but not before it has settled
    # the integrator ends up supplying the sliding friction plus viscous damping
    w = v / axis_model(mill.axis(axis_name), TS).rg_mm_per_rad
    s = mill.axis(axis_name).servo
    d = stribeck(np.array([w]), np.array([0.0]), mill.axis(axis_name).friction)[0]
    assert abs(r.u_V[-1] - (d + s.B_kg_m2_per_s * w / (s.Ka_A_per_V * s.Kt_Nm_per_A))) < 1e-6


def test_stiction_holds_the_axis_still(mill):
    axis = mill.axis("X")
    m = axis_model(axis, TS)
    R = np.full(500, 3.0)
    below = 0.9 * axis.friction.ds_pos_V
    r = simulate_axis(m, R, np.full(500, below))
    assert np.all(r.position_mm == 3.0) and np.all(r.omega_rad_s == 0.0)
    np.testing.assert_array_equal(r.friction_V, below)
    # above the static level the axis breaks away
    r2 = simulate_axis(m, R, np.full(500, 1.2 * axis.friction.ds_pos_V))
    assert np.max(np.abs(r2.position_mm - 3.0)) > 1e-4


def test_stribeck_branches(mill):
    # X has Ω1 = Ω2, so its sliding branch lies between the static and Coulomb levels
    # (with Ω1 != Ω2, as on Y and Z, the curve of eq. (7) may dip below Coulomb first).
    p = mill.axis("X").friction
    w = np.array([0.0, 0.1, -0.1, 0.0, 0.0, 0.5, 50.0, -0.5, -50.0])
    u = np.array([0.3, 5.0, -5.0, 5.0, -5.0, 0.0, 0.0, 0.0, 0.0])
    d = stribeck(w, u, p)
    assert d[0] == 0.3 and d[1] == p.ds_pos_V and d[2] == p.ds_neg_V
    assert d[3] == p.ds_pos_V and d[4] == p.ds_neg_V
    assert p.dc_pos_V < d[5] < p.ds_pos_V and p.ds_neg_V < d[7] < p.dc_neg_V
    assert abs(d[6] - p.dc_pos_V) < 1e-9 and abs(d[8] - p.dc_neg_V) < 1e-9
    scalar = [stribeck_scalar(a, b, friction_tuple(p)) for a, b in zip(w, u)]
    np.testing.assert_array_equal(d, scalar)


def test_stribeck_derivatives_match_finite_differences(mill):
    m = axis_model(mill.axis("Z"), TS)
    # with the stick gain, so that ∂d/∂ω inside the band is k_s, not 0
    fp = friction_tuple(m.friction, stick_gain(m.Ad, m.Bd, "karnopp"))
    for w, ua in [(0.7, 0.0), (-0.9, 0.1), (3.0, 1.0), (0.05, 0.1), (-5.0, -0.3), (0.0, 0.1)]:
        d, dw, du = stribeck_derivatives(w, ua, fp)
        h = 1e-7
        assert d == stribeck_scalar(w, ua, fp)
        fd_w = (stribeck_scalar(w + h, ua, fp) - stribeck_scalar(w - h, ua, fp)) / (2 * h)
        fd_u = (stribeck_scalar(w, ua + h, fp) - stribeck_scalar(w, ua - h, fp)) / (2 * h)
        assert abs(dw - fd_w) < 1e-6 * max(1.0, abs(dw)) and abs(du - fd_u) < 1e-6
    assert stribeck_derivatives(0.0, 0.1, fp)[1:] == (fp[9], 1.0)


def python_simulate(m, R, uc, friction=True):
    """The step of postproc.drive.step run by the Python interpreter, one call per sample."""
    S = step.step_coefficients(m.packed)
    x_p, x_w, x_q, x_r = initial_state(R[0])
    P, d = np.empty(len(R)), np.empty(len(R))
    for k in range(len(R)):
        P[k] = x_p
        _, d[k], x_p, x_w, x_q = step.step(S, m.friction_tuple, friction, x_p, x_w, x_q, x_r,
                                           R[k], uc[k])
        x_r = R[k]
    return P, d


@pytest.mark.parametrize("friction", [True, False])
def test_compiled_loop_is_the_python_step_bit_for_bit(mill, friction):
    """numba compiles the same step: no rounding difference (and no stale on-disk cache)."""
    m = axis_model(mill.axis("Z"), TS)
    R = reversal()
    uc = 0.05 * np.sin(np.arange(len(R)) * 0.01)
    P, d = python_simulate(m, R, uc, friction)
    r = simulate_axis(m, R, uc, friction=friction)
    np.testing.assert_array_equal(r.position_mm, P)
    np.testing.assert_array_equal(r.friction_V, d)
    assert np.any(d != 0.0) == friction


@pytest.mark.parametrize("friction", [True, False])
@pytest.mark.parametrize("travel_um", [0.0, 2.0])
def test_position_only_run_is_the_full_run_bit_for_bit(mill, friction, travel_um):
    """simulate_axis_position: the compiled loop told to write P only gives P of the full
    run and of the Python step, without u_c or with it, from rest or from a moving state."""
    a = mill.axis("Z")
    m = axis_model(replace(a, friction=replace(a.friction, presliding_um=travel_um)), TS)
    R = reversal()
    uc = 0.05 * np.sin(np.arange(len(R)) * 0.01)
    for u in (None, uc):
        P = simulate_axis_position(m, R, u, friction=friction)
        np.testing.assert_array_equal(P, simulate_axis(m, R, u, friction=friction).position_mm)
        if travel_um == 0.0:
            ref, _ = python_simulate(m, R, np.zeros(len(R)) if u is None else u, friction)
            np.testing.assert_array_equal(P, ref)
    x0 = np.array([R[700] - 0.01, 3.0, 0.2, R[699]])
    full = simulate_axis(m, R[700:], uc[700:], friction=friction, x0=x0).position_mm
    out = np.full(len(R), np.nan)
    got = simulate_axis_position(m, R[700:], uc[700:], friction=friction, x0=x0,
                                 out=out[700:])
    assert got.base is out
    np.testing.assert_array_equal(out[700:], full)
    assert np.isnan(out[:700]).all()
    with pytest.raises(ValueError, match="out must be"):
        simulate_axis_position(m, R, out=np.empty(len(R) - 1))
    with pytest.raises(ValueError, match="u_c_V has shape"):
        simulate_axis_position(m, R, uc[1:])


def test_optimiser_rollout_uses_the_drive_derivative(mill):
    """The coefficients the rollout returns are stribeck_derivatives along the motion."""
    from postproc.nmpfp import kernels

    m = axis_model(mill.axis("Y"), TS)
    R = reversal(400)
    n_c = 50
    du = np.zeros(n_c)
    P, G, dd = np.empty(len(R)), np.zeros((len(R), n_c)), np.empty((len(R), 2))
    x0 = initial_state(R[0])
    kernels.rollout(m.packed, np.asarray(m.friction_tuple), R, 0.0, du, x0, P, G, None, dd)
    r = simulate_axis(m, R)
    expected = np.array([stribeck_derivatives(w, u, m.friction_tuple)[1:]
                         for w, u in zip(r.omega_rad_s, r.u_V)])
    np.testing.assert_array_equal(dd, expected)
    # the window crosses both regimes, so both columns are exercised
    assert np.any(dd[:, 1] == 1.0) and np.any(dd[:, 0] < 0.0)


def test_tangent_step_is_the_derivative_of_the_step(mill):
    """tangent_control / tangent_advance against central differences of control / advance."""
    m = axis_model(mill.axis("X"), TS)
    S = step.step_coefficients(m.packed)
    x = np.array([1.0, 0.3, 0.2, 0.99])
    r, v = 1.01, 0.1
    dx = np.array([0.3, -0.7, 0.2])
    dv = 0.4
    h = 1e-6
    hi = step.advance(S, *(x[:3] + h * dx), x[3], r, v + h * dv)
    lo = step.advance(S, *(x[:3] - h * dx), x[3], r, v - h * dv)
    fd = (np.array(hi) - np.array(lo)) / (2 * h)
    np.testing.assert_allclose(step.tangent_advance(S, *dx, dv), fd, rtol=1e-6, atol=1e-9)
    fd_u = (step.control(S, *(x[:3] + h * dx), x[3], r)
            - step.control(S, *(x[:3] - h * dx), x[3], r)) / (2 * h)
    assert step.tangent_control(S, *dx, 0.0) == pytest.approx(fd_u, rel=1e-6)
    assert step.tangent_control(S, 0.0, 0.0, 0.0, 0.25) == 0.25


@pytest.mark.parametrize("module", ["postproc.plant.simulator", "postproc.drive.model",
                                    "postproc.evaluate.baselines", "postproc.identify.fit"])
def test_the_drive_physics_does_not_come_from_the_optimiser(module):
    """The judge (plant) and the other users get the physics from postproc.drive, not nmpfp."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = str(Path(__file__).resolve().parents[2])
    banned = ("postproc.nmpfp", "postproc.plant") if module.startswith("postproc.drive") \
        else ("postproc.nmpfp",)
    code = (f"import sys, {module}; "
            f"print(sorted(m for m in sys.modules if m.startswith({banned!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=root, env={**os.environ, "PYTHONPATH": root})
    assert out.stdout.strip() == "[]"


def test_compiled_kernels_are_cached_per_version_of_the_drive_sources(tmp_path):
    """numba keys a cached kernel on its own file only: the cache folder is named by the
    drive's sources, so an edit of an inlined drive function cannot run stale code."""
    from postproc.drive import _numba
    from postproc.drive import step as drive_step
    from postproc.nmpfp import kernels

    for kernel in (drive_step._simulate_fast, kernels._rollout_fast,
                   kernels._inverse_candidate_fast):
        cache_path = Path(kernel._cache._cache_path)
        own_file = Path(kernel.py_func.__code__.co_filename)
        assert cache_path.is_relative_to(_numba.kernel_cache_dir(own_file)), cache_path
    a, b = tmp_path / "friction.py", tmp_path / "step.py"
    a.write_text("x = 1\n")
    b.write_text("y = 2\n")
    key = _numba.source_key([a, b])
    assert _numba.source_key([b, a]) == key
    a.write_text("x = 3\n")
    assert _numba.source_key([a, b]) != key
