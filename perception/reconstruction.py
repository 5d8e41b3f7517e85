"""Object reconstruction: a closed body per segment, completed down to its support.

A single view sees the top and the front of an object, never its bottom or back. Objects on
a table rest on it, so the body is completed by extrusion: the segment's points are projected
onto the support plane, their footprint is extruded from the plane up to the object's top.

- If the footprint is a rectangle or a disc (hull area > ``box_fill`` / ``cylinder_fill``
  of the fitted shape), the body is a box or a cylinder: exact primitives that MuJoCo collides robustly.
- Otherwise the footprint's convex hull is extruded (one convex mesh part).
- If the footprint is clearly non-convex (occupied area / hull area < ``convex_solidity``)
  the completed body is the occupied footprint extruded to the top, and it is split into convex
  parts by CoACD (``perception.decomposition``; in a subprocess, cached, falls back to the hull).

- If the segmentation handed a primitive (``Segment.primitive``: pieces rejoined across a
  shadow, or a partly hidden box grown into the occluded space), that box or cylinder.

Reported "centroid" = the completed body's center (footprint center at half the top height),
which for a box or cylinder is its true center whenever the top face is visible.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from casco_robot.densities import DEFAULT_DENSITY, DENSITIES, density_of
from casco_robot.errors import CascoError
from casco_robot.geometry import matrix_to_quat
from casco_robot.scene import Pose, Shape
from perception.decomposition import DecompositionOptions, convex_parts
from perception.footprint import arc_circle, hull2d, polygon_area, polygon_centroid
from perception.revolution import RevolutionOptions, fit_revolution
from perception.segments import BoxPrimitive, CylinderPrimitive, Segment, SupportPlane

# Density priors in kg/m^3 of the completed body (mass over enclosing volume, so hollow things
# such as bowls and glasses are light; sources in casco_robot.densities). A label is read through
# the category it names ("lemon" is a fruit); unknown labels get DEFAULT_DENSITY.
DENSITY_PRIOR: dict[str, float] = {name: prior.density for name, prior in DENSITIES.items()}


class ReconstructionError(CascoError):
    """A segment cannot be completed into a body (too few points, or a degenerate footprint)."""


@dataclass
class ReconstructionOptions:
    """Completion and shape fitting parameters (lengths in meters)."""

    top_percentile: float = 99.0  # robust top: median of points above 90% of this percentile height
    # footprint hull area / fitted primitive area needed to accept a box (min-area rectangle) or a
    # cylinder (min enclosing circle); a disc fills its rectangle by pi/4, a square its circle by 2/pi
    box_fill: float = 0.85
    cylinder_fill: float = 0.82
    # an occluded footprint becomes a cylinder when ``arc_fraction`` of its boundary lies within
    # ``arc_tolerance`` of one circle (radius <= ``arc_max_radius``) that encloses it
    arc_fraction: float = 0.6
    arc_tolerance: float = 0.002
    arc_max_radius: float = 0.15
    # a lying round body (a can or bottle on its side): the points across a horizontal axis lie on
    # the circle of radius top / 2 within ``lying_residual`` (median), at most ``lying_vs_box`` of
    # their median distance to the cross-section's bounding rectangle, and the footprint is
    # ``lying_width`` (min, max) times that circle's diameter wide across the axis
    lying: bool = True
    lying_residual: float = 0.0025
    lying_vs_box: float = 0.75
    lying_width: tuple[float, float] = (0.6, 1.3)
    seed: int = 0
    convex_solidity: float = 0.75  # footprint occupied / hull area below this -> non-convex body
    grid: float = 0.005  # footprint occupancy cell for the convexity test and column meshes
    min_size: float = 0.005  # m; thinner bodies are clamped (MuJoCo needs positive sizes)
    density: dict[str, float] = field(default_factory=lambda: dict(DENSITY_PRIOR))
    default_density: float = DEFAULT_DENSITY
    revolution: RevolutionOptions = field(default_factory=RevolutionOptions)
    decomposition: DecompositionOptions = field(default_factory=DecompositionOptions)


@dataclass
class ReconstructedObject:
    """A completed body: convex parts in the body frame, body pose, volume (m^3), mass (kg) and how it was made."""

    shapes: list[Shape]
    pose: Pose
    volume: float
    mass: float
    kind: str  # "box" | "cylinder" | "lying cylinder" | "revolution" | "hull" | "decomposed" | "hull-fallback"
    height: float
    footprint: np.ndarray  # (k, 2) footprint hull in the body frame
    note: str = ""


def plane_frame(support: SupportPlane, origin_xy: np.ndarray) -> np.ndarray:
    """A frame on the support plane: z = plane normal, x = world x projected onto the plane."""
    n = support.normal
    x = np.array([1.0, 0.0, 0.0]) - n[0] * n
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    p0 = np.array([origin_xy[0], origin_xy[1], 0.0])
    p0[2] = -(support.offset + n[0] * p0[0] + n[1] * p0[1]) / n[2]
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, n, p0
    return T


def extrude(polygon: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Closed prism over a convex counter-clockwise polygon, z from -height/2 to +height/2."""
    k = len(polygon)
    lo = np.c_[polygon, np.full(k, -height / 2)]
    hi = np.c_[polygon, np.full(k, height / 2)]
    v = np.concatenate([lo, hi])
    faces = []
    for i in range(1, k - 1):
        faces.append([0, i + 1, i])  # bottom, facing down
        faces.append([k, k + i, k + i + 1])  # top, facing up
    for i in range(k):
        j = (i + 1) % k
        faces += [[i, j, k + j], [i, k + j, k + i]]
    return v, np.array(faces, dtype=np.int64)


def voxel_surface(occ: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed surface (integer-grid vertices, outward triangles) of the union of occupied voxels."""
    occ = np.pad(np.asarray(occ, dtype=bool), 1)
    quads = []
    # unit square corners of a face normal to each axis, counter-clockwise seen from +axis
    corner = {
        0: [(0, 0, 0), (0, 1, 0), (0, 1, 1), (0, 0, 1)],
        1: [(0, 0, 0), (0, 0, 1), (1, 0, 1), (1, 0, 0)],
        2: [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)],
    }
    for ax in range(3):
        a = np.moveaxis(occ, ax, 0)
        for sign in (1, -1):
            face = a[1:] & ~a[:-1] if sign < 0 else a[:-1] & ~a[1:]
            idx = np.argwhere(face)
            idx[:, 0] += 1  # both differences index the cell pair (i, i+1); the face is on plane i+1
            cells = np.zeros_like(idx)
            cells[:, ax] = idx[:, 0]
            others = [k for k in range(3) if k != ax]
            cells[:, others[0]], cells[:, others[1]] = idx[:, 1], idx[:, 2]
            c = np.asarray(corner[ax])
            q = cells[:, None, :] + c[None]
            quads.append(q if sign > 0 else q[:, ::-1])
    q = np.concatenate(quads).reshape(-1, 3)
    verts, inv = np.unique(q, axis=0, return_inverse=True)
    inv = inv.reshape(-1, 4)
    faces = np.concatenate([inv[:, [0, 1, 2]], inv[:, [0, 2, 3]]])
    return verts.astype(float) - 1.0, faces


def footprint_prism(
    uv: np.ndarray, grid: float, top: float, simplify_cells: float = 1.5
) -> tuple[np.ndarray, np.ndarray] | None:
    """Closed mesh of the occupied footprint (cells of ``grid``, gaps closed, holes filled) extruded to ``top``.

    The top is flat: a single view's height map of a non-convex object is too ragged to be
    worth decomposing, while its footprint carries the shape that matters for pushing.
    """
    import cv2
    from scipy import ndimage

    ij = np.floor(uv / grid).astype(np.int64)
    ij0 = ij.min(axis=0) - 1
    ij -= ij0
    occ = np.zeros(ij.max(axis=0) + 2, dtype=bool)
    occ[ij[:, 0], ij[:, 1]] = True
    occ = ndimage.binary_fill_holes(ndimage.binary_closing(occ, iterations=1))
    lab, n = ndimage.label(occ)
    if n == 0:
        return None
    occ = lab == (np.bincount(lab.ravel())[1:].argmax() + 1)  # one connected body
    # straighten the outline: sensor noise makes it ragged, and every notch would cost CoACD parts
    contours, _ = cv2.findContours(occ.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = cv2.approxPolyDP(max(contours, key=cv2.contourArea), simplify_cells, True)
    occ = cv2.fillPoly(np.zeros(occ.shape, np.uint8), [outline], 1).astype(bool)
    if occ.sum() < 3:
        return None
    v, f = voxel_surface(occ[:, :, None])
    v[:, :2] = (v[:, :2] + ij0) * grid
    # a millimetre-quantized height keeps the mesh (and its CoACD cache key) identical when the
    # same frame is processed again and the plane fit differs in the last digits
    v[:, 2] = (v[:, 2] - 0.5) * round(top, 3)
    return v, f


@dataclass(frozen=True)
class LyingCylinder:
    """A round body on its side, in the support-plane frame: axis through ``center`` (uv) along
    ``angle`` (rad), ``radius``, ``half_length``; ``residual`` the points' median distance to it."""

    center: np.ndarray
    angle: float
    radius: float
    half_length: float
    residual: float


def lying_cylinder(
    uv: np.ndarray, h: np.ndarray, top: float, angles: list[float], opts: ReconstructionOptions
) -> LyingCylinder | None:
    """The cylinder of radius ``top / 2`` lying along one of ``angles`` (rad, in the support plane)
    that the points (footprint ``uv``, heights ``h``) lie on, or None.

    For each axis direction the points away from the axis' ends (the middle 80 %: the end faces are
    flat discs) are taken in the cross-section (offset across the axis, height); the axis' offset is
    the one that puts them nearest the circle of radius ``top / 2`` resting on the support. It is a
    cylinder when their median distance to that circle is within ``lying_residual`` and at most
    ``lying_vs_box`` of their median distance to the cross-section's bounding rectangle (a box's
    flat top and sides are nearer its rectangle than any circle), and the footprint is
    ``lying_width`` times the diameter wide across the axis (the far side of a lying body may be
    hidden; a lying cereal box is three times wider than it is high)."""
    r = top / 2
    best: LyingCylinder | None = None
    for ang in angles:
        ax, perp = np.array([np.cos(ang), np.sin(ang)]), np.array([-np.sin(ang), np.cos(ang)])
        t, sv = uv @ ax, uv @ perp
        t0, t1 = float(t.min()), float(t.max())
        lo_w, hi_w = opts.lying_width
        width = float(sv.max() - sv.min())
        if not lo_w * 2 * r <= width <= hi_w * 2 * r or t1 - t0 < r:
            continue
        mid = (t > t0 + 0.1 * (t1 - t0)) & (t < t1 - 0.1 * (t1 - t0))
        if mid.sum() < 20:
            continue
        s_m, z_m = sv[mid], h[mid]
        offsets = np.arange(sv.min(), sv.max() + 1e-9, 0.001)
        d = np.abs(np.hypot(s_m[None, :] - offsets[:, None], z_m[None, :] - r) - r)
        k = int(np.argmin(np.median(d, axis=1)))
        res = float(np.median(d[k]))
        box = np.minimum.reduce([np.abs(z_m - top), np.abs(s_m - sv.min()), np.abs(s_m - sv.max())])
        if res > opts.lying_residual or res > opts.lying_vs_box * float(np.median(box)):
            continue
        if best is None or res < best.residual:
            center = ax * 0.5 * (t0 + t1) + perp * offsets[k]
            best = LyingCylinder(center, float(ang), r, 0.5 * (t1 - t0), res)
    return best


def _lying_body(
    uv: np.ndarray,
    h: np.ndarray,
    top: float,
    primitive: object,
    rect: tuple[tuple[float, float], tuple[float, float], float],
    opts: ReconstructionOptions,
) -> LyingCylinder | None:
    """A lying cylinder across one of the footprint rectangle's axes (``rect``: cv2.minAreaRect's centre,
    size, angle in degrees), or None. A box primitive grown into hidden space sets its length."""
    (rcx, rcy), (rw, rh), rang = rect
    lying = lying_cylinder(uv, h, top, [np.radians(rang), np.radians(rang) + np.pi / 2], opts)
    if lying is not None and isinstance(primitive, BoxPrimitive):
        # a box grown into hidden space: its extent along the axis is the cylinder's length
        ax = np.array([np.cos(lying.angle), np.sin(lying.angle)])
        along = abs(np.cos(lying.angle - np.radians(rang)))
        half = 0.5 * (rw if along > 0.5 else rh)
        shift = float((np.array([rcx, rcy]) - lying.center) @ ax)
        lying = LyingCylinder(lying.center + shift * ax, lying.angle, lying.radius, half, lying.residual)
    return lying


def _hull_body(
    hull: np.ndarray, uv: np.ndarray, top: float, solidity: float, opts: ReconstructionOptions
) -> tuple[str, list[Shape], np.ndarray, np.ndarray, str]:
    """The fallback body: the footprint hull extruded, or its convex decomposition when the footprint is
    far from convex. (kind, shapes, footprint centre, footprint about it, note)."""
    center = polygon_centroid(hull)
    foot = hull - center
    hull_v, hull_f = extrude(foot, top)
    kind, shapes, note = "hull", [Shape.mesh(hull_v, hull_f)], ""
    if solidity < opts.convex_solidity:
        col = footprint_prism(uv - center, opts.grid, top)
        if col is not None:
            parts, info = convex_parts(col[0], col[1], opts.decomposition)
            kind = "decomposed" if info.source in ("coacd", "cache") else "hull-fallback"
            note = info.note
            if kind == "decomposed":
                shapes = [Shape.mesh(v, f) for v, f in parts]
    return kind, shapes, center, foot, note


def reconstruct_segment(
    seg: Segment, support: SupportPlane, label: str | None = None, options: ReconstructionOptions | None = None
) -> ReconstructedObject:
    """The completed body of one segment on its support (see the module docstring)."""
    import cv2

    opts = options or ReconstructionOptions()
    label = seg.label if label is None else label
    c = seg.points.mean(axis=0)
    T0 = plane_frame(support, c[:2])
    local = (seg.points - T0[:3, 3]) @ T0[:3, :3]
    uv, h = local[:, :2], local[:, 2]
    p = np.percentile(h, opts.top_percentile)
    top = float(max(np.median(h[h >= 0.9 * p]), opts.min_size))

    try:
        hull = hull2d(uv)
    except Exception as e:  # scipy's QhullError: all points on a line, or too few
        raise ReconstructionError(
            f"segment {seg.index} ({len(uv)} points): degenerate footprint, no 2-D hull ({type(e).__name__})"
        ) from None
    a_hull = polygon_area(hull)
    if a_hull < opts.min_size**2:
        raise ReconstructionError(f"segment {seg.index}: footprint area {a_hull:.2e} m^2 is below {opts.min_size}^2")
    (rcx, rcy), (rw, rh), rang = cv2.minAreaRect(hull.astype(np.float32))
    (ccx, ccy), cr = cv2.minEnclosingCircle(hull.astype(np.float32))
    rect_fill = a_hull / max(rw * rh, 1e-12)
    circ_fill = a_hull / max(np.pi * cr * cr, 1e-12)

    ij = np.unique(np.floor(uv / opts.grid).astype(np.int64), axis=0)
    solidity = len(ij) * opts.grid**2 / max(a_hull, 1e-12)

    note = ""
    kind = None
    ms = opts.min_size
    if seg.primitive is not None:
        # pieces rejoined across a shadow: their union is explained by this primitive, checked
        # against free space by the segmentation; the visible pieces alone would underestimate it
        pc = np.array([seg.primitive.center[0], seg.primitive.center[1], c[2]])
        cuv = ((pc - T0[:3, 3]) @ T0[:3, :3])[:2]
        if isinstance(seg.primitive, BoxPrimitive):
            (rw, rh), rang = seg.primitive.size, seg.primitive.angle_deg
            (rcx, rcy), rect_fill, circ_fill = cuv, 1.0, 0.0
        else:
            (ccx, ccy), cr, rect_fill, circ_fill = cuv, seg.primitive.radius, 0.0, 1.0
    lying = None
    if opts.lying and not isinstance(seg.primitive, CylinderPrimitive) and rect_fill > circ_fill:
        lying = _lying_body(uv, h, top, seg.primitive, ((rcx, rcy), (rw, rh), rang), opts)
    rev = fit_revolution(uv, h, top, opts.revolution) if lying is None and seg.primitive is None else None
    if rev is not None:
        from casco_robot.household import revolution

        kind, center, yaw = "revolution", rev.center, 0.0
        shapes = revolution([(r, z - top / 2) for r, z in rev.profile], sections=24)
        a = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        foot = max(r for r, _ in rev.profile) * np.c_[np.cos(a), np.sin(a)]
        note = (
            f"body of revolution, {len(rev.profile)} rings, bands within {1e3 * rev.residual:.1f} mm of their circles"
        )
    elif lying is not None:
        kind, center, yaw = "lying cylinder", lying.center, lying.angle
        # the cylinder's axis along the body's x
        along_x = Pose.of((0.0, 0.0, 0.0), (np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0))
        shapes = [Shape.cylinder(max(lying.radius, ms), max(lying.half_length, ms), along_x)]
        foot = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * [lying.half_length, lying.radius]
        note = f"lying round body: points within {1e3 * lying.residual:.1f} mm of a {1e3 * lying.radius:.0f} mm circle"
    elif rect_fill >= opts.box_fill and rect_fill >= circ_fill:
        kind, center, yaw = "box", np.array([rcx, rcy]), np.radians(rang)
        shapes = [Shape.box((max(rw / 2, ms), max(rh / 2, ms), top / 2))]
        foot = np.array([[-rw, -rh], [rw, -rh], [rw, rh], [-rw, rh]]) / 2
    elif circ_fill >= opts.cylinder_fill and circ_fill > rect_fill:
        kind, center, yaw = "cylinder", np.array([ccx, ccy]), 0.0
        shapes = [Shape.cylinder(max(cr, ms), top / 2)]
        a = np.linspace(0, 2 * np.pi, 32, endpoint=False)
        foot = cr * np.c_[np.cos(a), np.sin(a)]
    else:
        ac, ar, afrac = arc_circle(hull, opts.arc_tolerance, opts.arc_max_radius, np.random.default_rng(opts.seed))
        if afrac >= opts.arc_fraction:
            kind, center, yaw = "cylinder", ac, 0.0
            shapes = [Shape.cylinder(max(ar, ms), top / 2)]
            a = np.linspace(0, 2 * np.pi, 32, endpoint=False)
            foot = ar * np.c_[np.cos(a), np.sin(a)]
            note = f"occluded disc completed from {afrac:.0%} of its boundary"
    if kind is None:
        kind, shapes, center, foot, note = _hull_body(hull, uv, top, solidity, opts)
        yaw = 0.0
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    R = T0[:3, :3] @ Rz
    pos = T0[:3, 3] + T0[:3, :3] @ np.array([center[0], center[1], top / 2])
    volume = float(sum(s.volume() for s in shapes))
    density = density_of(label, opts.density, opts.default_density)
    return ReconstructedObject(shapes, Pose.of(pos, matrix_to_quat(R)), volume, density * volume, kind, top, foot, note)
