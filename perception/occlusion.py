"""Occlusion reasoning of the segmentation: what the cameras' depth says about space nobody sees.

A single view sees an object's top and front; whatever lies behind a nearer object is in its
shadow. Three completions use the measured depth as evidence about that hidden space:

- ``merge_occlusion_splits``: pieces of one object that a nearer object's shadow cut apart are
  rejoined when the space between them is positively hidden and one box or cylinder around both
  lies where no camera sees past it (``one_primitive_fits``);
- ``complete_hidden_boxes``: a partly hidden box-like footprint is grown into the occluded space
  while no camera sees past the new strip and no other segment is in the way; a footprint that
  fills its rectangle grows only across sides a nearer segment's shadow cut (``shadow_hulls``,
  ``on_shadow_boundary``);
- ``occluded_disc``: an arc of a circle becomes that circle's cylinder when the disc lies in
  hidden space and clear of every neighbour.

The depth tests: ``sees_past`` (a camera measures depth behind a point: free space), ``hidden``
(a camera measures a surface in front of it), ``free_share`` (the share of a footprint at a
height that some camera sees past). Missing depth is never evidence.
"""

from __future__ import annotations

import numpy as np

from perception.footprint import (
    arc_circle,
    ccw,
    hull2d,
    outline_samples,
    point_in_convex_polygon,
    polygon_inside_distance,
    rect_fill,
)
from perception.frames import Frame, measured_depth
from perception.segments import BoxPrimitive, CylinderPrimitive, Primitive, Segment, SegmentationOptions, SupportPlane


def sees_past(frames: list[Frame], points: np.ndarray, tol: float) -> np.ndarray:
    """For each point, whether some frame measures depth more than ``tol`` behind it: empty space."""
    out = np.zeros(len(points), dtype=bool)
    for f in frames:
        inside, z, d = measured_depth(f, points)
        out |= inside & (d > 0) & (d > z + tol)
    return out


def hidden(frames: list[Frame], points: np.ndarray, tol: float) -> np.ndarray:
    """For each point, whether some frame measures a surface more than ``tol`` in front of it."""
    out = np.zeros(len(points), dtype=bool)
    for f in frames:
        inside, z, d = measured_depth(f, points)
        out |= inside & (d > 0) & (d < z - tol)
    return out


def free_share(frames: list[Frame], xy: np.ndarray, z: float, opts: SegmentationOptions) -> float:
    """Share of the footprint samples ``xy`` at height ``z`` (just below a body's top face) at
    which some camera sees past: free space where the body would have to be."""
    pts = np.c_[xy, np.full(len(xy), z)]
    return float(sees_past(frames, pts, opts.gap_depth).mean()) if len(pts) else 1.0


def shadow_hulls(points: np.ndarray, z: float, frames: list[Frame]) -> list[np.ndarray]:
    """Per frame, the shadow a segment casts on the horizontal plane at height ``z`` seen from that
    frame's camera: the convex hull (counter-clockwise, xy) of its points above ``z`` projected
    from the camera center onto the plane. Empty when no point rises above ``z``."""
    above = points[points[:, 2] > z + 0.002]
    out: list[np.ndarray] = []
    if len(above) < 3:
        return out
    for f in frames:
        c = f.T_base_camera[:3, 3]
        if c[2] <= above[:, 2].max():
            continue  # a camera below the segment's top: no shadow on the plane from above
        t = (z - c[2]) / (above[:, 2] - c[2])
        xy = c[:2] + t[:, None] * (above[:, :2] - c[:2])
        try:
            out.append(hull2d(xy))
        except Exception:
            continue
    return out


def on_shadow_boundary(
    outline: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    axis: int,
    sign: int,
    R: np.ndarray,
    shadows: list[np.ndarray],
    opts: SegmentationOptions,
) -> bool:
    """Whether the visible outline along one side of the rectangle [lo, hi] (frame ``R``; the side
    at ``hi``/``lo`` of ``axis`` for ``sign`` +1/-1) follows the edge of a shadow: of the outline
    samples nearest that side, ``cut_share`` lie within ``voxel`` of one shadow polygon's boundary.
    There a nearer body's silhouette ended the visible top, not the body's own side."""
    loc = outline @ R
    gaps = np.stack([loc[:, 0] - lo[0], hi[0] - loc[:, 0], loc[:, 1] - lo[1], hi[1] - loc[:, 1]], axis=1)
    mine = outline[np.argmin(np.abs(gaps), axis=1) == 2 * axis + (sign > 0)]
    if len(mine) < 5:
        return False
    return any(
        (np.abs(polygon_inside_distance(mine, ccw(sh))) <= opts.voxel).mean() >= opts.cut_share for sh in shadows
    )


def one_primitive_fits(
    pieces: list[np.ndarray], top: float, frames: list[Frame], opts: SegmentationOptions, fill: float
) -> Primitive | None:
    """Whether one box (the union footprint's minimum-area rectangle, when the footprint fills it
    by ``merge_fill``) or one cylinder (its minimum enclosing circle) explains two pieces: the
    primitive, shrunk by ``merge_margin``, lies where no camera sees past its top face (at most
    ``merge_free`` of it 1 cm below the top, and at most ``merge_free_top`` 2.5 mm below it: a tall
    occluder in front hides the deeper samples of a thin visible band). Two bodies of one color behind one occluder fail: the camera sees the
    table where their joint box or cylinder would have to be. Returns the primitive that fits
    (``BoxPrimitive("box", (cx, cy), (w, h), angle_deg)`` or ``CylinderPrimitive("cylinder", (cx, cy), r)``,
    base-frame xy) or None."""
    import cv2

    xy = np.concatenate(pieces)[:, :2].astype(np.float32)
    step, m = opts.voxel, opts.merge_margin
    candidates: list[tuple[Primitive, np.ndarray]] = []
    if fill >= opts.merge_fill:
        (cx, cy), (w, h), ang = cv2.minAreaRect(xy)
        a, b = np.arange(-w / 2 + m, w / 2 - m + 1e-9, step), np.arange(-h / 2 + m, h / 2 - m + 1e-9, step)
        g = np.stack(np.meshgrid(a, b), axis=-1).reshape(-1, 2)
        t = np.radians(ang)
        R = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        candidates.append((BoxPrimitive("box", (cx, cy), (w, h), ang), g @ R.T + (cx, cy)))
    (cx, cy), r = cv2.minEnclosingCircle(xy)
    a = np.arange(-r + m, r - m + 1e-9, step)
    g = np.stack(np.meshgrid(a, a), axis=-1).reshape(-1, 2)
    candidates.append((CylinderPrimitive("cylinder", (cx, cy), r), g[np.linalg.norm(g, axis=1) <= r - m] + (cx, cy)))
    # of the consistent primitives, the one whose outline the visible outline follows (a bowl's
    # arcs lie on its circle, a book's edges on its rectangle; the shadow's edges on neither)
    # each piece's own outline: the union's hull would add the chord across the hidden part,
    # which lies on the minimum-area rectangle's edge by construction
    outlines: list[np.ndarray] = []
    for piece in pieces:
        try:
            outlines.append(outline_samples(piece[:, :2]))
        except Exception:  # a degenerate (collinear) piece has no hull
            continue
    outline = np.concatenate(outlines) if outlines else xy.astype(float)

    def on_outline(prim: Primitive) -> float:
        if isinstance(prim, CylinderPrimitive):
            d = np.abs(np.linalg.norm(outline - prim.center, axis=1) - prim.radius)
        else:
            t = np.radians(prim.angle_deg)
            local = (outline - prim.center) @ np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
            d = np.minimum(prim.size[0] / 2 - np.abs(local[:, 0]), prim.size[1] / 2 - np.abs(local[:, 1]))
        return float((np.abs(d) < 0.003).mean())

    # sampled 2 gap_depth below the top, so that noise on the top face itself is no evidence, and
    # half a gap_depth below it: behind a tall occluder the band a camera sees of two bodies' tops
    # can be thinner than the depth the occluder hides 1 cm lower, and there the deeper samples are
    # all hidden (no evidence either way) while the top band between the bodies shows the table
    fits = [
        prim
        for prim, c in candidates
        if len(c)
        and free_share(frames, c, top - 2 * opts.gap_depth, opts) <= opts.merge_free
        and free_share(frames, c, top - 0.5 * opts.gap_depth, opts) <= opts.merge_free_top
    ]
    return max(fits, key=on_outline) if fits else None


def merge_occlusion_splits(
    points: np.ndarray, labels: np.ndarray, colors: np.ndarray, frames: list[Frame], opts: SegmentationOptions
) -> tuple[np.ndarray, dict[int, Primitive]]:
    """Rejoin the pieces of one object that a nearer object's shadow cut apart.

    Two clusters merge when they have one chromaticity, tops within ``merge_top`` of each other,
    lie within ``merge_gap``, the straight line between their closest points is positively
    hidden (for ``merge_hidden`` of its points some camera measures a surface in front: whatever
    separates them is nearer; missing depth is no evidence), and one box or cylinder around the
    union lies where no camera sees past it (``one_primitive_fits``: a book or a bowl cut by a
    bottle's shadow; two cans behind one bottle are not one box, the table shows at its corners).
    Returns the new labels and, per merged cluster, the primitive that explained it (the
    completion's shape: the visible pieces alone underestimate it).
    """
    from scipy.spatial import cKDTree

    n = labels.max() + 1
    chroma = colors / np.maximum(colors.sum(axis=1, keepdims=True), 1e-6)
    members = [np.flatnonzero(labels == c) for c in range(n)]
    big = [c for c in range(n) if len(members[c]) >= opts.min_cluster_voxels]
    info = {c: (chroma[members[c]].mean(axis=0), np.percentile(points[members[c], 2], 95)) for c in big}
    parent = list(range(n))
    hints: dict[int, Primitive] = {}

    def find(c: int) -> int:
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    for a_i, a in enumerate(big):
        for b in big[a_i + 1 :]:
            if find(a) == find(b):
                continue
            ra, rb = find(a), find(b)
            (ca, ta), (cb, tb) = info[ra], info[rb]
            if np.abs(ca - cb).max() >= opts.color_edge or abs(ta - tb) > opts.merge_top:
                continue
            pa, pb = points[members[ra]], points[members[rb]]
            d, k = cKDTree(pb).query(pa, distance_upper_bound=opts.merge_gap)
            if not np.isfinite(d).any():
                continue
            ia = int(np.argmin(d))
            p0, p1 = pa[ia], pb[k[ia]]
            steps = max(int(np.linalg.norm(p1 - p0) / 0.004), 2)
            line = p0 + (p1 - p0) * (np.arange(1, steps) / steps)[:, None]
            # hidden from a camera and seen through by none (several views: any one may show the gap)
            if (
                hidden(frames, line, opts.gap_depth) & ~sees_past(frames, line, opts.gap_depth)
            ).mean() < opts.merge_hidden:
                continue
            prim = one_primitive_fits([pa, pb], max(ta, tb), frames, opts, rect_fill(np.concatenate([pa, pb])[:, :2]))
            if prim is None:
                continue
            parent[rb] = ra
            members[ra] = np.concatenate([members[ra], members[rb]])
            info[ra] = (chroma[members[ra]].mean(axis=0), np.percentile(points[members[ra], 2], 95))
            hints[ra] = prim
    roots = np.array([find(c) for c in range(n)])
    uniq, relabel = np.unique(roots, return_inverse=True)
    new_of = {int(r): k for k, r in enumerate(uniq)}
    return relabel[labels], {new_of[r]: p for r, p in hints.items() if find(r) == r}


def complete_hidden_boxes(
    segments: list[Segment], supports: list[SupportPlane], frames: list[Frame], opts: SegmentationOptions
) -> None:
    """Complete partly hidden box-like segments to the largest box the evidence allows.

    A segment whose footprint fills neither its rectangle (< ``box_fill``) nor its enclosing
    circle is a body partly hidden (or non-convex). For each direction of its footprint hull's
    edges, the footprint's bounding rectangle in that direction is grown side by side, in
    ``voxel`` steps up to ``complete_max``, while the new strip lies where no camera sees past the
    body's top (at most ``merge_free`` of the strip: the table shows there) and outside every
    other segment's footprint hull (grown by ``short_link``: bodies do not interpenetrate).
    The box kept is the one whose edges the visible outline follows best, provided it grew: the
    hidden part lies in the camera's occluded space, and the largest box consistent with it is the
    conservative completion (the planner never meets a body where it thought was free space).
    A footprint that fills its rectangle grows too, but only in that rectangle's directions and
    only across a side that a nearer segment's shadow cut (``on_shadow_boundary``), its sides put
    ``cut_fraction`` of the way out. A footprint whose outline is an arc on ``arc_occluded`` of it,
    and which no box explains better, becomes that circle's cylinder if the occlusion allows it
    (``occluded_disc``). Sets ``Segment.primitive``; round and non-convex footprints are left to
    the reconstruction."""
    hulls = _footprint_hulls(segments)
    for k, sg in enumerate(segments):
        hull = hulls[k]
        if sg.primitive is not None or len(sg.points) < 10 or hull is None:
            continue
        others = [hl for j, hl in enumerate(hulls) if j != k and hl is not None]
        sg.primitive = _hidden_completion(k, segments, hull, others, supports[sg.support], frames, opts)


def _footprint_hulls(segments: list[Segment]) -> list[np.ndarray | None]:
    """Each segment's footprint hull (xy, counter-clockwise); None where its points are collinear."""
    hulls: list[np.ndarray | None] = []
    for sg in segments:
        try:
            hulls.append(hull2d(sg.points[:, :2]))
        except Exception:
            hulls.append(None)
    return hulls


def _hidden_completion(
    k: int,
    segments: list[Segment],
    hull: np.ndarray,
    others: list[np.ndarray],
    support: SupportPlane,
    frames: list[Frame],
    opts: SegmentationOptions,
) -> Primitive | None:
    """The box or cylinder that completes segment ``k`` (footprint ``hull``; ``others``: the other
    segments' footprint hulls) into the occluded space, or None (see ``complete_hidden_boxes``)."""
    import cv2

    sg = segments[k]
    xy = sg.points[:, :2]
    area = cv2.contourArea(hull.astype(np.float32))
    (_, (w, h), rect_deg) = cv2.minAreaRect(hull.astype(np.float32))
    (_, r) = cv2.minEnclosingCircle(hull.astype(np.float32))
    # round footprints (whole, or an arc of one circle: an occluded disc) are the
    # reconstruction's cylinders; a box cut parallel to an edge still fills its rectangle
    rect_fill, circ_fill = area / max(w * h, 1e-12), area / max(np.pi * r * r, 1e-12)
    # a footprint that fills its rectangle is taken as whole: a box edge next to a neighbour's
    # shadow looks, from one view, exactly like a box cut parallel to that edge by the
    # neighbour, and most such edges are true ones (3 cm gaps: every box borders a shadow)
    filled = rect_fill >= opts.box_fill
    if (filled and not opts.complete_cut) or (circ_fill >= opts.cylinder_fill and circ_fill > rect_fill):
        return None
    circle = arc_circle(hull, 0.002, 0.15, np.random.default_rng(opts.seed))
    arc = circle[2]
    if arc >= 0.6:
        return None
    base = support.height
    top = float(np.percentile(sg.points[:, 2], 95))
    # just below the top: lower, the body's own shadow behind it would pass for hidden space
    z = max(top - opts.complete_depth, base + 0.5 * (top - base))
    outline = outline_samples(xy)
    shadows: list[np.ndarray] = []
    if filled:
        # a footprint that fills its rectangle grows only across a side that another
        # segment's shadow cut: in its own rectangle's directions, and only those sides
        ang = np.radians(rect_deg)
        dirs = np.array([[np.cos(ang), np.sin(ang)]])
        shadows = [sh for j, o in enumerate(segments) if j != k for sh in shadow_hulls(o.points, z, frames)]
        if not shadows:
            return None
    else:
        edges = np.roll(hull, -1, axis=0) - hull
        dirs = edges[np.linalg.norm(edges, axis=1) >= 0.01]
    best: tuple[float, Primitive] | None = None
    for e in dirs:
        grown = _grown_box(xy, outline, e, z, others, shadows, filled, frames, opts)
        if grown is not None and (best is None or grown[0] > best[0]):
            best = grown
    # a box only where the visible outline follows the box's edges better than one arc
    # (a can's outline is mostly its rim's arc even where it fills its circle poorly)
    if best is not None and best[0] > arc:
        return best[1]
    if not filled and arc >= opts.arc_occluded:
        return occluded_disc(hull, z, others, frames, opts, circle)
    return None


def _grown_box(
    xy: np.ndarray,
    outline: np.ndarray,
    e: np.ndarray,
    z: float,
    others: list[np.ndarray],
    shadows: list[np.ndarray],
    filled: bool,
    frames: list[Frame],
    opts: SegmentationOptions,
) -> tuple[float, Primitive] | None:
    """The bounding rectangle of the footprint points ``xy`` in direction ``e``, each side grown
    into the occluded space at height ``z`` (``_grow_side``; a footprint that fills its rectangle,
    ``filled``, only across sides on a shadow's edge) and put ``complete_fraction`` (or
    ``cut_fraction``) of the way out, with the share of the visible ``outline`` within 3 mm of its
    edges. None when no side grew."""
    t = float(np.arctan2(e[1], e[0]))
    R = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    loc = xy @ R  # coordinates along (e, e-perpendicular)
    lo, hi = loc.min(axis=0), loc.max(axis=0)
    lo0, hi0 = lo.copy(), hi.copy()
    for axis in (0, 1):
        for sign in (-1, 1):
            if filled and not on_shadow_boundary(outline, lo0, hi0, axis, sign, R, shadows, opts):
                continue
            _grow_side(lo, hi, axis, sign, R, z, others, filled, frames, opts)
    if np.allclose(lo, lo0) and np.allclose(hi, hi0):
        return None
    frac = opts.cut_fraction if filled else opts.complete_fraction
    lo = lo0 + frac * (lo - lo0)
    hi = hi0 + frac * (hi - hi0)
    c = 0.5 * (lo + hi) @ R.T
    prim = BoxPrimitive(
        "box",
        (float(c[0]), float(c[1])),
        (float(hi[0] - lo[0]), float(hi[1] - lo[1])),
        float(np.degrees(t)),
    )
    ol = outline @ R
    d = np.minimum.reduce([ol[:, 0] - lo[0], hi[0] - ol[:, 0], ol[:, 1] - lo[1], hi[1] - ol[:, 1]])
    return float((np.abs(d) < 0.003).mean()), prim


def _grow_side(
    lo: np.ndarray,
    hi: np.ndarray,
    axis: int,
    sign: int,
    R: np.ndarray,
    z: float,
    others: list[np.ndarray],
    filled: bool,
    frames: list[Frame],
    opts: SegmentationOptions,
) -> None:
    """Move one side of the rectangle [lo, hi] (frame ``R``; the side at ``hi``/``lo`` of ``axis``
    for ``sign`` +1/-1) outwards in place, ``voxel`` by ``voxel`` up to ``complete_max``, while the
    new strip at height ``z`` lies where no camera sees past (at most ``merge_free``), in
    positively occluded space and outside every footprint in ``others`` (grown by ``short_link``)."""
    other = 1 - axis
    # a cut side's strip is shrunk by merge_margin at both ends, as the rejoin
    # tests its primitive: rays graze past the noisy corners of the visible top
    m = opts.merge_margin if filled else 0.0
    for _ in range(int(opts.complete_max / opts.voxel)):
        edge = (hi if sign > 0 else lo)[axis] + sign * opts.voxel
        along = np.arange(lo[other] + m, hi[other] - m + 1e-9, opts.voxel)
        strip = np.zeros((len(along), 2))
        strip[:, axis], strip[:, other] = edge, along
        world = strip @ R.T
        if free_share(frames, world, z, opts) > opts.merge_free:
            break
        # into positively occluded space only (missing depth is no evidence)
        pts = np.c_[world, np.full(len(world), z)]
        if hidden(frames, pts, opts.gap_depth).mean() < 0.5:
            break
        if any(point_in_convex_polygon(world, ccw(hl), opts.short_link).any() for hl in others):
            break
        if sign > 0:
            hi[axis] = edge
        else:
            lo[axis] = edge


def occluded_disc(
    hull: np.ndarray,
    z: float,
    others: list[np.ndarray],
    frames: list[Frame],
    opts: SegmentationOptions,
    circle: tuple | None = None,
) -> Primitive | None:
    """The circle of a footprint's boundary arc as a cylinder, if the occlusion allows it: the disc
    (shrunk by ``merge_margin``) lies where no camera sees past it at height ``z`` (at most
    ``merge_free``) and inside no other segment's footprint hull. A sliver of a can beside its
    occluder has too short an arc for the unconditional completion (``arc_fraction``), yet its
    circle is the only body the free space and the neighbours leave room for. ``circle``: the
    footprint's ``arc_circle`` when the caller has it already."""
    c, r, _ = circle if circle is not None else arc_circle(hull, 0.002, 0.15, np.random.default_rng(opts.seed))
    a = np.arange(-r + opts.merge_margin, r - opts.merge_margin + 1e-9, opts.voxel)
    g = np.stack(np.meshgrid(a, a), axis=-1).reshape(-1, 2)
    disc = g[np.linalg.norm(g, axis=1) <= r - opts.merge_margin] + c
    if not len(disc) or free_share(frames, disc, z, opts) > opts.merge_free:
        return None
    if any(point_in_convex_polygon(disc, ccw(hl)).any() for hl in others):
        return None
    return CylinderPrimitive("cylinder", (float(c[0]), float(c[1])), float(r))
