"""Error metrics: per-axis tracking error and the 3D contour error.

Tracking error is R(k) - P(k) per axis. The contour error is the distance from the
actual 3D point P(k) to the programmed path, here the dense 1 kHz reference
polyline (spacing <= 20 µm at 20 mm/s), found as the nearest point on its segments
(KD-tree over the vertices, then exact projection onto the segments adjacent to the
nearest vertices) — not the per-axis norm, which overstates the error along the path.
"""

from __future__ import annotations

import numpy as np

from postproc.drive._numba import compiled

AXES = ("X", "Y", "Z")

#: Points projected at a time by :func:`contour_error_mm` (bounds its memory).
CHUNK_POINTS = 10_000


def contour_error_mm(path_mm: np.ndarray, points_mm: np.ndarray, k_nearest: int = 8) -> np.ndarray:
    """Distance from each point to the polyline ``path_mm``.

    Parameters
    ----------
    path_mm : (N, 3) array
        Polyline vertices (the reference), in order.
    points_mm : (M, 3) array
        Actual positions.
    k_nearest : int
        Number of nearest vertices whose adjacent segments are examined.

    Returns
    -------
    (M,) ndarray
        Distance in mm.
    """
    pts = np.asarray(points_mm, dtype=float)
    return _Polyline(path_mm, k_nearest).distances(len(pts), lambda lo, hi: pts[lo:hi])


def contour_errors_of_tracking_um(path_mm: np.ndarray, errors_um, k_nearest: int = 8):
    """:func:`contour_error_mm` (in µm) of the actual positions R − e·1e-3 of each tracking
    error e, one after the other.

    The same distances, bit for bit (× 1e3), but the (N, 3) tables of actual positions are
    never built (each chunk of points is made when it is projected), the path's k-d tree is
    built once for all the errors, and each distance is made only when the previous one has
    been used.

    Parameters
    ----------
    path_mm : (N, 3) array
        The reference R, mm (the polyline and the positions the errors are taken from).
    errors_um : iterable of (N, 3) arrays
        Tracking errors R − P, µm.
    k_nearest : int

    Yields
    ------
    (N,) ndarray
        Per error, the distance of P to the path, µm.
    """
    R = np.asarray(path_mm, dtype=float)
    line = _Polyline(R, k_nearest)
    for e in errors_um:
        e = np.asarray(e, dtype=float)
        if e.shape != R.shape:
            raise ValueError(f"error table has shape {e.shape}, expected {R.shape}")
        # R − e·1e-3 bit for bit (the sign flip and the sum are exact reorderings)
        yield line.distances(len(e), lambda lo, hi, e=e: e[lo:hi] * -1e-3 + R[lo:hi], 1e3)


class _Polyline:
    """The path of :func:`contour_error_mm`: its vertices without holds, and their k-d tree."""

    def __init__(self, path_mm: np.ndarray, k_nearest: int) -> None:
        # imported here, not with the module: scipy.spatial takes about as long to import as
        # the rest of the report, and the main job imports it while its workers solve
        # (report.preload)
        from scipy.spatial import cKDTree

        path = np.asarray(path_mm, dtype=float)
        keep = np.zeros(len(path), dtype=bool)
        keep[0] = True
        for j in range(path.shape[1]):             # drop repeated points (holds); per column,
            keep[1:] |= path[1:, j] != path[:-1, j]   # no (N, 3) temporary: N is 3.6 M an hour
        self.v = path[keep]
        self.k = min(k_nearest, len(self.v))
        # the vertices are ours (a fresh copy): the tree need not copy them again
        self.tree = cKDTree(self.v, copy_data=False) if len(self.v) > 1 else None

    def distances(self, m: int, points, scale: float | None = None) -> np.ndarray:
        """(m,) distances of the points ``points(lo, hi)`` gives, (hi − lo, 3) mm at a time,
        mm (× ``scale`` if given: elementwise, so the same as scaling the whole result)."""
        best = np.empty(m)
        # in chunks: the projection's temporaries are ~1.5 KB a point (an hour at 1 kHz would
        # take gigabytes at once); each point's distance is its own, so chunking changes nothing
        for lo in range(0, m, CHUNK_POINTS):
            p = points(lo, min(lo + CHUNK_POINTS, m))
            d = self._project(p)
            best[lo:lo + len(p)] = d if scale is None else d * scale
        return best

    def _project(self, p: np.ndarray) -> np.ndarray:
        v, k = self.v, self.k
        if self.tree is None:
            return np.linalg.norm(p - v[0], axis=1)
        _, idx = self.tree.query(p, k=k)
        out = np.empty(len(p))
        _project_fast(np.ascontiguousarray(p), v, np.ascontiguousarray(
            idx.reshape(len(p), k), dtype=np.int64), out)
        return out


def axis_metrics(error_um: np.ndarray) -> dict[str, dict[str, float]]:
    """Max |e| and rms e per axis of a (N, 3) error in µm, keyed by axis name."""
    e = np.asarray(error_um, dtype=float)
    return {name: {"max_tracking_error_um": float(np.max(np.abs(e[:, j]))),
                   "rms_tracking_error_um": float(np.sqrt(np.mean(e[:, j] ** 2)))}
            for j, name in enumerate(AXES)}


def contour_metrics(reference_mm: np.ndarray, actual_mm: np.ndarray) -> dict[str, float]:
    """Max and rms contour error in µm of the actual positions against the reference path."""
    return contour_summary(contour_error_mm(reference_mm, actual_mm) * 1e3)


def contour_summary(contour_um: np.ndarray) -> dict[str, float]:
    """Max and rms in µm (keys ``max_um``, ``rms_um``) of a (N,) contour error in µm.

    ``contour_um`` is overwritten (by its squares): the callers' own temporary.
    """
    top = float(np.max(contour_um))
    contour_um **= 2                    # c ** 2 in place, bit for bit
    return {"max_um": top, "rms_um": float(np.sqrt(np.mean(contour_um)))}


def _project_impl(p, v, idx, out) -> None:
    """out[i]: the distance of point p[i] to the nearest of the segments before and after
    each of its nearest vertices idx[i, :] of the polyline v (mm). Flat arrays: p (m, 3),
    v (n, 3), idx (m, k) int64, out (m,). The compiled kernel is :data:`_project_fast`;
    this is its slow reference (tests/evaluate/test_metrics.py)."""
    n = v.shape[0]
    for i in range(p.shape[0]):
        best = np.inf
        for c in range(idx.shape[1]):
            for before in range(2):
                s0 = min(max(idx[i, c] - before, 0), n - 2)
                ab0 = v[s0 + 1, 0] - v[s0, 0]
                ab1 = v[s0 + 1, 1] - v[s0, 1]
                ab2 = v[s0 + 1, 2] - v[s0, 2]
                ap0 = p[i, 0] - v[s0, 0]
                ap1 = p[i, 1] - v[s0, 1]
                ap2 = p[i, 2] - v[s0, 2]
                denom = ab0 * ab0 + ab1 * ab1 + ab2 * ab2
                t = (ap0 * ab0 + ap1 * ab1 + ap2 * ab2) / (denom if denom > 0 else 1.0)
                t = min(max(t, 0.0), 1.0)
                x0 = ap0 - t * ab0
                x1 = ap1 - t * ab1
                x2 = ap2 - t * ab2
                d = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
                if d < best:
                    best = d
        out[i] = best


_project_fast = compiled(_project_impl)
