"""Segmentation: support planes (table top, shelf boards) by RANSAC and object segments by clustering that separates touching objects.

Pipeline: back-project all frames into the base frame, crop to the workspace, voxel down-sample,
find near-horizontal planes with a large visible area (supports), drop each support's own
points and edge faces (up to ``support_edge_depth`` below it), assign every remaining point to
the nearest support below it, cluster those points (voxels closer than ``cluster_eps`` linked,
links cut at color edges, concave creases, depth edges and between two depth-continuous image
surfaces: ``_link_clusters``, ``_surface_components``), rejoin pieces a nearer object's shadow
cut apart when one box or cylinder explains them (``perception.occlusion.merge_occlusion_splits``),
complete partly hidden boxes and cylinders into the occluded space
(``perception.occlusion.complete_hidden_boxes``), and label each cluster by a majority vote of
the ground-truth instance masks when the frames carry them ("unknown" otherwise).

Documented skips (reported in ``Segmentation.skipped``, never silently dropped): a cluster
with fewer than ``min_cluster_voxels`` voxels (noise), a cluster touching the workspace crop
boundary, and a cluster touching the image border in every frame that sees it (both would be
cut off, so its reconstruction would be wrong).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from casco_robot.errors import CascoError
from perception.footprint import convex_hull_2d, polygon_inside_distance
from perception.frames import Frame
from perception.occlusion import complete_hidden_boxes, merge_occlusion_splits, sees_past
from perception.pointcloud import PointCloud, backproject, crop_mask, merge, voxel_downsample
from perception.segments import UNKNOWN_LABEL, Primitive, Segment, SegmentationOptions, SupportPlane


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


def _largest_region(cells: np.ndarray, link: int = 3) -> np.ndarray:
    """Mask of the occupied grid cells in the largest 8-connected region of the ``link`` times
    coarser grid: 12 mm cells, the clustering distance, so that a sparse view of one surface (95 % of
    the pixels dropped) still hangs together while object tops apart do not."""
    from scipy import ndimage

    if len(cells) == 0:
        return np.zeros(0, dtype=bool)
    coarse = np.floor_divide(cells, link)
    ij = coarse - coarse.min(axis=0) + 1
    grid = np.zeros(ij.max(axis=0) + 2, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    lab, n = ndimage.label(grid, structure=np.ones((3, 3)))
    if n == 0:
        return np.zeros(len(cells), dtype=bool)
    of_cell = lab[ij[:, 0], ij[:, 1]]
    counts = np.bincount(of_cell)[1:]  # fine cells per coarse region
    return of_cell == int(np.argmax(counts)) + 1


def detect_supports(points: np.ndarray, opts: SegmentationOptions) -> list[SupportPlane]:
    """Near-horizontal planes with a visible area of at least ``min_support_area``, largest first;
    not the top of an object standing on one of them (``_object_top``).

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
        _, inl_list = pcd.segment_plane(opts.plane_distance, 3, opts.plane_iterations)
        inl = np.asarray(inl_list, dtype=np.int64)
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
            # between runs, the fixed point does not, so the same frames give the same scene bit
            # for bit (and the same roadmap cache key).
            # Measured: docs/measurements.md#perception-the-support-planes-refit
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
            region = _largest_region(cells)
            area = float(region.sum()) * opts.voxel**2
            top = (cells[region] + 0.5) * opts.voxel
            if area >= opts.min_support_area and len(xy) >= 3 and not _object_top(n, d, top, supports, opts):
                supports.append(SupportPlane(n, d, convex_hull_2d(xy), points[on]))
                free &= ~on
                keep &= np.abs(remaining @ n + d) >= opts.plane_distance
        remaining = remaining[keep]
    return supports


def _object_top(
    n: np.ndarray, d: float, xy: np.ndarray, supports: list[SupportPlane], opts: SegmentationOptions
) -> bool:
    """Whether the plane (``n``, ``d``) over the points ``xy`` is the top of an object standing on a
    support found before it: less than ``object_top_height`` above it, and its footprint within
    ``object_top_extent`` on its long side (``SegmentationOptions``)."""
    import cv2

    c = xy.mean(axis=0)
    z = float(-(d + n[0] * c[0] + n[1] * c[1]) / n[2])
    if not any(0.0 < z - s.height < opts.object_top_height for s in supports):
        return False
    _, (w, h), _ = cv2.minAreaRect(xy.astype(np.float32))
    return max(w, h) < opts.object_top_extent


def frames_cloud(frames: list[Frame], opts: SegmentationOptions) -> PointCloud:
    cloud = merge([backproject(f, i) for i, f in enumerate(frames)])
    return cloud.select(crop_mask(cloud.points, opts.crop_lower, opts.crop_upper))


def euclidean_clusters(points: np.ndarray, eps: float) -> np.ndarray:
    """Cluster label of each point: connected components of the points closer than ``eps`` (plain
    Euclidean clustering, no touching-object cuts)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pairs = cKDTree(points).query_pairs(eps, output_type="ndarray")
    n = len(points)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(g, directed=False)
    return labels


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
            # 8-neighbours: a surface stays one through heavy random dropout (site percolation on the
            # 8-connected grid), as the dropout benchmark needs: docs/perception.md#segmentation, (e)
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
    surface: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Connected components of the voxel graph: Euclidean links, cut at color edges, concave
    creases and where a camera sees past the link's midpoint (a gap between two bodies).

    Normals (for the crease test; ``eyes`` None: no crease test) are estimated within each
    color region, so a voxel on one body next to a differently colored body keeps its own
    surface's normal instead of a blend of both. ``surface``: per voxel, the id of its depth-continuous
    image surface and its frame (``_surface_components``; None: no surface test)."""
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
            keep[long_[sees_past(frames, 0.5 * (points[i[long_]] + points[j[long_]]), opts.gap_depth)]] = False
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
    best = max(per_id, key=lambda i: per_id[i])
    labels = next(f.instance_labels for f in frames if f.instance_labels is not None)
    return labels.get(best, UNKNOWN_LABEL), best, per_id[best] / sum(per_id.values())


def segment_frames(
    frames: Frame | list[Frame],
    opts: SegmentationOptions | None = None,
    exclude: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> Segmentation:
    """Support planes and object segments of one or more calibrated frames of the same scene.

    ``exclude``: optional ``(points (N, 3), frame index (N,)) -> bool (N,)``, True for points that belong
    to no object or support (the arm's own surface, where it was in that frame); they are dropped from
    the cloud before anything else.

    Raises FrameError for frames without any depth and SupportPlaneError when nothing
    in the crop looks like a table top or shelf board.
    """
    opts = opts or SegmentationOptions()
    frames = [frames] if isinstance(frames, Frame) else list(frames)
    cloud = frames_cloud(frames, opts)
    if exclude is not None and len(cloud):
        cloud = cloud.select(~np.asarray(exclude(cloud.points, cloud.frame_index), dtype=bool))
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
    best_s, on_support = _assign_supports(vox, supports, opts)
    obj_vox = np.flatnonzero((best_s >= 0) & ~on_support)
    n_unsupported = int(((best_s < 0) & ~on_support).sum())

    segments: list[Segment] = []
    skipped: list[SkippedCluster] = []
    if len(obj_vox):
        if opts.separate_touching:
            labels, hints = _touching_clusters(frames, cloud, vox, inverse, obj_vox, opts)
        else:
            labels, hints = euclidean_clusters(vox[obj_vox], opts.cluster_eps), {}
        segments, skipped = _cluster_segments(frames, cloud, inverse, obj_vox, labels, hints, best_s, opts)
    if opts.separate_touching and opts.complete_hidden:
        complete_hidden_boxes(segments, supports, frames, opts)
    return Segmentation(cloud, supports, segments, skipped, n_unsupported)


def _assign_supports(
    vox: np.ndarray, supports: list[SupportPlane], opts: SegmentationOptions
) -> tuple[np.ndarray, np.ndarray]:
    """Per voxel, the closest support below it whose footprint holds it (a shelf board above the
    table wins; -1: none within the object height band) and whether it is a support's own point
    (on the plane, or its front face just below it)."""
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
    return best_s, on_support


def _touching_clusters(
    frames: list[Frame],
    cloud: PointCloud,
    vox: np.ndarray,
    inverse: np.ndarray,
    obj_vox: np.ndarray,
    opts: SegmentationOptions,
) -> tuple[np.ndarray, dict[int, Primitive]]:
    """Cluster labels of the object voxels ``vox[obj_vox]`` with touching objects separated
    (``_link_clusters``) and occlusion splits rejoined, and the primitive of each rejoined cluster."""
    vcol: np.ndarray = np.stack(  # float: bincount with weights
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
    return merge_occlusion_splits(pts, labels, vcol[obj_vox], frames, opts)


def _cluster_segments(
    frames: list[Frame],
    cloud: PointCloud,
    inverse: np.ndarray,
    obj_vox: np.ndarray,
    labels: np.ndarray,
    hints: dict[int, Primitive],
    best_s: np.ndarray,
    opts: SegmentationOptions,
) -> tuple[list[Segment], list[SkippedCluster]]:
    """One segment per cluster of the object voxels (``labels``, per ``obj_vox``), on the support
    most of its voxels stand on, labelled by vote; the clusters that are noise or cut off skipped."""
    segments: list[Segment] = []
    skipped: list[SkippedCluster] = []
    voxel_cluster = np.full(len(best_s), -1)
    voxel_cluster[obj_vox] = labels
    point_cluster = voxel_cluster[inverse]
    order = np.argsort(point_cluster, kind="stable")
    starts = np.searchsorted(point_cluster[order], np.arange(labels.max() + 2))
    for c in range(labels.max() + 1):
        n_vox = int((labels == c).sum())
        idx = order[starts[c] : starts[c + 1]]
        pts = cloud.points[idx]
        fi, px = cloud.frame_index[idx], cloud.pixel[idx]
        why = _skip_reason(n_vox, pts, fi, px, frames, opts)
        if why is not None:
            c0, c1, c2 = (float(v) for v in pts.mean(axis=0))
            skipped.append(SkippedCluster(len(idx), (c0, c1, c2), why))
            continue
        support = int(np.bincount(best_s[voxel_cluster == c]).argmax())
        label, inst, purity = _vote_label(frames, fi, px)
        segments.append(Segment(len(segments), idx, pts, support, label, inst, purity, hints.get(c)))
    return segments, skipped


def _skip_reason(
    n_vox: int, pts: np.ndarray, fi: np.ndarray, px: np.ndarray, frames: list[Frame], opts: SegmentationOptions
) -> str | None:
    """Why a cluster (``n_vox`` voxels, its points, their frames and pixels) is no segment, or None."""
    if n_vox < opts.min_cluster_voxels:
        return f"only {n_vox} voxels (< min_cluster_voxels={opts.min_cluster_voxels}): noise"
    lo, hi = np.asarray(opts.crop_lower), np.asarray(opts.crop_upper)
    if np.any(pts.min(axis=0) <= lo + opts.boundary_margin) or np.any(pts.max(axis=0) >= hi - opts.boundary_margin):
        return "touches the workspace crop boundary (object cut off)"
    if _touches_image_border(fi, px, frames):
        return "touches the image border in every frame that sees it (object cut off)"
    return None
