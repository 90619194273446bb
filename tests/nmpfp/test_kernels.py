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
