"""Footprint geometry in the plane: convex hulls, polygons, rectangles, circles through an arc.

A footprint is the 2-D outline of an object (or a support) seen from above: its points' convex
hull, counter-clockwise. Segmentation, occlusion reasoning, reconstruction, tracking and the
quality check all measure footprints with these helpers; the module imports nothing else of
perception.
"""

from __future__ import annotations

import numpy as np

# (center (2,), radius, share of the perimeter samples on the circle)
Circle = tuple[np.ndarray, float, float]


def hull2d(xy: np.ndarray) -> np.ndarray:
    """The convex hull's vertices of the 2-D points ``xy``, counter-clockwise (scipy's order in 2-D).
    Raises scipy's QhullError for collinear or too few points."""
    from scipy.spatial import ConvexHull

    return xy[ConvexHull(xy).vertices]


def convex_hull_2d(xy: np.ndarray, simplify: float = 0.002) -> np.ndarray:
    """Counter-clockwise convex hull, with vertices closer than ``simplify`` to a chord dropped
    (a noisy table edge has hundreds of hull vertices; membership tests cost one pass each)."""
    import cv2
    from scipy.spatial import ConvexHull

    h = xy[ConvexHull(xy).vertices]  # scipy gives counter-clockwise order in 2-D
    if simplify > 0 and len(h) > 8:
        s = cv2.approxPolyDP(h.astype(np.float32).reshape(-1, 1, 2), simplify, True).reshape(-1, 2).astype(float)
        if len(s) >= 3:
            # approxPolyDP keeps a subset of the vertices (still convex); keep counter-clockwise
            area2 = np.sum(s[:, 0] * np.roll(s[:, 1], -1) - np.roll(s[:, 0], -1) * s[:, 1])
            h = s if area2 > 0 else s[::-1]
    return h


def ccw(poly: np.ndarray) -> np.ndarray:
    """The polygon in counter-clockwise order."""
    area2 = np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1])
    return poly if area2 > 0 else poly[::-1]


def polygon_area(p: np.ndarray) -> float:
    """Area of a simple polygon (shoelace)."""
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(abs(x @ np.roll(y, -1) - y @ np.roll(x, -1)))


def polygon_centroid(p: np.ndarray) -> np.ndarray:
    """Area centroid of a simple polygon."""
    x, y = p[:, 0], p[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = cross.sum() / 2.0
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (6.0 * a)


def polygon_inside_distance(xy: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance of each point inside the counter-clockwise convex polygon ``poly`` from its
    nearest edge line (negative outside)."""
    a = poly
    e = np.roll(poly, -1, axis=0) - a
    e = e / np.maximum(np.linalg.norm(e, axis=1), 1e-12)[:, None]
    # left-of-edge distance, edge by edge (keeps memory at O(points))
    d = np.full(len(xy), np.inf)
    for (ax, ay), (ex, ey) in zip(a, e):
        np.minimum(d, (xy[:, 1] - ay) * ex - (xy[:, 0] - ax) * ey, out=d)
    return d


def point_in_convex_polygon(xy: np.ndarray, poly: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Points inside the counter-clockwise convex polygon ``poly`` grown by ``margin``."""
    return polygon_inside_distance(xy, poly) >= -margin


def rect_fill(xy: np.ndarray) -> float:
    """How much the convex hull of the 2-D points ``xy`` fills its minimum-area rectangle
    (0 for a degenerate, collinear set)."""
    import cv2
    from scipy.spatial import ConvexHull

    try:
        h = xy[ConvexHull(xy).vertices].astype(np.float32)
    except Exception:
        return 0.0
    (_, (w, hh), _) = cv2.minAreaRect(h)
    return float(cv2.contourArea(h) / max(w * hh, 1e-12))


def perimeter_samples(poly: np.ndarray, step: float) -> np.ndarray:
    """Points at most ``step`` apart along the closed polygon's edges (each vertex included)."""
    a, b = poly, np.roll(poly, -1, axis=0)
    out = []
    for p, q in zip(a, b):
        n = max(1, int(np.ceil(np.linalg.norm(q - p) / step)))
        t = np.arange(n)[:, None] / n
        out.append(p + t * (q - p))
    return np.concatenate(out)


def outline_samples(xy: np.ndarray, step: float = 0.001) -> np.ndarray:
    """Points every ``step`` along the convex hull of the 2-D points ``xy``."""
    return perimeter_samples(hull2d(xy).astype(float), step)


def arc_circle(hull: np.ndarray, tol: float, max_radius: float, rng: np.random.Generator, trials: int = 400) -> Circle:
    """Circle through most of a footprint's boundary: (center, radius, fraction of the perimeter on it).

    An occluded disc's footprint is a disc cut by the occluder's shadow; its boundary is still
    mostly an arc of the true circle, so a RANSAC circle on the boundary recovers the center.
    The circle must enclose the whole footprint.
    """
    P = perimeter_samples(hull, 0.001)
    best = (np.zeros(2), 0.0, 0.0)
    if len(hull) < 3:
        return best
    tri = rng.integers(0, len(hull), size=(trials, 3))
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
    A, B, C = hull[tri[:, 0]], hull[tri[:, 1]], hull[tri[:, 2]]
    d = 2 * (A[:, 0] * (B[:, 1] - C[:, 1]) + B[:, 0] * (C[:, 1] - A[:, 1]) + C[:, 0] * (A[:, 1] - B[:, 1]))
    ok = np.abs(d) > 1e-12
    A, B, C, d = A[ok], B[ok], C[ok], d[ok]
    a2, b2, c2 = (A**2).sum(1), (B**2).sum(1), (C**2).sum(1)
    ux = (a2 * (B[:, 1] - C[:, 1]) + b2 * (C[:, 1] - A[:, 1]) + c2 * (A[:, 1] - B[:, 1])) / d
    uy = (a2 * (C[:, 0] - B[:, 0]) + b2 * (A[:, 0] - C[:, 0]) + c2 * (B[:, 0] - A[:, 0])) / d
    centers = np.c_[ux, uy]
    radii = np.linalg.norm(A - centers, axis=1)
    keep = radii <= max_radius
    centers, radii = centers[keep], radii[keep]
    if not len(radii):
        return best
    dist = np.linalg.norm(P[None] - centers[:, None], axis=2)  # (candidates, samples)
    frac = (np.abs(dist - radii[:, None]) < tol).mean(axis=1)
    frac[(dist > radii[:, None] + tol).any(axis=1)] = 0.0
    k = int(frac.argmax())
    if frac[k] == 0:
        return best
    # least-squares refinement (Kasa) on the boundary samples on the circle
    on = np.abs(dist[k] - radii[k]) < tol
    Q = P[on]
    M = np.c_[2 * Q, np.ones(len(Q))]
    sol, *_ = np.linalg.lstsq(M, (Q**2).sum(1), rcond=None)
    c = sol[:2]
    r = float(np.sqrt(max(sol[2] + c @ c, 1e-12)))
    if r > max_radius or (np.linalg.norm(P - c, axis=1) > r + tol).any():
        c, r = centers[k], float(radii[k])
    return c, r, float(frac[k])
