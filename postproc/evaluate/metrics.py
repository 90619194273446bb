"""Error metrics: per-axis tracking error and the 3D contour error.

Tracking error is R(k) - P(k) per axis. The contour error is the distance from the
actual 3D point P(k) to the programmed path, here the dense 1 kHz reference
polyline (spacing <= 20 µm at 20 mm/s), found as the nearest point on its segments
(KD-tree over the vertices, then exact projection onto the segments adjacent to the
nearest vertices) — not the per-axis norm, which overstates the error along the path.
"""

from __future__ import annotations

import numpy as np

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
    # imported here, not with the module: scipy.spatial takes about as long to import as the
    # rest of the report, and the main job imports it while its workers solve (report.preload)
    from scipy.spatial import cKDTree

    path = np.asarray(path_mm, dtype=float)
    pts = np.asarray(points_mm, dtype=float)
    keep = np.zeros(len(path), dtype=bool)
    keep[0] = True
    for j in range(path.shape[1]):             # drop repeated points (holds); per column, so
        keep[1:] |= path[1:, j] != path[:-1, j]   # no (N, 3) temporary: N is 3.6 M an hour
    v = path[keep]
    if len(v) == 1:
        return np.linalg.norm(pts - v[0], axis=1)
    k = min(k_nearest, len(v))
    tree = cKDTree(v)
    best = np.empty(len(pts))
    # in chunks: the projection's temporaries are ~1.5 KB a point (an hour at 1 kHz would
    # take gigabytes at once); each point's distance is its own, so chunking changes nothing
    for lo in range(0, len(pts), CHUNK_POINTS):
        p = pts[lo:lo + CHUNK_POINTS]
        _, idx = tree.query(p, k=k)
        idx = idx.reshape(len(p), k)
        out = np.full(len(p), np.inf)
        for seg_start in (idx - 1, idx):          # the segments before and after each vertex
            s0 = np.clip(seg_start, 0, len(v) - 2)
            a, b = v[s0], v[s0 + 1]
            ab = b - a
            ap = p[:, None, :] - a
            denom = np.einsum("mkj,mkj->mk", ab, ab)
            t = np.clip(np.einsum("mkj,mkj->mk", ap, ab) / np.where(denom > 0, denom, 1.0),
                        0.0, 1.0)
            d = np.linalg.norm(ap - t[..., None] * ab, axis=2)
            out = np.minimum(out, d.min(axis=1))
        best[lo:lo + len(p)] = out
    return best


def axis_metrics(error_um: np.ndarray) -> dict[str, dict[str, float]]:
    """Max |e| and rms e per axis of a (N, 3) error in µm, keyed by axis name."""
    e = np.asarray(error_um, dtype=float)
    return {name: {"max_tracking_error_um": float(np.max(np.abs(e[:, j]))),
                   "rms_tracking_error_um": float(np.sqrt(np.mean(e[:, j] ** 2)))}
            for j, name in enumerate(AXES)}


def contour_metrics(reference_mm: np.ndarray, actual_mm: np.ndarray) -> dict[str, float]:
    """Max and rms contour error in µm of the actual positions against the reference path."""
    c_um = contour_error_mm(reference_mm, actual_mm) * 1e3
    return {"max_um": float(np.max(c_um)), "rms_um": float(np.sqrt(np.mean(c_um ** 2)))}
