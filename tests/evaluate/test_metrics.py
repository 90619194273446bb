"""Contour error against geometry with known answers, and the brute-force reference."""

import numpy as np

from postproc.evaluate.metrics import axis_metrics, contour_error_mm, contour_metrics


def brute_force(path, pts):
    out = np.empty(len(pts))
    for i, p in enumerate(pts):
        best = np.inf
        for a, b in zip(path[:-1], path[1:]):
            ab = b - a
            den = ab @ ab
            t = 0.0 if den == 0 else np.clip((p - a) @ ab / den, 0, 1)
            best = min(best, np.linalg.norm(p - a - t * ab))
        out[i] = best
    return out


def test_circle_offset_radially_gives_the_offset():
    th = np.linspace(0, 2 * np.pi, 20001)
    path = np.column_stack([10 * np.cos(th), 10 * np.sin(th), np.zeros_like(th)])
    # points displaced radially by 0.05 mm and shifted *along* the path: the per-axis
    # norm would count the shift, the contour error must not
    phi = th[::97] + 0.01
    pts = np.column_stack([10.05 * np.cos(phi), 10.05 * np.sin(phi), np.zeros_like(phi)])
    d = contour_error_mm(path, pts)
    np.testing.assert_allclose(d, 0.05, atol=1e-5)
    assert np.linalg.norm(pts[0] - path[97 * 0]) > 0.09


def test_matches_brute_force_on_random_polyline():
    rng = np.random.default_rng(3)
    path = np.cumsum(rng.normal(size=(300, 3)) * 0.02, axis=0)
    path = np.repeat(path, 2, axis=0)          # holds: repeated vertices
    pts = path[::5] + rng.normal(size=(120, 3)) * 0.01
    np.testing.assert_allclose(contour_error_mm(path, pts), brute_force(path, pts), atol=1e-12)


def test_axis_metrics():
    e = np.array([[1.0, -2.0, 0.0], [-3.0, 2.0, 0.0]])
    m = axis_metrics(e)
    assert m["X"]["max_tracking_error_um"] == 3.0
    assert m["Y"]["rms_tracking_error_um"] == 2.0
    assert contour_metrics(np.zeros((2, 3)), np.zeros((2, 3)))["max_um"] == 0.0


def test_contour_error_in_chunks_equals_the_whole(monkeypatch):
    """The projection runs in chunks of points (bounded memory); the distances are the same."""
    from postproc.evaluate import metrics

    rng = np.random.default_rng(3)
    path = np.cumsum(rng.normal(size=(2000, 3)) * 0.01, axis=0)
    pts = path + rng.normal(size=path.shape) * 0.002
    whole = metrics.contour_error_mm(path, pts)
    monkeypatch.setattr(metrics, "CHUNK_POINTS", 333)
    np.testing.assert_array_equal(metrics.contour_error_mm(path, pts), whole)


def test_contour_of_tracking_errors_is_that_of_the_actual_positions_bit_for_bit(monkeypatch):
    """The main job's report projects R − e·1e-3 chunk by chunk, one tree for every error."""
    from postproc.evaluate import metrics

    rng = np.random.default_rng(5)
    path = np.repeat(np.cumsum(rng.normal(size=(1500, 3)) * 0.01, axis=0), 2, axis=0)
    errors = [rng.normal(size=path.shape) * 3.0, rng.normal(size=path.shape)]
    monkeypatch.setattr(metrics, "CHUNK_POINTS", 700)
    got = list(metrics.contour_errors_of_tracking_um(path, errors))
    assert len(got) == 2
    for e, c in zip(errors, got):
        whole = contour_error_mm(path, path - e * 1e-3) * 1e3
        np.testing.assert_array_equal(c, whole)
        assert (metrics.contour_summary(c)
                == {"max_um": float(np.max(whole)),
                    "rms_um": float(np.sqrt(np.mean(whole ** 2)))})
    # a path of one point: the distance to it
    one = np.zeros((4, 3))
    e = np.ones((4, 3)) * 1e3
    np.testing.assert_array_equal(next(metrics.contour_errors_of_tracking_um(one, [e])),
                                  np.full(4, np.sqrt(3.0) * 1e3))


def test_compiled_projection_is_its_python_reference_bit_for_bit():
    """The contour error's hot loop (metrics._project_fast) against the same source run as
    Python, on points near a path with holds, a reversal and a degenerate segment."""
    from postproc.evaluate import metrics

    rng = np.random.default_rng(11)
    v = np.cumsum(rng.normal(size=(300, 3)) * 0.01, axis=0)
    v[150:] = v[150:][::-1]                         # the path doubles back on itself
    v[40] = v[39]                                   # a zero-length segment
    p = v[rng.integers(0, 300, 500)] + rng.normal(size=(500, 3)) * 0.003
    line = metrics._Polyline(v, 8)
    _, idx = line.tree.query(p, k=line.k)
    fast, slow = np.empty(500), np.empty(500)
    metrics._project_fast(p, line.v, idx.astype(np.int64), fast)
    metrics._project_impl(p, line.v, idx.astype(np.int64), slow)
    np.testing.assert_array_equal(fast, slow)
    assert np.all(fast <= np.linalg.norm(p[:, None] - line.v[None], axis=2).min(axis=1))
