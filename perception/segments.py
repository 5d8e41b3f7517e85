"""The data types segmentation hands on: its options, support planes and object segments.

Segmentation (``perception.segmentation``), its occlusion reasoning (``perception.occlusion``),
reconstruction, tracking and the quality check all read these; they live here so that none of
those modules imports another only for a type. ``perception.segmentation`` re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np

from perception.footprint import point_in_convex_polygon

UNKNOWN_LABEL = "unknown"


class BoxPrimitive(NamedTuple):
    """A box footprint in the base frame's xy: center, side lengths (w, h) and the direction of the
    ``w`` side in degrees (``cv2.minAreaRect``'s convention)."""

    kind: Literal["box"]
    center: tuple[float, float]
    size: tuple[float, float]
    angle_deg: float


class CylinderPrimitive(NamedTuple):
    """A disc footprint in the base frame's xy: center and radius."""

    kind: Literal["cylinder"]
    center: tuple[float, float]
    radius: float


# The shape the segmentation hands the reconstruction for a segment it completed (a tuple, so
# ``primitive[0]`` is its kind and the fields follow in order)
Primitive = BoxPrimitive | CylinderPrimitive


@dataclass
class SegmentationOptions:
    """Parameters of support detection and clustering (lengths in meters, base frame)."""

    crop_lower: tuple[float, float, float] = (0.0, -0.7, -0.1)  # workspace crop box
    crop_upper: tuple[float, float, float] = (1.2, 0.7, 1.0)
    voxel: float = 0.004  # down-sampling for plane search and clustering
    plane_voxel: float = 0.01  # coarser grid for the RANSAC plane search
    plane_distance: float = 0.006  # RANSAC inlier distance; a few noise sigmas at 1 m
    plane_iterations: int = 300
    max_tilt_deg: float = 15.0  # supports are near horizontal
    min_support_area: float = 0.04  # m^2 of visible surface: more than any object top, so a book is not a table
    max_supports: int = 3
    # a plane less than ``object_top_height`` above a support found before it, whose footprint fits in
    # ``object_top_extent`` x ``object_top_extent``, is an object's top (a cereal box or a laptop lying
    # flat, 0.05-0.07 m^2), not a board: shelf boards stand 30 cm or more apart and span the shelf
    object_top_height: float = 0.15
    object_top_extent: float = 0.40
    max_plane_attempts: int = 8
    min_object_height: float = 0.008  # points closer to a support belong to it
    max_object_height: float = 0.6
    # points up to this far below a support plane and within ``support_edge_margin`` of its
    # footprint are the support's own edge faces (a shelf board's front), never objects
    support_edge_depth: float = 0.03
    support_edge_margin: float = 0.012
    cluster_eps: float = 0.012  # neighbour distance linking points of one object; < the 3 cm gap
    # Touching objects (packed clutter): a link longer than ``short_link`` joins two voxels only
    # if their chromaticity (shading-invariant color) differs by less than ``color_edge`` and the
    # surface does not fold inwards between them (a concave crease, where two bodies meet,
    # deeper than ``concave_sin``) and no camera sees past its midpoint by more than
    # ``gap_depth`` (empty space between two bodies of one color). Links shorter than ``short_link`` hold
    # unless they cross a color edge and a concave crease or a depth edge, so texture edges
    # inside one surface do not split an object. ``separate_touching`` False: plain
    # Euclidean clustering.
    separate_touching: bool = True
    short_link: float = 0.0045
    color_edge: float = 0.06
    concave_sin: float = 0.25
    gap_depth: float = 0.005  # a camera measuring this far behind a link's midpoint sees a gap (~3 noise sigmas at 1 m)
    normal_radius: float = 0.012
    # depth continuity in the image (see segmentation._depth_jump_between): a jump larger than this between
    # neighbouring valid pixels on the segment between two linked voxels is an occluding contour.
    # ~3.5 sigma of the difference of two noisy pixels at 1.2 m; 0 switches the test off
    depth_jump: float = 0.01
    see_tolerance: float = 0.01  # a frame sees a voxel when it measures its depth within this
    # links between two depth-continuous image surfaces of at least this many pixels are cut
    # (see segmentation._surface_components); 0 switches the test off
    surface_pixels: int = 100
    missing_run: int = 2  # missing pixels in a row between two voxels across a color edge: a depth edge
    # occlusion splits: see perception.occlusion.merge_occlusion_splits
    merge_gap: float = 0.12  # the shadow of a 9 cm wide object
    merge_top: float = 0.01
    merge_fill: float = 0.6  # the union footprint fills its rectangle this much before the free-space test
    merge_margin: float = 0.006  # the merged primitive shrunk by this much before the free-space test
    merge_free: float = 0.04  # share of the merged primitive's top face a camera may see past (noise)
    # the same 2.5 mm below the top (where the rectangle's overshoot past a true edge shows more: a
    # book cut by a shadow 5 %; two cans behind a tall box 25 %)
    merge_free_top: float = 0.1
    merge_hidden: float = 0.8  # share of the line between the pieces some camera sees a nearer surface in front of
    # partly hidden boxes: see perception.occlusion.complete_hidden_boxes
    complete_hidden: bool = True
    complete_depth: float = 0.003  # free space tested this far below the body's top
    complete_max: float = 0.1  # a side grows at most this far (longer than any tabletop box side)
    box_fill: float = 0.85  # = ReconstructionOptions.box_fill / cylinder_fill: these footprints are complete
    cylinder_fill: float = 0.82
    # where in the occluded interval a hidden side is put: 0 = at the visible extent, 1 = as far
    # as the evidence allows; 0.5, the middle, minimizes the expected error when every position
    # in between is equally likely
    complete_fraction: float = 0.5
    # partly hidden cylinders: a footprint whose outline is an arc of one circle on at least this
    # share of it (below the reconstruction's unconditional ``arc_fraction``) is completed to that
    # circle when the disc lies where no camera sees past its top and clear of every neighbour
    arc_occluded: float = 0.5
    # a footprint that fills its rectangle grows across a side only where that side lies along a
    # nearer segment's shadow (``cut_share`` of the side within ``voxel`` of the shadow's edge)
    complete_cut: bool = True
    cut_share: float = 0.5
    # where such a cut side is put in its occluded interval: a footprint that fills its rectangle
    # shows most of its body, and shadows run far behind tall objects
    # (measured: docs/measurements.md#perception-where-a-cut-side-is-put)
    cut_fraction: float = 0.3
    min_cluster_voxels: int = 25
    boundary_margin: float = 0.006
    seed: int = 0  # RANSAC seed, for reproducible results


@dataclass
class SupportPlane:
    """A support plane n . p + d = 0 (n unit, pointing up) and its footprint (convex hull in xy)."""

    normal: np.ndarray
    offset: float
    hull_xy: np.ndarray  # (k, 2) counter-clockwise
    inliers: np.ndarray  # (n, 3) voxel points on the plane

    @property
    def height(self) -> float:
        """z of the plane above the footprint's center."""
        c = self.hull_xy.mean(axis=0)
        n = self.normal
        return float(-(self.offset + n[0] * c[0] + n[1] * c[1]) / n[2])

    def signed_height(self, points: np.ndarray) -> np.ndarray:
        return points @ self.normal + self.offset

    def contains_xy(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        return point_in_convex_polygon(xy, self.hull_xy, margin)


@dataclass
class Segment:
    """One object segment: indices into the merged cloud, its points, support index and label."""

    index: int
    point_index: np.ndarray
    points: np.ndarray
    support: int
    label: str = UNKNOWN_LABEL
    instance: int | None = None  # ground-truth instance id (simulated frames only)
    label_purity: float = 0.0  # fraction of the segment's labelled pixels that voted for ``label``
    # pieces rejoined across a shadow: the box or cylinder (base-frame xy) that explained the union
    primitive: Primitive | None = None
