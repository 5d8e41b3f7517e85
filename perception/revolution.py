"""Upright bodies of revolution (tapered and necked bottles, vases) completed from their whole silhouette.

The footprint of a body that narrows upwards is its base's front arc and its neck: the camera sees
the base only on its side, so the footprint's enclosing circle sits towards the camera and its
extruded prism is a cylinder as wide as the base up to the top. But every height of such a body
shows an arc of one circle about one vertical axis. The points are cut into horizontal bands; one
least-squares fit gives the axis (shared by all bands) and each band's radius (the algebraic circle
fit ``2 p.c + e_k = |p|^2``, ``r_k^2 = e_k + |c|^2``, linear in ``c`` and the ``e_k``). The radius
profile, smoothed over three bands and simplified, is the body: a stack of convex frusta
(``casco_robot.household.revolution``). Bodies of one radius are left to the cylinder fits of the
reconstruction (an exact primitive), bodies whose bands do not lie on circles about one axis (boxes,
lying bodies, a mug's handle) to the footprint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RevolutionOptions:
    """Band fit parameters (m)."""

    enabled: bool = True
    band: float = 0.01  # height of one band
    top_face: float = 0.008  # points this close below the top are its top face, not a wall
    min_band_points: int = 15
    min_bands: int = 4
    max_residual: float = 0.0015  # median distance of the points to their band's circle (noise ~1 mm)
    min_taper: float = 0.004  # the profile's radii differ by at least this much (else: one cylinder)
    simplify: float = 0.002  # profile vertices dropped while the rest stays within this of it
    max_radius: float = 0.15


@dataclass(frozen=True)
class RevolutionFit:
    """The axis (support-plane uv), the radius profile [(r, z)] from z = 0 to the top, the points' median residual."""

    center: np.ndarray
    profile: list[tuple[float, float]]
    residual: float


def _simplify(z: np.ndarray, r: np.ndarray, tol: float) -> list[int]:
    """Douglas-Peucker on the profile (z, r): indices of the vertices kept."""

    def rec(i: int, j: int) -> list[int]:
        if j <= i + 1:
            return [i]
        t = (z[i + 1 : j] - z[i]) / max(z[j] - z[i], 1e-12)
        d = np.abs(r[i + 1 : j] - (r[i] + t * (r[j] - r[i])))
        k = int(np.argmax(d))
        if d[k] <= tol:
            return [i]
        m = i + 1 + k
        return rec(i, m) + rec(m, j)

    return rec(0, len(z) - 1) + [len(z) - 1]


def fit_revolution(uv: np.ndarray, h: np.ndarray, top: float, opts: RevolutionOptions) -> RevolutionFit | None:
    """The tapered body of revolution the points (footprint ``uv``, heights ``h`` above the support)
    lie on, or None (see the module docstring)."""
    if not opts.enabled:
        return None
    k = np.floor(h / opts.band).astype(np.int64)
    # the walls only: a flat top face's points lie inside the circle and would narrow the top band
    wall = (h > 0) & (h < top - opts.top_face)
    bands, counts = np.unique(k[wall], return_counts=True)
    bands = bands[counts >= opts.min_band_points]
    if len(bands) < opts.min_bands:
        return None
    sel = np.isin(k, bands) & wall
    p, kb = uv[sel], np.searchsorted(bands, k[sel])
    A = np.zeros((len(p), 2 + len(bands)))
    A[:, :2] = 2 * p
    A[np.arange(len(p)), 2 + kb] = 1.0
    sol, *_ = np.linalg.lstsq(A, (p * p).sum(axis=1), rcond=None)
    c = sol[:2]
    r2 = sol[2:] + c @ c
    if (r2 <= 0).any():
        return None
    r = np.sqrt(r2)
    res = float(np.median(np.abs(np.linalg.norm(p - c, axis=1) - r[kb])))
    if res > opts.max_residual or r.max() > opts.max_radius:
        return None
    # smoothed over three bands (one band of few points may be off), then simplified
    rs = np.array([np.median(r[max(i - 1, 0) : i + 2]) for i in range(len(r))])
    zc = (bands + 0.5) * opts.band
    inner = (zc > 1e-3) & (zc < top - 1e-3)
    if inner.sum() < 2:
        return None
    z = np.concatenate([[0.0], zc[inner], [top]])
    rr = np.concatenate([[rs[inner][0]], rs[inner], [rs[inner][-1]]])
    if rr.max() - rr.min() < opts.min_taper:
        return None
    keep = _simplify(z, rr, opts.simplify)
    profile = [(float(rr[i]), float(z[i])) for i in keep]
    return RevolutionFit(c, profile, res)
