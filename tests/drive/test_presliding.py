"""The optional pre-sliding of the stick band (postproc.drive.friction.creep): analytic values,
the tangent-linear model against finite differences, and the machine file's key."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from postproc.config import load_machine
from postproc.drive import step
from postproc.drive.model import axis_model, initial_state, simulate_axis
from postproc.errors import MachineFileError

TS = 0.001
ROOT = Path(__file__).resolve().parents[2]


def soft(mill, name, travel_um):
    a = mill.axis(name)
    return axis_model(replace(a, friction=replace(a.friction, presliding_um=travel_um)), TS)


def test_absent_key_is_the_rigid_stick(mill):
    m = axis_model(mill.axis("X"), TS)
    assert m.friction.presliding_um == 0.0 and m.friction_tuple[10] == 0.0
    assert step.state_width(m.friction_tuple) == 4
    r = simulate_axis(m, np.zeros(50), np.full(50, 0.3))
    assert r.bristle_mm is None and np.all(r.position_mm == 0.0)   # the rigid stick holds


@pytest.mark.parametrize("travel_um", [0.5, 3.0, 8.0])
def test_a_push_below_break_away_creeps_by_the_spring(mill, travel_um):
    """u_c = 0.3 V at rest: the table moves 0.3 V / k at once, k = mean |d_s| / travel."""
    m = soft(mill, "X", travel_um)
    f = m.friction
    k = 0.5 * (f.ds_pos_V - f.ds_neg_V) / (travel_um * 1e-3)
    assert m.friction_tuple[10] == pytest.approx(k)
    n = 200
    uc = np.zeros(n)
    uc[100:] = 0.3
    r = simulate_axis(m, np.zeros(n), uc)
    assert np.all(r.position_mm[:101] == 0.0)
    assert r.position_mm[101] == pytest.approx(0.3 / k, rel=1e-12)
    np.testing.assert_allclose(r.bristle_mm[100:], (r.u_V + uc)[100:] / k, rtol=1e-12)
    assert np.all(np.abs(r.omega_rad_s) < 1e-12)        # it creeps, it does not slide


def test_the_integrator_takes_the_load_over_instead_of_winding_up(mill):
    """Under a held push the loop pulls the creeping table back to R and its integrator
    ends holding the push; the rigid stick never sees an error, so q stays 0."""
    n = 6000
    uc = np.full(n, 0.3)
    uc[:10] = 0.0
    soft_r = simulate_axis(soft(mill, "Y", 8.0), np.zeros(n), uc)
    rigid_r = simulate_axis(axis_model(mill.axis("Y"), TS), np.zeros(n), uc)
    assert abs(soft_r.position_mm[-1]) < 0.01 * abs(soft_r.position_mm[11])
    assert soft_r.q_V[-1] == pytest.approx(-0.3, abs=0.01)
    assert np.all(rigid_r.q_V == 0.0)


def test_break_away_still_happens_at_the_static_level(mill):
    m = soft(mill, "X", 3.0)
    n = 300
    uc = np.clip(np.arange(n) * 0.005, 0.0, None)         # ramps through d_s⁺
    r = simulate_axis(m, np.zeros(n), uc)
    moving = np.flatnonzero(r.omega_rad_s > 1e-9)
    assert moving.size and np.all(r.bristle_mm <= m.friction.ds_pos_V / m.friction_tuple[10]
                                  * (1 + 1e-12))
    k0 = moving[0]
    ua = uc + r.u_V
    assert ua[k0 - 1] > m.friction.ds_pos_V and np.all(ua[:k0 - 1] <= m.friction.ds_pos_V)
    # before it, the table crept by the spring alone, and the friction is at the level
    assert r.bristle_mm[k0 - 1] == pytest.approx(m.friction.ds_pos_V / m.friction_tuple[10])
    assert r.position_mm[k0 - 1] == pytest.approx(r.bristle_mm[k0 - 2], rel=1e-9)


def test_a_four_entry_state_gets_the_bristle_that_holds_it(mill):
    m = soft(mill, "Z", 2.0)
    fp = np.asarray(m.friction_tuple)
    x = np.array([1.0, 0.0, 0.2, 1.0])                    # settled, integrator holding 0.2 V
    w = step.at_rest_state(m.packed, fp, x)
    assert w.shape == (5,) and w[4] == pytest.approx(0.2 / fp[10])
    assert step.at_rest_state(m.packed, fp, initial_state(3.0))[4] == pytest.approx(0.0, abs=1e-15)
    # held where it is: the first step moves nothing
    r = simulate_axis(m, np.ones(5), x0=x)
    np.testing.assert_allclose(r.position_mm, 1.0, atol=1e-15)


@pytest.mark.parametrize("travel_um,moving", [(3.0, False), (3.0, True), (0.5, True)])
def test_rollout_jacobian_matches_finite_differences(mill, travel_um, moving):
    """The tangent-linear model with the bristle state: at a rest (the creep only) and
    through a start and a stop (stick, slip and the bristle's hand-over)."""
    from postproc.nmpfp import kernels

    m = soft(mill, "X", travel_um)
    fp = np.asarray(m.friction_tuple)
    n_p, n_c = 80, 40
    R = np.zeros(n_p)
    if moving:
        R[10:50] = 0.02 * (1 - np.cos(np.linspace(0, np.pi, 40)))
        R[50:] = R[49]
    x0 = step.at_rest_state(m.packed, fp, np.array([0.0, 0.0, 0.1, 0.0]))
    du = 0.004 * np.sin(np.arange(n_c) * 0.3)
    P, G = np.empty(n_p), np.zeros((n_p, n_c))
    xe = np.empty(5)
    kernels.rollout(m.packed, fp, R, 0.05, du, x0, P, G, xe)
    assert np.any(G != 0.0)
    h = 1e-7
    for j in range(0, n_c, 7):
        hi, lo = np.empty(n_p), np.empty(n_p)
        e = np.zeros(n_c)
        e[j] = h
        kernels.rollout(m.packed, fp, R, 0.05, du + e, x0, hi)
        kernels.rollout(m.packed, fp, R, 0.05, du - e, x0, lo)
        np.testing.assert_allclose(G[:, j], (hi - lo) / (2 * h), rtol=1e-4, atol=1e-9)
    # and the rollout is the model's simulation, creep included
    uc = 0.05 + np.concatenate([[0.0], np.cumsum(du), np.full(n_p - n_c - 1, du.sum())])
    r = simulate_axis(m, R, uc, x0=x0)
    np.testing.assert_allclose(P[:-1], r.position_mm[1:], rtol=0, atol=1e-15)
    assert xe[4] == pytest.approx(r.bristle_mm[-1], abs=1e-18)


def _machine_text(edit):
    text = (ROOT / "machines" / "mill.yaml").read_text()
    return edit(text)


@pytest.mark.parametrize("value,match", [
    ("-1.0", r"axes\.X\.friction\.presliding_um.*must be in \[0, 50\].*-1"),
    ("40.0", r"axes\.X\.friction\.presliding_um.*must be at most 19\.\d µm on axis X"),
    ("'soft'", r"axes\.X\.friction\.presliding_um.*must be a number"),
])
def test_presliding_key_is_validated_at_load(tmp_path, value, match):
    p = tmp_path / "m.yaml"
    p.write_text(_machine_text(lambda t: t.replace(
        "      omega_zero_rad_s: 0.2     # rad/s, Ω_ω",
        f"      omega_zero_rad_s: 0.2     # rad/s, Ω_ω\n      presliding_um: {value}", 1)))
    with pytest.raises(MachineFileError, match=match):
        load_machine(p)


def test_presliding_key_is_read(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text(_machine_text(lambda t: t.replace(
        "      omega_zero_rad_s: 0.2     # rad/s, Ω_ω",
        "      omega_zero_rad_s: 0.2     # rad/s, Ω_ω\n      presliding_um: 2.5", 1)))
    m = load_machine(p)
    assert [a.friction.presliding_um for a in m.axes] == [2.5, 0.0, 0.0]
    assert m.axes[0].friction.scaled(1.1).presliding_um == 2.5


@pytest.mark.parametrize("value,match", [
    ("[0.0, 0.0]", "travels must be distinct"),
    ("[0.0, 60.0]", r"must be a list of 0 to 5 pre-sliding travels"),
    ("[0.0, 19.0]", r"nmpfp\.presliding_scenarios_um.*at most 17\.\d µm on axis Z"),
])
def test_presliding_scenarios_are_validated_at_load(tmp_path, value, match):
    p = tmp_path / "m.yaml"
    p.write_text(_machine_text(lambda t: t.replace(
        "nmpfp:", f"nmpfp:\n  presliding_scenarios_um: {value}", 1)))
    with pytest.raises(MachineFileError, match=match):
        load_machine(p)
