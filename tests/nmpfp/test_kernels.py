"""The optimiser's compiled start-point loops against their obvious Python form."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from postproc.nmpfp import kernels


def obvious_tracking(uc0_V, target_V, du_max_V):
    """The reference: step towards each target, clipped to the rate bound, one by one."""
    z = []
    u = uc0_V
    for t in target_V:
        step = min(max((t - u) / du_max_V, -1.0), 1.0)
        z.append(step)
        u += step * du_max_V
    return np.array(z)


@settings(max_examples=60, deadline=None)
@given(uc0=st.floats(-1.5, 1.5), seed=st.integers(0, 2**31 - 1),
       du=st.floats(1e-3, 0.1), n=st.integers(1, 120))
def test_tracking_increments_match_the_obvious_loop(uc0, seed, du, n):
    target = np.random.default_rng(seed).uniform(-1.2, 1.2, n)
    z = kernels.tracking_increments(uc0, target, du)
    ref = obvious_tracking(uc0, target, du)
    assert z.shape == (n,)
    np.testing.assert_array_equal(z, ref)          # same float operations, same bits
    assert np.all(np.abs(z) <= 1.0)


def test_tracking_reaches_a_far_target_at_the_rate_limit():
    z = kernels.tracking_increments(0.0, np.full(50, 0.6), 0.03)
    np.testing.assert_allclose(z[:20], 1.0)
    np.testing.assert_allclose(0.03 * np.cumsum(z)[-1], 0.6, atol=1e-12)
    assert np.all(np.abs(z[21:]) < 1e-9)


def array_form_window_errors(M, fp, R, uc0, z, du_max, x0, Pstar, s):
    """The reference for :func:`kernels.window_errors`: :func:`kernels.rollout` and the
    window's scaling and input-weight block in numpy, operation for operation."""
    n_p, n_c = R.shape[0], z.shape[0]
    P = np.empty(n_p)
    G = np.empty((n_p, n_c))
    dd = np.empty((n_p, 2))
    kernels.rollout(M, fp, R, float(uc0), z * du_max, x0, P, G, None, dd)
    G *= 1e3 * du_max
    E = (P - Pstar) * 1e3
    if s is None:
        return E, G, dd
    U = np.empty(n_p)
    U[0] = 0.0
    U[1:] = np.cumsum(np.concatenate([z, np.zeros(max(0, n_p - 1 - n_c))])[:n_p - 1])
    U = s * (uc0 + du_max * U)
    G_w = np.tril(np.ones((n_p, n_c)), -1) * (s * du_max)[:, None]
    return (np.concatenate([E, U]), np.vstack([G, G_w]),
            np.vstack([dd, np.zeros((n_p, 2))]))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n_c=st.sampled_from([10, 60, 100]),
       weighted=st.booleans(), stuck=st.booleans())
def test_window_errors_match_the_array_form(seed, n_c, weighted, stuck):
    """E, G and eq. (7)'s derivatives bit for bit, through starts, stops and rests."""
    from pathlib import Path

    from postproc.config import load_machine
    from postproc.drive.model import machine_models

    rng = np.random.default_rng(seed)
    model = machine_models(load_machine(Path(__file__).parents[2] / "machines" / "mill.yaml"))[0]
    n_p = 100
    v = rng.uniform(-20.0, 20.0) * np.maximum(0.0, np.sin(np.linspace(0, 3 * np.pi, n_p)))
    R = 5.0 + np.cumsum(v) * 1e-3 if not stuck else np.full(n_p, 5.0)
    x0 = np.array([R[0] + rng.normal(0, 2e-3), rng.normal(0, 1e-2), rng.normal(0, 0.3), R[0]])
    Pstar = R + rng.normal(0, 1e-3, n_p)
    z = rng.uniform(-1.0, 1.0, n_c)
    uc0, du = rng.uniform(-1.0, 1.0), 0.03
    s = np.sqrt(rng.uniform(0, 1) + (rng.random(n_p) < 0.5)) if weighted else None
    M, fp = model.packed, np.asarray(model.friction_tuple, dtype=float)
    rows = n_p * (2 if weighted else 1)
    E, G, dd = np.empty(rows), np.full((rows, n_c), np.nan), np.full((rows, 2), np.nan)
    kernels.window_errors(M, fp, R, uc0, z, du, x0, Pstar, s, E, G, dd)
    E_ref, G_ref, dd_ref = array_form_window_errors(M, fp, R, uc0, z, du, x0, Pstar, s)
    np.testing.assert_array_equal(E, E_ref)
    np.testing.assert_array_equal(G, G_ref)
    np.testing.assert_array_equal(dd, dd_ref)
    E2 = np.empty(rows)
    kernels.window_errors(M, fp, R, uc0, z, du, x0, Pstar, s, E2)      # without the Jacobian
    np.testing.assert_array_equal(E2, E_ref)
