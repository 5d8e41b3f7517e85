"""Synthetic ChArUco views: the board image rendered into a virtual pinhole camera at a known pose.

For a planar board the map from board plane to image is a homography, so cv2.warpPerspective
renders it exactly (up to resampling). Used by tests, the accuracy benchmark and fake cameras.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from calibration.board import CharucoBoardSpec
from calibration.intrinsics import Intrinsics
from calibration.transforms import invert, make_transform


@dataclass(frozen=True)
class RenderOptions:
    """Image degradations of a synthetic view.

    Fields:
        pixels_per_square: resolution of the board texture before warping.
        margin_squares: white paper margin around the printed board, in squares.
        noise_sigma: std. dev. of additive Gaussian pixel noise (grey levels).
        blur_sigma: Gaussian blur of the rendered image (pixels); 0 disables.
        occlusion: fraction of the board's image area covered by a random dark quadrilateral.
        background: grey level of the (textured) background.
    """

    pixels_per_square: int = 80
    margin_squares: float = 0.5
    noise_sigma: float = 2.0
    blur_sigma: float = 0.7
    occlusion: float = 0.0
    background: int = 90


class BoardRenderer:
    """Renders a board spec at given camera poses; the board texture is built once."""

    def __init__(self, spec: CharucoBoardSpec, intrinsics: Intrinsics, options: RenderOptions | None = None) -> None:
        self.spec = spec
        self.intrinsics = intrinsics
        self.options = options or RenderOptions()
        o = self.options
        ppsq = int(o.pixels_per_square)
        board_img = spec.make().generateImage((spec.squares_x * ppsq, spec.squares_y * ppsq), marginSize=0)
        pad = int(round(o.margin_squares * ppsq))
        self._texture = cv2.copyMakeBorder(board_img, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)
        # Texture pixel (u, v) has its centre at board point ((u - pad + 0.5) s, (v - pad + 0.5) s).
        s = spec.square_length / ppsq
        self._texture_to_board = np.array([[s, 0.0, (0.5 - pad) * s], [0.0, s, (0.5 - pad) * s], [0.0, 0.0, 1.0]])

    def render(self, T_camera_board: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """RGB HxWx3 uint8 image of the board at pose T_camera_board (metres)."""
        o, K = self.options, self.intrinsics.camera_matrix
        w, h = self.intrinsics.size
        # Board plane (x, y, 1) -> image: K [r1 r2 t].
        H_plane = K @ np.column_stack([T_camera_board[:3, 0], T_camera_board[:3, 1], T_camera_board[:3, 3]])
        H = H_plane @ self._texture_to_board
        # Anti-alias the texture for the minification the warp will apply.
        scale = np.sqrt(abs(np.linalg.det(H[:2, :2] / H[2, 2]))) if H[2, 2] != 0 else 1.0
        tex = self._texture
        if scale < 0.9:
            tex = cv2.GaussianBlur(tex, (0, 0), sigmaX=0.5 / max(scale, 1e-3))
        board = cv2.warpPerspective(tex, H, (w, h), flags=cv2.INTER_LINEAR, borderValue=0)
        mask = cv2.warpPerspective(np.full(tex.shape, 255, np.uint8), H, (w, h), flags=cv2.INTER_LINEAR, borderValue=0)
        background = self.background(rng)
        alpha = mask.astype(np.float32) / 255.0
        img = alpha * board.astype(np.float32) + (1.0 - alpha) * background
        if o.occlusion > 0:
            img = self._occlude(img, mask, o.occlusion, rng)
        if o.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (0, 0), sigmaX=o.blur_sigma)
        if o.noise_sigma > 0:
            img = img + rng.normal(0.0, o.noise_sigma, img.shape)
        gray = np.clip(img, 0, 255).astype(np.uint8)
        return np.repeat(gray[:, :, None], 3, axis=2)

    def background(self, rng: np.random.Generator) -> np.ndarray:
        """Low-frequency clutter so the board is not on a flat field."""
        w, h = self.intrinsics.size
        coarse = rng.normal(self.options.background, 30.0, (max(h // 40, 2), max(w // 40, 2))).astype(np.float32)
        return cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)

    @staticmethod
    def _occlude(img: np.ndarray, mask: np.ndarray, fraction: float, rng: np.random.Generator) -> np.ndarray:
        ys, xs = np.nonzero(mask > 128)
        if len(xs) == 0:
            return img
        x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
        side = np.sqrt(fraction) * np.array([x1 - x0, y1 - y0])
        c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        quad = c + (rng.uniform(0.35, 0.65, (4, 2)) * side) * np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]])
        out = img.copy()
        cv2.fillConvexPoly(out, quad.astype(np.int32), float(rng.uniform(20, 60)))
        return out


def noise_image(intrinsics: Intrinsics, rng: np.random.Generator) -> np.ndarray:
    """A view with no board in it (a garbage capture)."""
    w, h = intrinsics.size
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


def look_at_board_poses(
    spec: CharucoBoardSpec,
    n: int,
    rng: np.random.Generator,
    *,
    distance: tuple[float, float] = (0.55, 0.85),
    max_tilt_deg: float = 35.0,
    max_roll_deg: float = 40.0,
    max_offset: float = 0.06,
) -> list[np.ndarray]:
    """n random T_camera_board poses with the board centre near the optical axis, facing the camera."""
    poses = []
    c = spec.center
    for _ in range(n):
        tilt_axis = rng.normal(size=2)
        tilt_axis = np.array([*tilt_axis / np.linalg.norm(tilt_axis), 0.0])
        tilt = np.radians(rng.uniform(8.0, max_tilt_deg))
        roll = np.radians(rng.uniform(-max_roll_deg, max_roll_deg))
        R_tilt, _ = cv2.Rodrigues(tilt_axis * tilt)
        R_roll, _ = cv2.Rodrigues(np.array([0.0, 0.0, roll]))
        R = R_tilt @ R_roll  # board z roughly along the camera z (board seen from the front)
        centre_cam = np.array([*rng.uniform(-max_offset, max_offset, 2), rng.uniform(*distance)])
        poses.append(make_transform(R, centre_cam - R @ c))
    return poses


@dataclass
class SyntheticRig:
    """A robot + camera + board with known truth, for tests and the accuracy benchmark.

    T_camera / T_board are the truth in the hand-eye model's terms (see calibration.handeye):
    eye-to-hand: T_base_camera / T_flange_board; eye-in-hand: T_flange_camera / T_base_board.
    """

    setup: str
    spec: CharucoBoardSpec
    intrinsics: Intrinsics
    T_camera: np.ndarray
    T_board: np.ndarray

    @classmethod
    def default(
        cls, setup: str, spec: CharucoBoardSpec | None = None, intrinsics: Intrinsics | None = None
    ) -> SyntheticRig:
        spec = spec or CharucoBoardSpec()
        intrinsics = intrinsics or Intrinsics(1280, 720, 920.0, 918.0, 641.3, 358.2)
        rot = lambda v: cv2.Rodrigues(np.asarray(v, dtype=float))[0]  # noqa: E731
        if setup == "eye-to-hand":
            # Camera 1.3 m in front of the base looking back and down; board 6 cm off the flange.
            R_cam = rot([0.0, 0.0, np.pi / 2]) @ rot([-np.pi / 2 - 0.5, 0.0, 0.0])
            T_camera = make_transform(R_cam, [1.3, 0.1, 0.7])
            T_board = make_transform(rot([0.05, -0.1, 0.3]), [-0.14, -0.10, 0.06])
        elif setup == "eye-in-hand":
            # Wrist camera offset from the flange axis; board lying on the table.
            T_camera = make_transform(rot([0.02, -0.03, -np.pi / 4]), [0.055, -0.02, 0.04])
            T_board = make_transform(rot([0.0, 0.0, 0.4]), [0.45, -0.1, 0.01])
        else:
            raise ValueError(f"unknown setup {setup!r}")
        return cls(setup, spec, intrinsics, T_camera, T_board)

    def flange_pose(self, T_camera_board: np.ndarray) -> np.ndarray:
        """The flange pose at which the camera sees the board at T_camera_board (C = X^-1 M Y)."""
        M = self.T_camera @ T_camera_board @ invert(self.T_board)
        return M if self.setup == "eye-to-hand" else invert(M)

    def camera_board(self, T_base_flange: np.ndarray) -> np.ndarray:
        """The board pose the camera sees with the flange at T_base_flange."""
        M = T_base_flange if self.setup == "eye-to-hand" else invert(T_base_flange)
        return invert(self.T_camera) @ M @ self.T_board


def synthetic_views(
    rig: SyntheticRig,
    n_views: int,
    rng: np.random.Generator,
    *,
    n_garbage: int = 0,
    render: RenderOptions | None = None,
    occluded_fraction: float = 0.3,
    flange_noise: tuple[float, float] = (0.0, 0.0),
) -> list:
    """n_views rendered board views of the rig (a fraction of them partially occluded) plus
    n_garbage noise images named ``garbage_<k>``, interleaved. Returns CapturedView objects.

    flange_noise: (metres, radians) std. dev. of the error added to each recorded flange pose,
    standing in for forward-kinematics error (the image is rendered at the true pose).
    """
    from calibration.views import CapturedView

    base = render or RenderOptions()
    occluding = BoardRenderer(
        rig.spec, rig.intrinsics, RenderOptions(**{**base.__dict__, "occlusion": base.occlusion or 0.06})
    )
    clean = BoardRenderer(rig.spec, rig.intrinsics, RenderOptions(**{**base.__dict__, "occlusion": 0.0}))
    views = []
    for i, C in enumerate(look_at_board_poses(rig.spec, n_views, rng)):
        renderer = occluding if rng.uniform() < occluded_fraction else clean
        F = rig.flange_pose(C)
        if flange_noise[0] > 0 or flange_noise[1] > 0:
            dR, _ = cv2.Rodrigues(rng.normal(0.0, flange_noise[1], 3))
            F = F @ make_transform(dR, rng.normal(0.0, flange_noise[0], 3))
        views.append(CapturedView(f"view_{i:03d}", renderer.render(C, rng), F))
    for k in range(n_garbage):
        T = views[int(rng.integers(len(views)))].T_base_flange if views else np.eye(4)
        pos = int(rng.integers(len(views) + 1))
        views.insert(pos, CapturedView(f"garbage_{k}", noise_image(rig.intrinsics, rng), T.copy()))
    return views
