"""perception package of casco-robot: RGB-D frames to a MuJoCo-ready Scene.

- ``perception.frames``: Frame, Intrinsics, extrinsics-file hook
- ``perception.sources``: FrameSource protocol, RealSenseSource, BagSource, RecordingSource, Recorder
- ``perception.simcamera``: SimulatedCamera (Open3D raycasting, depth noise, ground-truth masks)
- ``perception.pointcloud``, ``perception.segmentation``: base-frame points, supports, segments
- ``perception.reconstruction``, ``perception.decomposition``: completed bodies, convex parts (CoACD)
- ``perception.scene_builder``: ``build_scene(frames, options) -> SceneBuildResult``

See docs/perception.md for the recording format and the pipeline.
"""
