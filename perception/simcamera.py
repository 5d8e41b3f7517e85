"""A simulated RGB-D camera: renders a Scene on the CPU with Open3D raycasting.

It returns metric depth with a noise model, a simply shaded color image (object rgba times
a Lambertian term) and ground-truth instance masks and labels, so tests and the offline demo
exercise exactly the code path a real camera feeds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from casco_robot.scene import Scene, Shape
from perception.frames import Frame, Intrinsics, check_transform, depth_from_uint16, depth_to_uint16

if TYPE_CHECKING:
    import open3d as o3d

BACKGROUND_RGB = (40, 40, 48)


def _tensor(a: np.ndarray) -> o3d.core.Tensor:
    """``a`` as an Open3D tensor (its own dtype, on the CPU)."""
    import open3d as o3d

    # open3d's stub makes dtype and device required; at runtime they default to a's dtype and the CPU
    return o3d.core.Tensor(a)  # type: ignore[call-overload]


@dataclass
class DepthNoise:
    """Depth noise of a structured-light / stereo sensor (RealSense-like).

    - Gaussian noise along the optical axis with sigma = ``sigma_base + sigma_quadratic * z**2``
      (m), since stereo depth error grows with the square of the distance.
    - Pixels at depth edges (a 4-neighbour differs by more than ``edge_threshold`` m) go
      missing with probability ``edge_dropout``, after growing the edge by ``edge_width`` px:
      stereo matching fails at occlusion boundaries.
    - Any pixel goes missing with probability ``random_dropout``.
    """

    enabled: bool = True
    sigma_base: float = 0.0005
    sigma_quadratic: float = 0.001
    edge_threshold: float = 0.01
    edge_width: int = 1
    edge_dropout: float = 0.9
    random_dropout: float = 0.002

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy copy of ``depth`` (0 = missing)."""
        if not self.enabled:
            return depth.copy()
        d = depth.astype(np.float64)
        valid = d > 0
        big = np.where(valid, d, 1e3)  # missing counts as far away: the object silhouette is an edge too
        edge = np.zeros_like(valid)
        dy = np.abs(np.diff(big, axis=0)) > self.edge_threshold
        dx = np.abs(np.diff(big, axis=1)) > self.edge_threshold
        edge[1:] |= dy
        edge[:-1] |= dy
        edge[:, 1:] |= dx
        edge[:, :-1] |= dx
        for _ in range(max(0, self.edge_width - 1)):
            grown = edge.copy()
            grown[1:] |= edge[:-1]
            grown[:-1] |= edge[1:]
            grown[:, 1:] |= edge[:, :-1]
            grown[:, :-1] |= edge[:, 1:]
            edge = grown
        sigma = self.sigma_base + self.sigma_quadratic * d * d
        noisy = d + rng.standard_normal(d.shape) * sigma
        drop = (edge & (rng.random(d.shape) < self.edge_dropout)) | (rng.random(d.shape) < self.random_dropout)
        noisy[~valid | drop] = 0.0
        return noisy.astype(np.float32)


def look_at(eye: npt.ArrayLike, target: npt.ArrayLike, up: npt.ArrayLike = (0.0, 0.0, 1.0)) -> np.ndarray:
    """T_base_camera of a camera at ``eye`` whose optical axis points at ``target`` (OpenCV axes)."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to the up vector; choose another up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def shape_mesh(shape: Shape, sections: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh (vertices, faces) of one convex part in its body frame."""
    import trimesh

    if shape.kind == "box":
        m = trimesh.creation.box(extents=2.0 * np.asarray(shape.size))
    elif shape.kind == "cylinder":
        m = trimesh.creation.cylinder(radius=shape.size[0], height=2.0 * shape.size[1], sections=sections)
    elif shape.kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=3, radius=shape.size[0])
    else:
        m = trimesh.Trimesh(shape.vertices, shape.faces, process=False)
    T = shape.pose.matrix()
    return np.asarray(m.vertices) @ T[:3, :3].T + T[:3, 3], np.asarray(m.faces)


@dataclass
class SimulatedCamera:
    """A pinhole camera at ``T_base_camera`` rendering Scenes; ``seed`` makes the noise reproducible."""

    intrinsics: Intrinsics = field(default_factory=lambda: Intrinsics.from_fov(640, 480, 69.0))
    T_base_camera: np.ndarray = field(default_factory=lambda: look_at((1.3, 0.0, 0.9), (0.6, 0.0, 0.0)))
    noise: DepthNoise = field(default_factory=DepthNoise)
    seed: int = 0
    max_range: float = 6.0  # m; hits farther away are missing
    depth_scale: float | None = (
        10000.0  # counts per meter of the uint16 depth a sensor delivers (None: float depth); equals the recording default, so a recorded frame is the live frame
    )

    def __post_init__(self) -> None:
        self.T_base_camera = check_transform(self.T_base_camera)
        self._rng = np.random.default_rng(self.seed)
        K = self.intrinsics
        u, v = np.meshgrid(np.arange(K.width), np.arange(K.height))
        d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, dtype=float)], axis=-1)
        self._dirs_cam = d / np.linalg.norm(d, axis=-1, keepdims=True)  # unit rays, camera frame

    def render(self, scene: Scene, timestamp: float = 0.0, arm_q: np.ndarray | None = None) -> Frame:
        """One frame of ``scene``: noisy depth, shaded color, instance ids (object index, -1 elsewhere).

        ``arm_q``: the arm's joints; its collision links are rendered too (at ``scene.robot_base``),
        as a camera watching execution sees the arm. None: no arm."""
        import open3d as o3d

        rc = o3d.t.geometry.RaycastingScene()
        geom_instance: dict[int, int] = {}
        geom_rgba: dict[int, tuple[float, ...]] = {}
        bodies = [(st.pose, st.shapes, -1, st.rgba) for st in scene.statics]
        bodies += [(o.pose, o.shapes, i, o.rgba) for i, o in enumerate(scene.objects)]
        for pose, shapes, inst, rgba in bodies:
            Tb = pose.matrix()
            for s in shapes:
                v, f = shape_mesh(s)
                v = v @ Tb[:3, :3].T + Tb[:3, 3]
                gid = rc.add_triangles(_tensor(v.astype(np.float32)), _tensor(f.astype(np.uint32)))
                geom_instance[gid] = inst
                geom_rgba[gid] = rgba
        if arm_q is not None:
            from perception.arm import ARM_RGBA, ArmModel

            for v, f in ArmModel.of_scene(scene).meshes(arm_q):
                gid = rc.add_triangles(_tensor(v.astype(np.float32)), _tensor(f.astype(np.uint32)))
                geom_instance[gid], geom_rgba[gid] = -1, ARM_RGBA
        T = self.T_base_camera
        dirs = self._dirs_cam @ T[:3, :3].T
        origin = np.broadcast_to(T[:3, 3], dirs.shape)
        rays = np.concatenate([origin, dirs], axis=-1).astype(np.float32)
        hit = rc.cast_rays(_tensor(rays))
        t = hit["t_hit"].numpy().astype(np.float64)
        gids = hit["geometry_ids"].numpy().astype(np.int64)
        normals = hit["primitive_normals"].numpy().astype(np.float64)
        ok = np.isfinite(t) & (t < self.max_range)
        depth = np.where(ok, t * self._dirs_cam[..., 2], 0.0).astype(np.float32)

        h, w = depth.shape
        n_geom = max(geom_instance) + 1 if geom_instance else 0
        inst_lut = np.full(n_geom + 1, -1, dtype=np.int32)
        rgb_lut = np.tile(np.array(BACKGROUND_RGB, dtype=float), (n_geom + 1, 1))
        for g, i in geom_instance.items():
            inst_lut[g] = i
            rgb_lut[g] = 255.0 * np.asarray(geom_rgba[g][:3])
        g_idx = np.where(ok, gids, n_geom)
        instance_ids = inst_lut[g_idx]
        lambert = np.abs(np.sum(normals * dirs, axis=-1))
        shade = np.where(ok, 0.35 + 0.65 * lambert, 1.0)
        color = np.clip(rgb_lut[g_idx] * shade[..., None], 0, 255).astype(np.uint8)

        depth = self.noise.apply(depth, self._rng)
        if self.depth_scale is not None:
            depth = depth_from_uint16(depth_to_uint16(depth, self.depth_scale), self.depth_scale)
        instance_ids = np.where(depth > 0, instance_ids, -1).astype(np.int32)
        labels = {i: o.label for i, o in enumerate(scene.objects)}
        return Frame(color, depth, self.intrinsics, float(timestamp), T.copy(), instance_ids, labels)


class SimulatedSource:
    """A FrameSource of ``n_frames`` renders of ``scene`` at ``fps`` (fresh depth noise per frame)."""

    def __init__(self, camera: SimulatedCamera, scene: Scene, n_frames: int = 1, fps: float = 30.0) -> None:
        self.camera, self.scene, self.n_frames, self.fps = camera, scene, int(n_frames), float(fps)
        self._i = 0

    def read(self) -> Frame | None:
        if self._i >= self.n_frames:
            return None
        f = self.camera.render(self.scene, timestamp=self._i / self.fps)
        self._i += 1
        return f

    def close(self) -> None:
        pass
