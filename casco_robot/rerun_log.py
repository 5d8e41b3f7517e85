"""Rerun logging: the one module that owns entity paths and timelines. Every stage logs through it.

Timelines, one per stage; each ``at_*`` clears the others first, so a stage's data carries its own
timeline only (Rerun would otherwise stamp execution events with the last frame and search values):
- ``frame``  (sequence): perception, one step per camera frame;
- ``search`` (sequence): planning, one step per search iteration (each simulated transition);
- ``time``   (duration, s): execution, the robot's clock.
The start state (the perceived arrangement, the robot's first pose) is on all three, at the last
frame, search 0 and time 0, so each timeline shows the scene from its start.

The recording under the log (its target, the temporary file of a saved one, the viewer, a failing
writer) is :mod:`casco_robot.rerun_recording`'s; this module says what is logged where.

Every recording carries :func:`default_blueprint`: the 3-D scene, the camera image, the search's
bounds and the execution events, instead of the viewer's automatic layout.

Entity paths (all 3-D data in the robot base / world frame, z up):

    camera                      Pinhole + pose of the camera      (frame)
    camera/color, camera/depth  images                            (frame)
    camera/segments             instance segmentation image       (frame)
    perception/points           cropped point cloud               (frame)
    perception/segments/<k>     points of segment k               (frame)
    world/statics/<name>        static obstacles (static)
    world/objects/<name>        object meshes, risk-colored, labelled; poses on search/time
    world/robot/<geom>          robot link meshes; poses on time
    planning/roadmap            roadmap edges as TCP polylines (static)
    planning/routes             candidate (diversified) routes (static)
    planning/path               the chosen path's TCP polyline    (search)
    search/{states,rollouts,lower_bound,upper_bound}   scalars    (search)
    execution/predicted         predicted object positions after each edge (time)
    execution/observed          observed object positions after each edge  (time)
    execution/events            replanning and other events as text        (time)
    execution/replans           each replan: cause, vertex, paid, blocked / left-out objects (time)
    execution/recoveries        each recovered fault: the blocked edge, where the hand stopped
                                and where it backed off to (text + 2-point line)            (time)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, SupportsFloat, cast

import numpy as np

from casco_robot.rerun_recording import (
    LAYOUT_ROOM,
    SINK_CHECK_S,
    VIEWER_CONNECT_S,
    VIEWER_FLUSH_S,
    VIEWER_SCHEMES,
    RerunRecording,
    RerunTarget,
    RerunWarning,
    viewer_url,
)

if TYPE_CHECKING:
    import trimesh

    from casco_robot.robot import Robot
    from casco_robot.scene import Arrangement, Scene, Shape

# The recording under the log (its target, file and viewer) lives in casco_robot.rerun_recording;
# importable from here too.
__all__ = [
    "LAYOUT_ROOM",
    "RISK_COLORS",
    "RISK_NAMES",
    "SINK_CHECK_S",
    "TIMELINES",
    "VIEWER_CONNECT_S",
    "VIEWER_FLUSH_S",
    "VIEWER_SCHEMES",
    "FrameLike",
    "IntrinsicsLike",
    "ObservationLike",
    "RecoveryLike",
    "ReplanLike",
    "RerunLog",
    "RerunRecording",
    "RerunTarget",
    "RerunWarning",
    "TrackedLike",
    "default_blueprint",
    "read_rrd_entities",
    "viewer_url",
]

TIMELINES = ("frame", "search", "time")

# Risk level -> RGB (negligible green .. critical red); unassessed objects are grey.
RISK_COLORS = {
    0: (46, 204, 113),
    1: (163, 217, 66),
    2: (241, 196, 15),
    3: (230, 126, 34),
    4: (231, 76, 60),
    None: (150, 150, 150),
}
RISK_NAMES = {0: "negligible", 1: "low", 2: "medium", 3: "high", 4: "critical", None: "unassessed"}


# What the log reads of the objects other stages hand it (this floor imports none of them):
# perception's Intrinsics, Frame and tracking Observation, execution's ReplanRecord and RecoveryRecord.


class IntrinsicsLike(Protocol):
    """Pinhole intrinsics in pixels (``perception.Intrinsics``)."""

    @property
    def fx(self) -> float: ...
    @property
    def fy(self) -> float: ...
    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...


class FrameLike(Protocol):
    """One RGB-D frame (``perception.Frame``): color H x W x 3 uint8, depth H x W in m, timestamp in s."""

    @property
    def color(self) -> np.ndarray: ...
    @property
    def depth(self) -> np.ndarray: ...
    @property
    def timestamp(self) -> float: ...


class TrackedLike(Protocol):
    """One object's tracking status (``perception.tracking.TrackedObject``)."""

    @property
    def status(self) -> str: ...


class ObservationLike(Protocol):
    """A camera observation (``perception.tracking.Observation``): arrangement, per-object status, wall time."""

    @property
    def arrangement(self) -> Arrangement: ...
    @property
    def objects(self) -> Sequence[TrackedLike]: ...
    @property
    def seconds(self) -> float: ...


class ReplanLike(Protocol):
    """One replan (``execution.executor.ReplanRecord``)."""

    @property
    def vertex(self) -> int: ...
    @property
    def cause(self) -> str: ...
    @property
    def reason(self) -> str: ...
    @property
    def paid(self) -> int: ...
    @property
    def absent(self) -> int: ...
    @property
    def blocked(self) -> Iterable[tuple[int, int]]: ...
    @property
    def new_plan_edges(self) -> int | None: ...


class RecoveryLike(Protocol):
    """One recovered fault (``execution.executor.RecoveryRecord``)."""

    @property
    def edge(self) -> tuple[int, int]: ...
    @property
    def fault(self) -> str: ...
    @property
    def back_off(self) -> float: ...
    @property
    def back_off_duration(self) -> float: ...


def _shape_mesh(shape: Shape) -> trimesh.Trimesh:
    """trimesh of a scene Shape in its body frame."""
    import trimesh

    if shape.kind == "box":
        m = trimesh.creation.box(extents=2 * np.asarray(shape.size))
    elif shape.kind == "cylinder":
        m = trimesh.creation.cylinder(radius=shape.size[0], height=2 * shape.size[1], sections=24)
    elif shape.kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=2, radius=shape.size[0])
    else:
        m = trimesh.Trimesh(shape.vertices, shape.faces, process=False).convex_hull
    m.apply_transform(shape.pose.matrix())
    return m


def _body_mesh(shapes: list[Shape]) -> trimesh.Trimesh:
    import trimesh

    # concatenate is typed as returning any Geometry; meshes concatenate to a mesh
    return cast("trimesh.Trimesh", trimesh.util.concatenate([_shape_mesh(s) for s in shapes]))


def _quat_xyzw(q_wxyz: Iterable[SupportsFloat]) -> list[float]:
    w, x, y, z = (float(v) for v in q_wxyz)
    return [x, y, z, w]


def default_blueprint(rr: Any) -> Any:
    """The layout a recording opens to: the 3-D scene (world, roadmap and path, camera frustum,
    perceived points, predicted / observed / tracked objects) beside the camera image, the search's
    lower and upper bound, and the execution's text logs (events, replans, recoveries)."""
    rrb = rr.blueprint
    scene = rrb.Spatial3DView(name="Scene", origin="/", contents=["+ /**", "- /execution/camera/**"])
    camera = rrb.Spatial2DView(name="Camera", origin="camera", contents=["+ $origin/color", "+ $origin/segments"])
    bounds = rrb.TimeSeriesView(
        name="Search bounds", origin="search", contents=["+ $origin/lower_bound", "+ $origin/upper_bound"]
    )
    events = rrb.TextLogView(
        name="Execution events",
        origin="execution",
        contents=["+ $origin/events", "+ $origin/replans", "+ $origin/recoveries", "+ $origin/camera/observation"],
    )
    return rrb.Blueprint(rrb.Horizontal(scene, rrb.Vertical(camera, bounds, events), column_shares=[3, 2]))


class RerunLog(RerunRecording):
    """A recording stream plus helpers for every casco-robot stage. ``RerunLog(RerunTarget("off"))`` logs nothing."""

    _robot_logged = False
    _object_names: tuple[str, ...] = ()
    _frame = 0  # the last perception frame: the start state is logged there
    _now: tuple[str, float] | None = None  # the timeline last set and its value (None: the start)

    def _layout(self, rr: Any) -> Any:
        return default_blueprint(rr)

    # ------------------------------------------------------------------ timelines

    def at_frame(self, k: int) -> None:
        """Log on the ``frame`` timeline alone (perception frame k)."""
        if self.enabled:
            self._check_sink()
            self._frame, self._now = int(k), ("frame", int(k))
            self._stream.reset_time()
            self._stream.set_time("frame", sequence=int(k))

    def at_search(self, k: int) -> None:
        """Log on the ``search`` timeline alone (search iteration k)."""
        if self.enabled:
            self._check_sink()
            self._now = ("search", int(k))
            self._stream.reset_time()
            self._stream.set_time("search", sequence=int(k))

    def at_time(self, seconds: float) -> None:
        """Log on the ``time`` timeline alone (execution time in s)."""
        if self.enabled:
            self._check_sink()
            self._now = ("time", float(seconds))
            self._stream.reset_time()
            self._stream.set_time("time", duration=float(seconds))

    def at_start(self) -> None:
        """Log the start state on every timeline: the last perception frame, search 0, time 0."""
        if self.enabled:
            self._check_sink()
            self._now = None
            self._stream.reset_time()
            self._stream.set_time("frame", sequence=self._frame)
            self._stream.set_time("search", sequence=0)
            self._stream.set_time("time", duration=0.0)

    def _resume(self, now: tuple[str, float] | None) -> None:
        """Back to the timeline (and value) ``now`` that was set before an :meth:`at_start`."""
        if now is None:
            self.at_start()
        elif now[0] == "frame":
            self.at_frame(int(now[1]))
        elif now[0] == "search":
            self.at_search(int(now[1]))
        else:
            self.at_time(now[1])

    # ------------------------------------------------------------------ perception

    def log_frame(
        self,
        k: int,
        color: np.ndarray,
        depth: np.ndarray,
        intrinsics: IntrinsicsLike,
        T_base_camera: np.ndarray,
        segments: np.ndarray | None = None,
    ) -> None:
        """Camera images at frame ``k``. ``intrinsics`` has fx, fy, cx, cy, width, height."""
        if not self.enabled:
            return
        rr = self.rr
        self.at_frame(k)
        R = T_base_camera[:3, :3]
        self._stream.log("camera", rr.Transform3D(translation=T_base_camera[:3, 3], mat3x3=R))
        self._stream.log(
            "camera",
            rr.Pinhole(
                focal_length=[intrinsics.fx, intrinsics.fy],
                principal_point=[intrinsics.cx, intrinsics.cy],
                resolution=[intrinsics.width, intrinsics.height],
                camera_xyz=rr.ViewCoordinates.RDF,
            ),
        )
        self._stream.log("camera/color", rr.Image(color))
        self._stream.log("camera/depth", rr.DepthImage(np.nan_to_num(depth, nan=0.0), meter=1.0))
        if segments is not None:
            self._stream.log("camera/segments", rr.SegmentationImage(segments.astype(np.uint16)))

    def log_points(self, k: int, points: np.ndarray, colors: np.ndarray | None = None) -> None:
        """Log a point cloud of frame k."""
        if self.enabled:
            self.at_frame(k)
            self._stream.log("perception/points", self.rr.Points3D(points, colors=colors, radii=0.002))

    def log_segments(self, k: int, segments: list[np.ndarray], labels: list[str] | None = None) -> None:
        """Log the segmented object point clouds of frame k, one entity per segment."""
        if not self.enabled:
            return
        self.at_frame(k)
        for i, pts in enumerate(segments):
            lab = [labels[i]] if labels else None
            self._stream.log(
                f"perception/segments/{i}",
                self.rr.Points3D(pts, radii=0.003, class_ids=np.full(len(pts), i + 1), labels=lab, show_labels=False),
            )

    # ------------------------------------------------------------------ scene

    def log_scene(self, scene: Scene) -> None:
        """Statics (static) and object meshes, colored by risk level and labelled with label and level."""
        if not self.enabled:
            return
        rr = self.rr
        for st in scene.statics:
            m = _body_mesh(st.shapes)
            self._stream.log(
                f"world/statics/{st.name}",
                rr.Transform3D(
                    translation=st.pose.position, quaternion=rr.Quaternion(xyzw=_quat_xyzw(st.pose.quaternion))
                ),
                static=True,
            )
            self._stream.log(
                f"world/statics/{st.name}",
                rr.Mesh3D(
                    vertex_positions=m.vertices,
                    triangle_indices=m.faces,
                    vertex_normals=m.vertex_normals,
                    albedo_factor=[int(255 * c) for c in st.rgba[:3]],
                ),
                static=True,
            )
        for o in scene.objects:
            m = _body_mesh(o.shapes)
            color = RISK_COLORS.get(o.risk_level, RISK_COLORS[None])
            self._stream.log(
                f"world/objects/{o.name}",
                rr.Mesh3D(
                    vertex_positions=m.vertices,
                    triangle_indices=m.faces,
                    vertex_normals=m.vertex_normals,
                    albedo_factor=list(color),
                ),
                static=True,
            )
            text = f"{o.label} ({RISK_NAMES.get(o.risk_level, '?')}{', never disturb' if o.never_disturb else ''})"
            self._stream.log(
                f"world/objects/{o.name}/label",
                rr.Points3D([[0, 0, 0.0]], labels=[text], radii=0.001, colors=[color]),
                static=True,
            )
        self._object_names = scene.object_names
        self.at_start()  # the perceived arrangement is where search and execution start from
        self.log_arrangement(scene.arrangement())

    def log_arrangement(self, arrangement: Arrangement) -> None:
        """Object poses at the current time of whichever timeline was set last."""
        if not self.enabled:
            return
        rr = self.rr
        for i, name in enumerate(self._object_names):
            self._stream.log(
                f"world/objects/{name}",
                rr.Transform3D(
                    translation=arrangement.positions[i],
                    quaternion=rr.Quaternion(xyzw=_quat_xyzw(arrangement.quaternions[i])),
                ),
            )

    # ------------------------------------------------------------------ robot

    def _log_robot_meshes(self, robot: Robot) -> None:
        import trimesh

        rr = self.rr
        for go in robot.geom_model.geometryObjects:
            path = getattr(go, "meshPath", "")
            if path and Path(path).is_file():
                m = trimesh.load_mesh(path)  # what trimesh.load(path, force="mesh") does, typed
                m.apply_scale(np.asarray(go.meshScale))
            else:
                g = go.geometry
                m = (
                    trimesh.creation.box(extents=2 * np.asarray(g.halfSide))
                    if hasattr(g, "halfSide")
                    else trimesh.creation.icosphere(radius=0.02)
                )
            self._stream.log(
                f"world/robot/{go.name}",
                rr.Mesh3D(
                    vertex_positions=m.vertices,
                    triangle_indices=m.faces,
                    vertex_normals=m.vertex_normals,
                    albedo_factor=[230, 230, 235],
                ),
                static=True,
            )
        self._robot_logged = True

    def log_robot(self, robot: Robot, q: np.ndarray, base_T: np.ndarray | None = None) -> None:
        """Robot link poses at configuration ``q`` (at the current time of the active timeline)."""
        if not self.enabled:
            return
        import pinocchio as pin

        first = not self._robot_logged
        if first:
            self._log_robot_meshes(robot)
        base_T = np.eye(4) if base_T is None else base_T
        pin.framesForwardKinematics(robot.model, robot.data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(robot.model, robot.data, robot.geom_model, robot.geom_data)
        poses = [
            (f"world/robot/{go.name}", base_T @ robot.geom_data.oMg[i].homogeneous)
            for i, go in enumerate(robot.geom_model.geometryObjects)
        ]
        if first:  # its first pose is its start pose: on every timeline, so frame and search show the arm too
            now = self._now
            self.at_start()
            for path, T in poses:
                self._stream.log(path, self.rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
            self._resume(now)
        for path, T in poses:
            self._stream.log(path, self.rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))

    # ------------------------------------------------------------------ planning

    def log_roadmap(self, tcp_positions: np.ndarray, edges: np.ndarray) -> None:
        """Roadmap edges as straight TCP segments (an approximation of the joint-space edge's TCP path)."""
        if self.enabled and len(edges):
            strips = np.stack([tcp_positions[edges[:, 0]], tcp_positions[edges[:, 1]]], axis=1)
            self._stream.log(
                "planning/roadmap", self.rr.LineStrips3D(strips, radii=0.0007, colors=[[120, 120, 160]]), static=True
            )

    def log_routes(self, tcp_paths: list[np.ndarray]) -> None:
        """Log the roadmap routes as end-effector polylines (static)."""
        if self.enabled and tcp_paths:
            self._stream.log(
                "planning/routes", self.rr.LineStrips3D(tcp_paths, radii=0.002, colors=[[90, 160, 255]]), static=True
            )

    def log_path(self, tcp_path: np.ndarray) -> None:
        """Log the planned path as an end-effector polyline."""
        if self.enabled:
            self._stream.log("planning/path", self.rr.LineStrips3D([tcp_path], radii=0.005, colors=[[255, 60, 200]]))

    def log_search(self, iteration: int, states: int, rollouts: int, lower_bound: float, upper_bound: float) -> None:
        """Log the search's progress at an iteration: states, rollouts, lower and upper bound."""
        if not self.enabled:
            return
        rr = self.rr
        self.at_search(iteration)
        self._stream.log("search/states", rr.Scalars(float(states)))
        self._stream.log("search/rollouts", rr.Scalars(float(rollouts)))
        self._stream.log("search/lower_bound", rr.Scalars(float(lower_bound)))
        if np.isfinite(upper_bound):
            self._stream.log("search/upper_bound", rr.Scalars(float(upper_bound)))

    # ------------------------------------------------------------------ execution

    def log_predicted_vs_observed(self, seconds: float, predicted: Arrangement, observed: Arrangement) -> None:
        """Log the predicted and the observed arrangement at execution time ``seconds``."""
        if not self.enabled:
            return
        self.at_time(seconds)
        self._stream.log(
            "execution/predicted", self.rr.Points3D(predicted.positions, radii=0.006, colors=[[90, 160, 255]])
        )
        self._stream.log(
            "execution/observed", self.rr.Points3D(observed.positions, radii=0.006, colors=[[255, 140, 40]])
        )

    def log_tracking(
        self,
        seconds: float,
        k: int,
        frame: FrameLike,
        observation: ObservationLike,
        predicted: Arrangement | None,
        names: Sequence[str],
    ) -> None:
        """Camera tracking after an edge: the frame it used and every tracked pose beside the predicted one,
        on the ``time`` timeline (``execution/tracked/<name>`` poses, ``execution/tracking`` points)."""
        if not self.enabled:
            return
        rr = self.rr
        self.at_time(seconds)
        x = observation.arrangement
        status = [o.status for o in observation.objects]
        self._stream.log("execution/camera/color", rr.Image(frame.color))
        self._stream.log("execution/camera/depth", rr.DepthImage(np.nan_to_num(frame.depth, nan=0.0), meter=1.0))
        self._stream.log(
            "execution/camera/observation",
            rr.TextLog(
                f"observation {k}: frame t={frame.timestamp:.3f} s, estimated in {observation.seconds * 1e3:.0f} ms"
            ),
        )
        self._stream.log(
            "execution/tracking/tracked",
            rr.Points3D(
                x.positions,
                radii=0.007,
                colors=[[60, 200, 90]],
                labels=[f"{n}: {st}" for n, st in zip(names, status)],
                show_labels=False,
            ),
        )
        if predicted is not None:
            self._stream.log(
                "execution/tracking/predicted",
                rr.Points3D(
                    predicted.positions, radii=0.007, colors=[[90, 160, 255]], labels=list(names), show_labels=False
                ),
            )
        for i, name in enumerate(names):
            self._stream.log(
                f"execution/tracked/{name}",
                rr.Transform3D(translation=x.positions[i], quaternion=rr.Quaternion(xyzw=_quat_xyzw(x.quaternions[i]))),
            )
            self._stream.log(f"execution/tracked/{name}", rr.TransformAxes3D(0.05))

    def log_replan(self, seconds: float, replan: ReplanLike, names: Sequence[str]) -> None:
        """A replan (execution.executor.ReplanRecord) at execution time ``seconds``: why, from where, what
        was paid, blocked or left out of the planner's scene, and whether a plan came back."""
        if not self.enabled:
            return
        from casco_robot.objectsets import names_of

        self.at_time(seconds)
        parts = [f"replan at vertex {replan.vertex} ({replan.cause}): {replan.reason}"]
        parts.append(f"paid {names_of(replan.paid, names)}")
        if replan.absent:
            parts.append(f"left out (vanished) {names_of(replan.absent, names)}")
        if replan.blocked:
            parts.append("blocked " + ", ".join(f"{u}->{v}" for u, v in replan.blocked))
        parts.append("no plan" if replan.new_plan_edges is None else f"new plan of {replan.new_plan_edges} edges")
        level = "ERROR" if replan.new_plan_edges is None else "WARN"
        self._stream.log("execution/replans", self.rr.TextLog("; ".join(parts), level=level))

    def log_recovery(
        self,
        seconds: float,
        recovery: RecoveryLike,
        stopped_at: np.ndarray | None = None,
        backed_off_to: np.ndarray | None = None,
    ) -> None:
        """A recovered fault (execution.executor.RecoveryRecord) at execution time ``seconds``; with the
        hand's positions where the fault stopped it and where it backed off to, a red line between them."""
        if not self.enabled:
            return
        rr = self.rr
        self.at_time(seconds)
        u, v = recovery.edge
        self._stream.log(
            "execution/recoveries",
            rr.TextLog(
                f"fault on edge {u}->{v} ({recovery.fault}); backed off {recovery.back_off:.3f} rad to vertex {u} "
                f"in {recovery.back_off_duration:.2f} s; edge {u}->{v} blocked",
                level="WARN",
            ),
        )
        if stopped_at is not None and backed_off_to is not None:
            self._stream.log(
                "execution/recoveries/back_off",
                rr.LineStrips3D([np.array([stopped_at, backed_off_to])], colors=[[230, 40, 40]], radii=0.004),
            )

    def log_start(self, preview: str, hand_from: np.ndarray | None = None, hand_to: np.ndarray | None = None) -> None:
        """Before the first motion (execution time 0): the plan's preview text and, when the arm moves to
        the plan's start first, a line from the hand's position now to where it will start."""
        if not self.enabled:
            return
        rr = self.rr
        self.at_time(0.0)
        self._stream.log("execution/start", rr.TextLog(preview, level="INFO"))
        if hand_from is not None and hand_to is not None:
            self._stream.log(
                "execution/start/move",
                rr.LineStrips3D([np.array([hand_from, hand_to])], colors=[[40, 120, 230]], radii=0.004),
            )

    def log_event(self, seconds: float, text: str, level: str = "INFO") -> None:
        """Log an execution event (text, level) at execution time ``seconds``."""
        if self.enabled:
            self.at_time(seconds)
            self._stream.log("execution/events", self.rr.TextLog(text, level=level))


def read_rrd_entities(path: str | Path) -> dict[str, set[str]]:
    """Entity paths of a saved .rrd file mapped to the timelines their data is on (tests and tooling)."""
    from rerun.chunk import RrdReader

    out: dict[str, set[str]] = {}
    for chunk in RrdReader(str(path)).store().stream():
        ent = str(chunk.entity_path)
        out.setdefault(ent, set()).update(chunk.timeline_names)
    return out
