"""Segmentation: support planes (table top, shelf boards) by RANSAC and object segments by clustering that separates touching objects.

Pipeline: back-project all frames into the base frame, crop to the workspace, voxel down-sample,
find near-horizontal planes with a large visible area (supports), drop each support's own
points and edge faces (up to ``support_edge_depth`` below it), assign every remaining point to
the nearest support below it, cluster those points (voxels closer than ``cluster_eps`` linked,
links cut at color edges, concave creases, depth edges and between two depth-continuous image
surfaces: ``_link_clusters``, ``_surface_components``), rejoin pieces a
nearer object's shadow cut apart when one box or cylinder explains them
(``_merge_occlusion_splits``), complete partly hidden boxes and cylinders into the occluded
space (``_complete_hidden_boxes``), and label each cluster by a majority vote of the
ground-truth instance masks when the frames carry them ("unknown" otherwise).

Documented skips (reported in ``Segmentation.skipped``, never silently dropped): a cluster
with fewer than ``min_cluster_voxels`` voxels (noise), a cluster touching the workspace crop
boundary, and a cluster touching the image border in every frame that sees it (both would be
cut off, so its reconstruction would be wrong).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from casco_robot.errors import CascoError
from perception.footprint import (
    arc_circle,
    ccw,
    convex_hull_2d,
    hull2d,
    outline_samples,
    point_in_convex_polygon,
    polygon_inside_distance,
    rect_fill,
)
from perception.frames import Frame, measured_depth
from perception.pointcloud import PointCloud, backproject, crop_mask, merge, voxel_downsample
from perception.segments import UNKNOWN_LABEL, Segment, SegmentationOptions, SupportPlane


class SupportPlaneError(CascoError):
    """No support plane (table top, shelf board) was found in the point cloud."""


@dataclass
class SkippedCluster:
    n_points: int
    centroid: tuple[float, float, float]
    reason: str


@dataclass
class Segmentation:
    cloud: PointCloud
    supports: list[SupportPlane]
    segments: list[Segment]
    skipped: list[SkippedCluster] = field(default_factory=list)
    n_unsupported: int = 0  # points above no support (ignored)


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares plane through ``points``: unit normal (pointing up) and offset."""
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    n = vt[2]
    if n[2] < 0:
        n = -n
    return n, float(-n @ c)


def _largest_connected_area(cells: np.ndarray, cell: float, link: int = 3) -> float:
    """Area (m^2) of the occupied grid cells in the largest 8-connected region of the ``link``
    times coarser grid: 12 mm cells, the clustering distance, so that a sparse view of one
    surface (95 % of the pixels dropped) still hangs together while object tops apart do not."""
    from scipy import ndimage

    if len(cells) == 0:
        return 0.0
    coarse = np.floor_divide(cells, link)
    ij = coarse - coarse.min(axis=0) + 1
    grid = np.zeros(ij.max(axis=0) + 2, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    lab, n = ndimage.label(grid, structure=np.ones((3, 3)))
    if n == 0:
        return 0.0
    counts = np.bincount(lab[ij[:, 0], ij[:, 1]])[1:]  # fine cells per coarse region
    return float(counts.max()) * cell**2


def detect_supports(points: np.ndarray, opts: SegmentationOptions) -> list[SupportPlane]:
    """Near-horizontal planes with a visible area of at least ``min_support_area``, largest first.

    RANSAC runs on a coarse voxel grid (``plane_voxel``) for speed; each plane is then refit
    by least squares on the fine points within ``plane_distance``.
    """
    import open3d as o3d

    o3d.utility.random.seed(opts.seed)
    coarse, _ = voxel_downsample(points, opts.plane_voxel)
    supports: list[SupportPlane] = []
    free = np.ones(len(points), dtype=bool)  # fine points not yet claimed by a support
    remaining = coarse
    for _ in range(opts.max_plane_attempts):
        if len(supports) >= opts.max_supports or len(remaining) < 10:
            break
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(remaining))
        _, inl = pcd.segment_plane(opts.plane_distance, 3, opts.plane_iterations)
        inl = np.asarray(inl, dtype=np.int64)
        # RANSAC finds the plane with the most inliers: when even that one covers less than a
        # support's area, no support is left
        if len(inl) * opts.plane_voxel**2 < opts.min_support_area:
            break
        keep = np.ones(len(remaining), dtype=bool)
        keep[inl] = False
        n, d = fit_plane(remaining[inl])
        tilt = np.degrees(np.arccos(np.clip(n[2], -1.0, 1.0)))
        if tilt <= opts.max_tilt_deg:
            on = free & (np.abs(points @ n + d) < opts.plane_distance)
            # Refit until the inlier set is a fixed point: Open3D's multi-threaded RANSAC varies
            # by ~1e-7 m between runs, the fixed point does not, so the same frames give the
            # same scene bit for bit (and the same roadmap cache key).
            for _ in range(8):
                if on.sum() < 3:
                    break
                n, d = fit_plane(points[on])
                on_next = free & (np.abs(points @ n + d) < opts.plane_distance)
                if np.array_equal(on_next, on):
                    break
                on = on_next
            xy = points[on][:, :2]
            # covered area (occupied cells), not the hull: tops of several objects at one
            # height span a wide hull but cover little
            cells = (
                np.unique(np.floor(xy / opts.voxel).astype(np.int64), axis=0)
                if len(xy)
                else np.zeros((0, 2), dtype=np.int64)
            )
            # one connected surface: the tops of packed objects at one height (a book, two
            # sponges, bowl rims) can together cover a board's area, but each is its own island
            area = _largest_connected_area(cells, opts.voxel)
            if area >= opts.min_support_area and len(xy) >= 3:
                supports.append(SupportPlane(n, d, convex_hull_2d(xy), points[on]))
                free &= ~on
                keep &= np.abs(remaining @ n + d) >= opts.plane_distance
        remaining = remaining[keep]
    return supports


def frames_cloud(frames: list[Frame], opts: SegmentationOptions) -> PointCloud:
    cloud = merge([backproject(f, i) for i, f in enumerate(frames)])
    return cloud.select(crop_mask(cloud.points, opts.crop_lower, opts.crop_upper))


def _euclidean_clusters(points: np.ndarray, eps: float) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(points).query_pairs(eps, output_type="ndarray")
    n = len(points)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return labels


def _sees_past(frames: list[Frame], points: np.ndarray, tol: float) -> np.ndarray:
    """For each point, whether some frame measures depth more than ``tol`` behind it: empty space."""
    out = np.zeros(len(points), dtype=bool)
    for f in frames:
        inside, z, d = measured_depth(f, points)
        out |= inside & (d > 0) & (d > z + tol)
    return out


def _depth_jump_between(
    frames: list[Frame], a: np.ndarray, b: np.ndarray, see_tol: float, jump: float, missing_run: int = 0
) -> np.ndarray:
    """For each pair of points (a[k], b[k]), whether some frame that sees both of them measures a
    depth jump larger than ``jump`` along the image segment between their pixels: the two are on
    different bodies (one occludes the other, or a gap lies between them; on one convex body the
    image segment between two visible points crosses only its visible surface, and a view in which
    two bodies look continuous, one just behind the other's rim, is no evidence against another
    view's jump). A frame sees a point when it measures its depth within ``see_tol``; pairs no
    frame sees both of carry no evidence (False). Missing pixels are bridged; with ``missing_run`` > 0 a run of that many missing
    pixels between the two also counts as a jump (depth sensors drop the pixels of a depth edge)."""
    cut = np.zeros(len(a), dtype=bool)
    if not len(a):
        return cut
    for f in frames:
        T = np.linalg.inv(f.T_base_camera)
        K = f.intrinsics
        uvz = []
        for p in (a, b):
            pc = p @ T[:3, :3].T + T[:3, 3]
            z = np.maximum(pc[:, 2], 1e-6)
            uvz.append((pc[:, 0] / z * K.fx + K.cx, pc[:, 1] / z * K.fy + K.cy, pc[:, 2]))
        (ua, va, za), (ub, vb, zb) = uvz
        n = int(np.clip(np.ceil(np.max(np.maximum(np.abs(ub - ua), np.abs(vb - va)), initial=0.0)), 1, 32)) + 1
        t = np.linspace(0.0, 1.0, n)
        u = np.round(ua[:, None] + (ub - ua)[:, None] * t).astype(int)
        v = np.round(va[:, None] + (vb - va)[:, None] * t).astype(int)
        inside = ((u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)).all(axis=1) & (za > 0.05) & (zb > 0.05)
        d = np.zeros(u.shape)
        d[inside] = np.nan_to_num(f.depth[v[inside], u[inside]].astype(float), nan=0.0)
        sees = inside & (np.abs(d[:, 0] - za) < see_tol) & (np.abs(d[:, -1] - zb) < see_tol)
        # jump between consecutive valid samples (a missing run is bridged)
        valid = d > 0
        idx = np.where(valid, np.arange(n)[None], -1)
        last = np.maximum.accumulate(idx, axis=1)
        prev = np.concatenate([np.full((len(d), 1), -1), last[:, :-1]], axis=1)
        has = valid & (prev >= 0)
        dprev = np.take_along_axis(d, np.maximum(prev, 0), axis=1)
        big = (has & (np.abs(d - dprev) > jump)).any(axis=1)
        if missing_run > 0:
            # a missing run between two valid samples: the gap from the last valid sample
            big |= (has & (np.arange(n)[None] - prev > missing_run)).any(axis=1)
        cut |= sees & big
    return cut


def _surface_components(
    frames: list[Frame], cloud: PointCloud, keep: np.ndarray, jump: float, min_pixels: int
) -> np.ndarray:
    """Per cloud point, the id of the depth-continuous surface it lies on in its own frame: image
    8-neighbours among the ``keep`` points (those above a support) join when their depths differ
    by at most ``jump``; a missing pixel joins nothing. Surfaces under ``min_pixels`` (grazing
    slivers at a silhouette, or what heavy dropout leaves) are -1: no evidence. Two objects of one
    color whose gap the sensor dropped (depth-edge pixels) are two such surfaces; the visible
    surface of one convex body is one."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    comp = np.full(len(cloud), -1, dtype=np.int64)
    offset = 0
    for k, f in enumerate(frames):
        sel = np.flatnonzero((cloud.frame_index == k) & keep)
        if not len(sel):
            continue
        H, W = f.depth.shape
        img = np.full(H * W, -1, dtype=np.int64)
        img[cloud.pixel[sel]] = np.arange(len(sel))
        d = np.nan_to_num(f.depth.ravel().astype(float), nan=0.0)
        a = cloud.pixel[sel]
        ii, jj = [], []
        col = a % W
        for step, edge_ok in ((1, col != W - 1), (W, True), (W + 1, col != W - 1), (W - 1, col != 0)):
            # 8-neighbours: a surface stays one through random dropout up to ~60 % of its pixels
            # (site percolation on the 8-connected grid), as the dropout benchmark needs
            b = a + step
            ok = (b < H * W) & edge_ok
            a_, b_ = a[ok], b[ok]
            ok = img[b_] >= 0
            a_, b_ = a_[ok], b_[ok]
            ok = np.abs(d[a_] - d[b_]) <= jump
            ii.append(img[a_[ok]])
            jj.append(img[b_[ok]])
        i, j = np.concatenate(ii), np.concatenate(jj)
        n, lab = connected_components(coo_matrix((np.ones(len(i)), (i, j)), shape=(len(sel), len(sel))), directed=False)
        size = np.bincount(lab, minlength=n)
        comp[sel] = np.where(size[lab] >= min_pixels, lab + offset, -1)
        offset += n
    return comp


def _link_clusters(
    points: np.ndarray,
    colors: np.ndarray,
    eyes: np.ndarray | None,
    opts: SegmentationOptions,
    frames: list[Frame] | None = None,
    surface: np.ndarray | None = None,
) -> np.ndarray:
    """Connected components of the voxel graph: Euclidean links, cut at color edges, concave
    creases and where a camera sees past the link's midpoint (a gap between two bodies).

    Normals (for the crease test; ``eyes`` None: no crease test) are estimated within each
    color region, so a voxel on one body next to a differently colored body keeps its own
    surface's normal instead of a blend of both."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(points).query_pairs(opts.cluster_eps, output_type="ndarray")
    n = len(points)
    if opts.separate_touching and len(pairs):
        i, j = pairs[:, 0], pairs[:, 1]
        d = points[i] - points[j]
        dist = np.linalg.norm(d, axis=1)
        chroma = colors / np.maximum(colors.sum(axis=1, keepdims=True), 1e-6)
        same_color = np.abs(chroma[i] - chroma[j]).max(axis=1) < opts.color_edge
        keep = same_color
        short = dist < opts.short_link
        normals = None
        cdiff = np.abs(chroma[i] - chroma[j]).max(axis=1)
        weak_edge = cdiff >= 0.5 * opts.color_edge
        if eyes is not None:
            # regions bounded by weak color edges too: a grey can's rim just in front of a
            # bluish glass's side must keep the rim's normal for the crease between them to show
            _, region = connected_components(
                coo_matrix((np.ones(int((~weak_edge).sum())), (i[~weak_edge], j[~weak_edge])), shape=(n, n)),
                directed=False,
            )
            normals = _voxel_normals(points, eyes, opts.normal_radius, region)
            # convex or flat: (n_i - n_j) . (x_i - x_j) >= 0 up to noise; concave below
            fold = np.einsum("ij,ij->i", normals[i] - normals[j], d) / np.maximum(dist, 1e-9)
            concave = fold <= -opts.concave_sin
            keep &= ~concave
            # a short link across a color edge and a concave crease joins two bodies that noise
            # brought within 4.5 mm (a texture edge lies on one convex or flat surface)
            short &= same_color | ~concave
        if frames:
            long_ = np.flatnonzero(keep & (dist >= opts.short_link))
            keep[long_[_sees_past(frames, 0.5 * (points[i[long_]] + points[j[long_]]), opts.gap_depth)]] = False
        if frames and opts.depth_jump > 0:
            # a short link across a color edge (a texture edge, or two bodies noise brought within
            # 4.5 mm) holds only where the image shows one continuous surface between its voxels:
            # a depth jump between them is an occluding contour
            # and so does a long link across a weak color edge (half ``color_edge`` or more: a
            # cream candle beside a grey can differ in brightness more than in chromaticity); for
            # these links a run of missing pixels between the voxels counts as a depth edge too
            test = np.flatnonzero((short & ~same_color) | (keep & ~short & weak_edge))
            jumped = _depth_jump_between(
                frames, points[i[test]], points[j[test]], opts.see_tolerance, opts.depth_jump, opts.missing_run
            )
            keep[test[jumped]] = False
            short[test[jumped]] = False
        keep |= short
        if surface is not None:
            # per voxel (surface id, frame): a link between two depth-continuous surfaces of one
            # frame crosses a depth edge, whatever the colors (two same-colored bottles 6 mm apart)
            sid, sfr = surface
            keep &= ~((sid[i] >= 0) & (sid[j] >= 0) & (sid[i] != sid[j]) & (sfr[i] == sfr[j]))
        pairs = pairs[keep]
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return labels


def _hidden(frames: list[Frame], points: np.ndarray, tol: float) -> np.ndarray:
    """For each point, whether some frame measures a surface more than ``tol`` in front of it."""
    out = np.zeros(len(points), dtype=bool)
    for f in frames:
        inside, z, d = measured_depth(f, points)
        out |= inside & (d > 0) & (d < z - tol)
    return out


def _free_share(frames: list[Frame], xy: np.ndarray, z: float, opts: SegmentationOptions) -> float:
    """Share of the footprint samples ``xy`` at height ``z`` (just below a body's top face) at
    which some camera sees past: free space where the body would have to be."""
    pts = np.c_[xy, np.full(len(xy), z)]
    return float(_sees_past(frames, pts, opts.gap_depth).mean()) if len(pts) else 1.0


def _one_primitive_fits(
    pieces: list[np.ndarray], top: float, frames: list[Frame], opts: SegmentationOptions, fill: float
) -> tuple | None:
    """Whether one box (the union footprint's minimum-area rectangle, when the footprint fills it
    by ``merge_fill``) or one cylinder (its minimum enclosing circle) explains two pieces: the
    primitive, shrunk by ``merge_margin``, lies where no camera sees past its top face (at most
    ``merge_free`` of it). Two bodies of one color behind one occluder fail: the camera sees the
    table where their joint box or cylinder would have to be. Returns the primitive that fits
    (``("box", (cx, cy), (w, h), angle_deg)`` or ``("cylinder", (cx, cy), r)``, base-frame xy) or None."""
    import cv2

    xy = np.concatenate(pieces)[:, :2].astype(np.float32)
    step, m = opts.voxel, opts.merge_margin
    candidates = []
    if fill >= opts.merge_fill:
        (cx, cy), (w, h), ang = cv2.minAreaRect(xy)
        a, b = np.arange(-w / 2 + m, w / 2 - m + 1e-9, step), np.arange(-h / 2 + m, h / 2 - m + 1e-9, step)
        g = np.stack(np.meshgrid(a, b), axis=-1).reshape(-1, 2)
        t = np.radians(ang)
        R = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
        candidates.append((("box", (cx, cy), (w, h), ang), g @ R.T + (cx, cy)))
    (cx, cy), r = cv2.minEnclosingCircle(xy)
    a = np.arange(-r + m, r - m + 1e-9, step)
    g = np.stack(np.meshgrid(a, a), axis=-1).reshape(-1, 2)
    candidates.append((("cylinder", (cx, cy), r), g[np.linalg.norm(g, axis=1) <= r - m] + (cx, cy)))
    # of the consistent primitives, the one whose outline the visible outline follows (a bowl's
    # arcs lie on its circle, a book's edges on its rectangle; the shadow's edges on neither)
    # each piece's own outline: the union's hull would add the chord across the hidden part,
    # which lies on the minimum-area rectangle's edge by construction
    outline = []
    for piece in pieces:
        try:
            outline.append(outline_samples(piece[:, :2]))
        except Exception:  # a degenerate (collinear) piece has no hull
            continue
    outline = np.concatenate(outline) if outline else xy.astype(float)

    def on_outline(prim) -> float:
        if prim[0] == "cylinder":
            d = np.abs(np.linalg.norm(outline - prim[1], axis=1) - prim[2])
        else:
            t = np.radians(prim[3])
            local = (outline - prim[1]) @ np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
            d = np.minimum(prim[2][0] / 2 - np.abs(local[:, 0]), prim[2][1] / 2 - np.abs(local[:, 1]))
        return float((np.abs(d) < 0.003).mean())

    # sampled 2 gap_depth below the top, so that noise on the top face itself is no evidence
    fits = [
        prim
        for prim, c in candidates
        if len(c) and _free_share(frames, c, top - 2 * opts.gap_depth, opts) <= opts.merge_free
    ]
    return max(fits, key=on_outline) if fits else None


def _complete_hidden_boxes(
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
    only across a side that a nearer segment's shadow cut (``_on_shadow_boundary``), its sides put
    ``cut_fraction`` of the way out. A footprint whose outline is an arc on ``arc_occluded`` of it,
    and which no box explains better, becomes that circle's cylinder if the occlusion allows it
    (``_occluded_disc``). Sets ``Segment.primitive``; round and non-convex footprints are left to
    the reconstruction."""
    import cv2

    hulls = []
    for sg in segments:
        try:
            hulls.append(hull2d(sg.points[:, :2]))
        except Exception:
            hulls.append(None)
    for k, sg in enumerate(segments):
        if sg.primitive is not None or len(sg.points) < 10:
            continue
        xy, hull = sg.points[:, :2], hulls[k]
        if hull is None:
            continue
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
            continue
        circle = arc_circle(hull, 0.002, 0.15, np.random.default_rng(opts.seed))
        arc = circle[2]
        if arc >= 0.6:
            continue
        base = supports[sg.support].height
        top = float(np.percentile(sg.points[:, 2], 95))
        # just below the top: lower, the body's own shadow behind it would pass for hidden space
        z = max(top - opts.complete_depth, base + 0.5 * (top - base))
        others = [hl for j, hl in enumerate(hulls) if j != k and hl is not None]
        outline = outline_samples(xy)
        edges = np.roll(hull, -1, axis=0) - hull
        best = None
        dirs = edges[np.linalg.norm(edges, axis=1) >= 0.01]
        if filled:
            # a footprint that fills its rectangle grows only across a side that another
            # segment's shadow cut: in its own rectangle's directions, and only those sides
            ang = np.radians(rect_deg)
            dirs = np.array([[np.cos(ang), np.sin(ang)]])
            shadows = [sh for j, o in enumerate(segments) if j != k for sh in _shadows(o.points, z, frames)]
            if not shadows:
                continue
        for e in dirs:
            t = float(np.arctan2(e[1], e[0]))
            R = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
            loc = xy @ R  # coordinates along (e, e-perpendicular)
            lo, hi = loc.min(axis=0), loc.max(axis=0)
            lo0, hi0 = lo.copy(), hi.copy()
            for axis in (0, 1):
                for sign in (-1, 1):
                    if filled and not _on_shadow_boundary(outline, lo0, hi0, axis, sign, R, shadows, opts):
                        continue
                    for _ in range(int(opts.complete_max / opts.voxel)):
                        edge = (hi if sign > 0 else lo)[axis] + sign * opts.voxel
                        other = 1 - axis
                        # a cut side's strip is shrunk by merge_margin at both ends, as the rejoin
                        # tests its primitive: rays graze past the noisy corners of the visible top
                        m = opts.merge_margin if filled else 0.0
                        along = np.arange(lo[other] + m, hi[other] - m + 1e-9, opts.voxel)
                        strip = np.zeros((len(along), 2))
                        strip[:, axis], strip[:, other] = edge, along
                        world = strip @ R.T
                        if _free_share(frames, world, z, opts) > opts.merge_free:
                            break
                        # into positively occluded space only (missing depth is no evidence)
                        pts = np.c_[world, np.full(len(world), z)]
                        if _hidden(frames, pts, opts.gap_depth).mean() < 0.5:
                            break
                        if any(point_in_convex_polygon(world, ccw(hl), opts.short_link).any() for hl in others):
                            break
                        if sign > 0:
                            hi[axis] = edge
                        else:
                            lo[axis] = edge
            if np.allclose(lo, lo0) and np.allclose(hi, hi0):
                continue
            frac = opts.cut_fraction if filled else opts.complete_fraction
            lo = lo0 + frac * (lo - lo0)
            hi = hi0 + frac * (hi - hi0)
            c = 0.5 * (lo + hi) @ R.T
            prim = (
                "box",
                (float(c[0]), float(c[1])),
                (float(hi[0] - lo[0]), float(hi[1] - lo[1])),
                float(np.degrees(t)),
            )
            ol = outline @ R
            d = np.minimum.reduce([ol[:, 0] - lo[0], hi[0] - ol[:, 0], ol[:, 1] - lo[1], hi[1] - ol[:, 1]])
            score = float((np.abs(d) < 0.003).mean())
            if best is None or score > best[0]:
                best = (score, prim)
        # a box only where the visible outline follows the box's edges better than one arc
        # (a can's outline is mostly its rim's arc even where it fills its circle poorly)
        if best is not None and best[0] > arc:
            sg.primitive = best[1]
        elif not filled and arc >= opts.arc_occluded:
            sg.primitive = _occluded_disc(hull, z, others, frames, opts, circle)


def _occluded_disc(
    hull: np.ndarray,
    z: float,
    others: list[np.ndarray],
    frames: list[Frame],
    opts: SegmentationOptions,
    circle: tuple | None = None,
) -> tuple | None:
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
    if not len(disc) or _free_share(frames, disc, z, opts) > opts.merge_free:
        return None
    if any(point_in_convex_polygon(disc, ccw(hl)).any() for hl in others):
        return None
    return ("cylinder", (float(c[0]), float(c[1])), float(r))


def _shadows(points: np.ndarray, z: float, frames: list[Frame]) -> list[np.ndarray]:
    """Per frame, the shadow a segment casts on the horizontal plane at height ``z`` seen from that
    frame's camera: the convex hull (counter-clockwise, xy) of its points above ``z`` projected
    from the camera center onto the plane. Empty when no point rises above ``z``."""
    above = points[points[:, 2] > z + 0.002]
    out = []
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


def _on_shadow_boundary(
    outline: np.ndarray, lo, hi, axis: int, sign: int, R: np.ndarray, shadows: list[np.ndarray], opts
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


def _merge_occlusion_splits(
    points: np.ndarray, labels: np.ndarray, colors: np.ndarray, frames: list[Frame], opts: SegmentationOptions
) -> tuple[np.ndarray, dict[int, tuple]]:
    """Rejoin the pieces of one object that a nearer object's shadow cut apart.

    Two clusters merge when they have one chromaticity, tops within ``merge_top`` of each other,
    lie within ``merge_gap``, the straight line between their closest points is positively
    hidden (for ``merge_hidden`` of its points some camera measures a surface in front: whatever
    separates them is nearer; missing depth is no evidence), and one box or cylinder around the
    union lies where no camera sees past it (``_one_primitive_fits``: a book or a bowl cut by a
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
    hints: dict[int, tuple] = {}

    def find(c):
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
                _hidden(frames, line, opts.gap_depth) & ~_sees_past(frames, line, opts.gap_depth)
            ).mean() < opts.merge_hidden:
                continue
            prim = _one_primitive_fits([pa, pb], max(ta, tb), frames, opts, rect_fill(np.concatenate([pa, pb])[:, :2]))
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


def _voxel_normals(points: np.ndarray, eyes: np.ndarray, radius: float, region: np.ndarray | None = None) -> np.ndarray:
    """Unit normals of the voxel cloud, oriented towards ``eyes``: per point (n, 3) the camera
    that saw it, or (k, 3) camera positions of which the nearest is taken; with ``region``, each
    region's normals from its own points only."""
    import open3d as o3d

    nrm = np.zeros_like(points)
    nrm[:, 2] = 1.0
    groups = (
        [np.arange(len(points))]
        if region is None
        else np.split(np.argsort(region, kind="stable"), np.cumsum(np.bincount(region))[:-1])
    )
    for g in groups:
        if len(g) < 3:
            continue
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[g]))
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=24))
        nrm[g] = np.asarray(pcd.normals)
    if eyes.shape == points.shape:  # per point, the camera that saw it
        to_eye = eyes - points
    else:
        to_eye = eyes[np.argmin(np.linalg.norm(points[:, None] - eyes[None], axis=2), axis=1)] - points
    flip = np.einsum("ij,ij->i", nrm, to_eye) < 0
    nrm[flip] *= -1
    return nrm


def _touches_image_border(seg_frames: np.ndarray, seg_pixels: np.ndarray, frames: list[Frame]) -> bool:
    for k in np.unique(seg_frames):
        K = frames[k].intrinsics
        v, u = np.divmod(seg_pixels[seg_frames == k], K.width)
        if not (u.min() <= 1 or v.min() <= 1 or u.max() >= K.width - 2 or v.max() >= K.height - 2):
            return False
    return True


def _vote_label(frames: list[Frame], seg_frames: np.ndarray, seg_pixels: np.ndarray) -> tuple[str, int | None, float]:
    votes: dict[tuple[int, int], int] = {}
    for k in np.unique(seg_frames):
        f = frames[k]
        if f.instance_ids is None:
            continue
        ids = f.instance_ids.ravel()[seg_pixels[seg_frames == k]]
        ids = ids[ids >= 0]
        for i, c in zip(*np.unique(ids, return_counts=True)):
            votes[(k, int(i))] = votes.get((k, int(i)), 0) + int(c)
    if not votes:
        return UNKNOWN_LABEL, None, 0.0
    # instance ids index the rendered scene's objects, so they agree across frames of one scene
    per_id: dict[int, int] = {}
    for (_, i), c in votes.items():
        per_id[i] = per_id.get(i, 0) + c
    best = max(per_id, key=per_id.get)
    labels = next(f.instance_labels for f in frames if f.instance_labels is not None)
    return labels.get(best, UNKNOWN_LABEL), best, per_id[best] / sum(per_id.values())


def segment_frames(frames: Frame | list[Frame], opts: SegmentationOptions | None = None, exclude=None) -> Segmentation:
    """Support planes and object segments of one or more calibrated frames of the same scene.

    ``exclude``: optional ``points (N, 3) -> bool (N,)``, True for points that belong to no object
    or support (the arm's own surface); they are dropped from the cloud before anything else.

    Raises FrameError for frames without any depth and SupportPlaneError when nothing
    in the crop looks like a table top or shelf board.
    """
    opts = opts or SegmentationOptions()
    frames = [frames] if isinstance(frames, Frame) else list(frames)
    cloud = frames_cloud(frames, opts)
    if exclude is not None and len(cloud):
        cloud = cloud.select(~np.asarray(exclude(cloud.points), dtype=bool))
    if len(cloud) == 0:
        raise SupportPlaneError(
            f"no depth point lies inside the workspace crop {opts.crop_lower}..{opts.crop_upper}; is T_base_camera right?"
        )
    vox, inverse = voxel_downsample(cloud.points, opts.voxel)
    supports = detect_supports(vox, opts)
    if not supports:
        raise SupportPlaneError(
            f"no support plane: no plane within {opts.max_tilt_deg} deg of horizontal with a footprint of "
            f"at least {opts.min_support_area} m^2 among {len(vox)} voxels in the crop"
        )
    # each voxel goes to the closest support below it (a shelf board above the table wins)
    best_h = np.full(len(vox), np.inf)
    best_s = np.full(len(vox), -1)
    on_support = np.zeros(len(vox), dtype=bool)
    for s, sp in enumerate(supports):
        h = sp.signed_height(vox)
        dist = polygon_inside_distance(vox[:, :2], sp.hull_xy)
        inside = dist >= -opts.voxel
        on_support |= inside & (np.abs(h) < opts.min_object_height)
        # the board's (or table's) own front edge lies just below its plane: structure, not an object
        near = dist >= -opts.support_edge_margin
        on_support |= near & (h > -opts.support_edge_depth) & (h < opts.min_object_height)
        cand = inside & (h >= opts.min_object_height) & (h <= opts.max_object_height) & (h < best_h)
        best_h[cand] = h[cand]
        best_s[cand] = s
    obj_vox = np.flatnonzero((best_s >= 0) & ~on_support)
    n_unsupported = int(((best_s < 0) & ~on_support).sum())

    segments: list[Segment] = []
    skipped: list[SkippedCluster] = []
    if len(obj_vox):
        if opts.separate_touching:
            vcol = np.stack(
                [np.bincount(inverse, weights=cloud.colors[:, k].astype(float), minlength=len(vox)) for k in range(3)],
                axis=1,
            )
            vcol /= np.maximum(np.bincount(inverse, minlength=len(vox)), 1)[:, None]
            # each voxel's normal faces a camera that saw it (the nearest camera need not have:
            # with several views, a side facing only the far camera would be flipped)
            cams = np.array([f.T_base_camera[:3, 3] for f in frames])
            seen_by = np.zeros(len(vox), dtype=np.int64)
            seen_by[inverse] = cloud.frame_index
            pts = vox[obj_vox]
            eyes = cams[seen_by[obj_vox]]
            surface = None
            if opts.surface_pixels > 0:
                is_obj = np.zeros(len(vox), dtype=bool)
                is_obj[obj_vox] = True
                comp = _surface_components(frames, cloud, is_obj[inverse], opts.depth_jump, opts.surface_pixels)
                vcomp = np.full(len(vox), -1, dtype=np.int64)
                vcomp[inverse] = comp  # the same last-written point as seen_by
                surface = (vcomp[obj_vox], seen_by[obj_vox])
            labels = _link_clusters(pts, vcol[obj_vox], eyes, opts, frames, surface)
            labels, hints = _merge_occlusion_splits(pts, labels, vcol[obj_vox], frames, opts)
        else:
            labels, hints = _euclidean_clusters(vox[obj_vox], opts.cluster_eps), {}
        voxel_cluster = np.full(len(vox), -1)
        voxel_cluster[obj_vox] = labels
        point_cluster = voxel_cluster[inverse]
        lo, hi = np.asarray(opts.crop_lower), np.asarray(opts.crop_upper)
        order = np.argsort(point_cluster, kind="stable")
        starts = np.searchsorted(point_cluster[order], np.arange(labels.max() + 2))
        for c in range(labels.max() + 1):
            n_vox = int((labels == c).sum())
            idx = order[starts[c] : starts[c + 1]]
            pts = cloud.points[idx]
            centroid = tuple(float(v) for v in pts.mean(axis=0))
            if n_vox < opts.min_cluster_voxels:
                skipped.append(
                    SkippedCluster(
                        len(idx),
                        centroid,
                        f"only {n_vox} voxels (< min_cluster_voxels={opts.min_cluster_voxels}): noise",
                    )
                )
                continue
            if np.any(pts.min(axis=0) <= lo + opts.boundary_margin) or np.any(
                pts.max(axis=0) >= hi - opts.boundary_margin
            ):
                skipped.append(
                    SkippedCluster(len(idx), centroid, "touches the workspace crop boundary (object cut off)")
                )
                continue
            fi, px = cloud.frame_index[idx], cloud.pixel[idx]
            if _touches_image_border(fi, px, frames):
                skipped.append(
                    SkippedCluster(
                        len(idx), centroid, "touches the image border in every frame that sees it (object cut off)"
                    )
                )
                continue
            support = int(np.bincount(best_s[voxel_cluster == c]).argmax())
            label, inst, purity = _vote_label(frames, fi, px)
            segments.append(Segment(len(segments), idx, pts, support, label, inst, purity, hints.get(c)))
    if opts.separate_touching and opts.complete_hidden:
        _complete_hidden_boxes(segments, supports, frames, opts)
    return Segmentation(cloud, supports, segments, skipped, n_unsupported)
