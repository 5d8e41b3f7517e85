import numpy as np

from casco_robot.scenarios import tabletop
from casco_robot.scene import Goal, Pose, Scene, Shape, StaticObstacle
from perception.frames import Intrinsics
from perception.pointcloud import backproject, voxel_downsample
from perception.simcamera import DepthNoise, SimulatedCamera, look_at


def _plane_scene(z_top: float = 0.0) -> Scene:
    table = StaticObstacle("table", [Shape.box((1.0, 1.0, 0.01))], Pose.of((0.0, 0.0, z_top - 0.01)))
    return Scene("plane", [table], [], (0.0,) * 7, Goal.joints((0.0,) * 7))


def test_look_at_points_the_optical_axis_at_the_target_with_opencv_axes():
    T = look_at((1.3, 0.0, 0.9), (0.6, 0.0, 0.0))
    z = T[:3, 2]
    assert np.allclose(z, np.array([-0.7, 0.0, -0.9]) / np.hypot(0.7, 0.9))
    assert T[2, 1] < 0  # image "down" (y) points down in the world
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))


def test_noise_free_depth_of_a_plane_backprojects_onto_the_plane():
    cam = SimulatedCamera(
        Intrinsics.from_fov(160, 120, 60.0),
        look_at((0.0, 0.0, 1.0), (0.0, 0.01, 0.0)),
        DepthNoise(enabled=False),
        depth_scale=None,
    )  # exact float depth
    f = cam.render(_plane_scene(0.0))
    assert f.valid_depth().all()
    pts = backproject(f).points
    assert np.abs(pts[:, 2]).max() < 1e-5
    # depth is the z coordinate in the camera frame, not the ray length
    assert abs(f.depth[60, 80] - 1.0) < 1e-3 and f.depth[0, 0] > 1.0


def test_instance_ids_and_labels_are_ground_truth_of_the_rendered_objects():
    scene = tabletop(2, 6, gap=0.03)
    cam = SimulatedCamera(noise=DepthNoise(enabled=False))
    f = cam.render(scene)
    assert f.instance_labels == {i: o.label for i, o in enumerate(scene.objects)}
    ids = set(np.unique(f.instance_ids).tolist())
    assert ids == {-1, 0, 1, 2, 3, 4, 5}
    # an object pixel back-projects into that object's bounding sphere
    pts = backproject(f)
    inst = f.instance_ids.ravel()[pts.pixel]
    for i, o in enumerate(scene.objects):
        p = pts.points[inst == i]
        r = np.linalg.norm(o.local_vertices(), axis=1).max()
        assert np.linalg.norm(p - o.pose.p, axis=1).max() <= r + 1e-3
        # shading uses the object's color
        c = f.color.reshape(-1, 3)[pts.pixel[inst == i]].astype(float).mean(axis=0)
        assert np.argmax(c) == np.argmax(o.rgba[:3]) or np.ptp(o.rgba[:3]) < 0.15


def test_depth_noise_grows_with_distance_and_edges_go_missing():
    rng = np.random.default_rng(0)
    noise = DepthNoise()
    near, far = np.full((100, 100), 0.5, np.float32), np.full((100, 100), 2.0, np.float32)
    on, of = noise.apply(near, rng), noise.apply(far, rng)
    assert 0 < (on == 0).mean() < 0.01  # random dropout only: no edges in a flat image
    sn, sf = (on - near)[on > 0].std(), (of - far)[of > 0].std()
    assert abs(sn - (noise.sigma_base + noise.sigma_quadratic * 0.25)) < 2e-4
    assert sf > 3 * sn
    step = np.full((60, 60), 1.0, np.float32)
    step[:, 30:] = 1.5
    out = noise.apply(step, rng)
    assert (out[:, 29:31] == 0).mean() > 0.8  # the depth edge
    assert (out[:, :25] == 0).mean() < 0.01  # away from edges only random dropout


def test_voxel_downsample_keeps_the_map_back_to_points():
    pts = np.random.default_rng(1).uniform(0, 0.1, (5000, 3))
    centers, inv = voxel_downsample(pts, 0.02)
    assert len(centers) <= 125 and inv.shape == (5000,)
    assert np.abs(centers[inv] - pts).max() < 0.02 * np.sqrt(3)


def test_default_camera_delivers_sensor_quantized_depth():
    cam = SimulatedCamera(
        Intrinsics.from_fov(160, 120, 60.0), look_at((0.0, 0.0, 1.0), (0.0, 0.01, 0.0)), DepthNoise(enabled=False)
    )
    d = cam.render(_plane_scene(0.0)).depth
    counts = d.astype(np.float64) * cam.depth_scale
    assert np.abs(counts - np.round(counts)).max() < 1e-3  # whole counts of 0.1 mm, like a uint16 sensor
