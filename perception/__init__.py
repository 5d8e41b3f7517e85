"""perception package of casco-robot: RGB-D frames to a MuJoCo-ready Scene.

- ``perception.frames``: Frame, Intrinsics, extrinsics-file hook
- ``perception.sources``: FrameSource protocol, RealSenseSource, BagSource, RecordingSource, Recorder
- ``perception.camera_checks``: a live camera's options, its intrinsics against the calibration, undistortion
- ``perception.settle``: the settle rule on a camera (consecutive depth frames still) before observing
- ``perception.simcamera``: SimulatedCamera (Open3D raycasting, depth noise, ground-truth masks)
- ``perception.pointcloud``, ``perception.segmentation``: base-frame points, supports, segments
- ``perception.segments``: the types segmentation hands on (options, support planes, segments)
- ``perception.occlusion``, ``perception.footprint``: reasoning about hidden space, footprint geometry
- ``perception.reconstruction``, ``perception.decomposition``: completed bodies, convex parts (CoACD)
- ``perception.scene_builder``: ``build_scene(frames, options) -> SceneBuildResult``

The names below are importable from here (``from perception import build_scene, SimulatedCamera``)
and imported from their module on first use, so ``import perception`` does not load Open3D.
Conventions: color H x W x 3 uint8, depth H x W in m (0 = no return), intrinsics in pixels,
``T_base_camera`` the 4 x 4 camera pose in the robot base frame (z up); every point and pose
perception produces is in the robot base frame.

See docs/perception.md for the recording format and the pipeline.
"""

from casco_robot.lazy import lazy_exports

_EXPORTS = {
    "Frame": "perception.frames",
    "Intrinsics": "perception.frames",
    "FrameError": "perception.frames",
    "load_T_base_camera": "perception.frames",
    "load_intrinsics": "perception.frames",
    "load_distortion": "perception.frames",
    "CameraMount": "perception.frames",
    "load_camera_mount": "perception.frames",
    "CameraOptions": "perception.camera_checks",
    "CameraError": "perception.camera_checks",
    "FrameSettle": "perception.settle",
    "FrameSource": "perception.sources",
    "RealSenseSource": "perception.sources",
    "BagSource": "perception.sources",
    "RecordingSource": "perception.sources",
    "Recorder": "perception.sources",
    "CameraNotFoundError": "perception.sources",
    "RecordingFormatError": "perception.sources",
    "iter_frames": "perception.sources",
    "SimulatedCamera": "perception.simcamera",
    "SimulatedSource": "perception.simcamera",
    "DepthNoise": "perception.simcamera",
    "look_at": "perception.simcamera",
    "SegmentationOptions": "perception.segments",
    "ReconstructionOptions": "perception.reconstruction",
    "DecompositionOptions": "perception.decomposition",
    "SceneBuildOptions": "perception.scene_builder",
    "SceneBuildResult": "perception.scene_builder",
    "build_scene": "perception.scene_builder",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
