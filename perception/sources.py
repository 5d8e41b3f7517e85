"""Frame sources behind one interface, and the recording directory format.

Sources: a RealSense camera (Open3D ``t.io.RealSenseSensor``), a RealSense bag file
(``t.io.RSBagReader``), a recorded directory (``RecordingSource``) and the simulated camera
(``perception.simcamera.SimulatedSource``). ``Recorder`` writes the directory format from any.

Recording directory format ``casco-recording`` version 1::

    my_recording/
      recording.json
      color/000000.png       8-bit RGB color (PNG)
      depth/000000.png       16-bit single-channel depth counts; meters = counts / depth_scale;
                             0 = no measurement
      instances/000000.png   optional 16-bit ground-truth instance id + 1 (0 = none; simulated frames)

``recording.json``::

    {"format": "casco-recording", "version": 1,
     "depth_scale": 10000.0,                  counts per meter (0.1 mm steps, up to 6.55 m)
     "intrinsics": {"fx", "fy", "cx", "cy", "width", "height"},   pixels, shared by all frames
     "frames": [{"timestamp": 0.0,            seconds
                 "color": "color/000000.png", "depth": "depth/000000.png",
                 "T_base_camera": [[4 x 4]],  camera pose in the robot base frame (m)
                 "instances": "instances/000000.png" or null,
                 "labels": {"0": "mug", ...} or null,
                 "joints": [q1, ..., q7] or null}]}   the arm's joints (rad) when the frame was taken;
                                                       optional (older recordings have none)

A wrist (eye-in-hand) camera's ``T_base_camera`` is the one computed from the joints at capture, so
a replay needs no robot; the joints also place the arm whose points perception masks.

Every field is validated when the recording is opened and every image when its frame is
read; a problem raises RecordingFormatError naming the file and the field.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from casco_robot.errors import CascoError
from casco_robot.jsondoc import read_json_document, write_json_atomic
from perception.camera_checks import CameraError, CameraOptions, Undistortion, check_intrinsics, distortion_shift
from perception.frames import (
    WRIST_NEEDS_JOINTS,
    CameraMount,
    Frame,
    FrameError,
    Intrinsics,
    check_joints,
    check_transform,
    depth_from_uint16,
    depth_to_uint16,
    load_camera_mount,
    load_distortion,
    load_intrinsics,
    load_T_base_camera,
)

RECORDING_FORMAT = "casco-recording"
RECORDING_VERSION = 1
DEFAULT_DEPTH_SCALE = 10000.0  # counts per meter

if TYPE_CHECKING:
    import open3d as o3d

# one validated frame entry of a manifest: color and depth paths, timestamp, pose, instance image path, labels,
# joints
_Entry = tuple[str, str, float, np.ndarray, str | None, dict[int, str] | None, np.ndarray | None]


class CameraNotFoundError(CameraError):
    """No RealSense camera could be opened (not connected, busy, or unsupported configuration)."""


class RecordingFormatError(CascoError):
    """A recording directory or bag file is missing, malformed or corrupted. Names the file and field."""

    def __init__(self, file: str | os.PathLike, field: str, problem: str) -> None:
        self.file, self.field, self.problem = str(file), field, problem
        super().__init__(f"{self.file}: field '{field}': {problem}")


@runtime_checkable
class FrameSource(Protocol):
    """Anything that yields frames: ``read()`` returns the next Frame, or None at the end of the stream."""

    def read(self) -> Frame | None: ...

    def close(self) -> None: ...


def iter_frames(source: FrameSource, max_frames: int | None = None) -> Iterator[Frame]:
    """Frames of ``source`` until it ends or ``max_frames`` were read."""
    n = 0
    while max_frames is None or n < max_frames:
        f = source.read()
        if f is None:
            return
        n += 1
        yield f


def resolve_T_base_camera(
    T_base_camera: npt.ArrayLike | None = None, extrinsics_path: str | os.PathLike | None = None
) -> np.ndarray:
    """The camera pose: from the calibration extrinsics file if given, else the matrix, else identity (camera frame)."""
    if extrinsics_path is not None:
        return load_T_base_camera(extrinsics_path)
    if T_base_camera is None:
        return np.eye(4)
    return check_transform(T_base_camera)


def _intrinsics_from_o3d(intr: o3d.camera.PinholeCameraIntrinsic, width: int, height: int) -> Intrinsics:
    K = np.asarray(intr.intrinsic_matrix)
    return Intrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))


def _frame_from_rgbd(
    im: o3d.t.geometry.RGBDImage, intrinsics: Intrinsics, depth_scale: float, timestamp: float, T: np.ndarray
) -> Frame:
    color = np.asarray(im.color.as_tensor().numpy())
    if color.ndim == 3 and color.shape[2] == 4:
        color = color[..., :3]
    depth = np.asarray(im.depth.as_tensor().numpy()).reshape(intrinsics.height, intrinsics.width)
    return Frame(color.astype(np.uint8), depth_from_uint16(depth, depth_scale), intrinsics, timestamp, T)


def require_realsense(io: Any = None) -> list[Any]:
    """The connected RealSense devices; CameraNotFoundError naming the problem when there are none.
    ``io``: the module with Open3D's ``RealSenseSensor`` (default ``open3d.t.io``; tests pass a fake)."""
    if io is None:
        import open3d as o3d

        io = o3d.t.io
    devices = list(io.RealSenseSensor.enumerate_devices())
    if not devices:
        raise CameraNotFoundError(
            "no RealSense camera found (Open3D RealSenseSensor.enumerate_devices() lists none): check that it is "
            "plugged into a USB 3 port, that udev rules give you access, and that no other process holds it"
        )
    return devices


# Open3D's capture_frame(wait=True) waits with librealsense's try_wait_for_frames, whose default is 5 s,
# and returns an empty image when no frame came.
CAPTURE_TIMEOUT_S = 5.0
# color formats Open3D can deliver as 8-bit images, and whether their channels are blue first
_COLOR_FORMATS = {"RGB8": False, "RGBA8": False, "BGR8": True, "BGRA8": True}


class RealSenseSource:
    """Live frames from a RealSense camera, depth aligned to color.

    ``config``: RealSense options as Open3D's ``RealSenseSensorConfig`` map, e.g.
    ``{"serial": "...", "color_resolution": "640,480", "depth_resolution": "640,480", "fps": "30"}``;
    without a ``color_resolution`` the camera streams at the calibration file's resolution.
    Raises CameraNotFoundError naming the problem when no camera can be opened.

    Before the first frame is delivered (``options``, perception.camera_checks): the stream's
    intrinsics are checked against the calibration file's (``extrinsics_path``, or ``calibrated``),
    its lens distortion (``distortion``, else the calibration file's coefficients) is undistorted or
    refused, and ``warmup_frames`` frames are dropped. A capture that fails, or brings no frame within
    librealsense's 5 s wait, raises CameraError naming the camera (``name``). ``io``: the module with
    Open3D's ``RealSenseSensor`` and ``RealSenseSensorConfig`` (default ``open3d.t.io``; tests pass a fake).

    ``joints``: reads the arm's joints (the robot backend's ``read_joints``); called at each capture,
    the frame carries them (perception masks the arm there). An eye-in-hand calibration (a wrist
    camera) needs it: each frame's T_base_camera is FK(joints) @ T_flange_camera; without it the
    source refuses to open (CameraError).
    """

    def __init__(
        self,
        T_base_camera: npt.ArrayLike | None = None,
        extrinsics_path: str | os.PathLike | None = None,
        config: dict[str, str] | None = None,
        device_index: int = 0,
        options: CameraOptions | None = None,
        calibrated: Intrinsics | None = None,
        distortion: Sequence[float] | None = None,
        io: Any = None,
        joints: Callable[[], npt.ArrayLike] | None = None,
    ) -> None:
        if io is None:
            import open3d as o3d

            io = o3d.t.io
        self.joints = joints
        self.options = options or CameraOptions()
        devices = require_realsense(io)
        if not (config and "serial" in config) and not 0 <= device_index < len(devices):
            raise CameraNotFoundError(
                f"RealSense device index {device_index} out of range: {len(devices)} camera(s) connected"
            )
        # after the device check: a missing camera is the first thing to report
        if extrinsics_path is not None:
            self.mount = load_camera_mount(extrinsics_path)
        else:
            self.mount = CameraMount(resolve_T_base_camera(T_base_camera))
        if self.mount.on_flange and joints is None:
            raise CameraError(f"{extrinsics_path}: {WRIST_NEEDS_JOINTS}; pass the robot's read_joints")
        self.T_base_camera = self.mount.T if not self.mount.on_flange else None
        if extrinsics_path is not None:
            calibrated = calibrated or load_intrinsics(extrinsics_path)
            distortion = load_distortion(extrinsics_path) if distortion is None else distortion
        self.calibrated = calibrated
        config = dict(config or {})
        if calibrated is not None and not config.get("color_resolution"):
            config["color_resolution"] = f"{calibrated.width},{calibrated.height}"
        self._sensor = io.RealSenseSensor()
        self._open(io, config, device_index)
        md = self._sensor.get_metadata()
        self.name = f"RealSense {md.device_name or 'camera'} (serial {md.serial_number or '?'})"
        self.depth_scale = float(md.depth_scale)
        self.intrinsics = _intrinsics_from_o3d(md.intrinsics, md.width, md.height)
        self._undistort: Undistortion | None = None
        try:
            self._blue_first = self._check_stream(str(md.color_format), extrinsics_path, tuple(distortion or ()))
            for _ in range(self.options.warmup_frames):  # auto exposure settles
                self._capture()
        except BaseException:
            self.close()
            raise

    def _open(self, io: Any, config: dict[str, str], device_index: int) -> None:
        try:
            ok = self._sensor.init_sensor(io.RealSenseSensorConfig(config), device_index, "")
            if ok is False:  # Open3D logs librealsense's reason and returns false
                raise RuntimeError("Open3D RealSenseSensor.init_sensor refused the configuration")
            self._sensor.start_capture(False)
        except RuntimeError as e:
            raise CameraNotFoundError(
                f"RealSense camera could not be opened with config {config}: {str(e).strip().splitlines()[-1]}"
            ) from None

    def _check_stream(self, color_format: str, source: str | os.PathLike | None, distortion: tuple[float, ...]) -> bool:
        """The stream against the calibration (CameraError when it does not fit); whether color is BGR."""
        o = self.options
        if color_format not in _COLOR_FORMATS:
            raise CameraError(
                f"{self.name}: color format {color_format!r} is not supported; stream one of "
                f"{sorted(_COLOR_FORMATS)} (config color_format RS2_FORMAT_RGB8)"
            )
        K = self.intrinsics
        if self.calibrated is not None:
            check_intrinsics(K, self.calibrated, o.intrinsics_tolerance, self.name, str(source or "the calibration"))
        K_lens = (self.calibrated or K).matrix()
        shift = distortion_shift(K_lens, distortion, K.width, K.height)
        if shift > o.distortion_tolerance:
            if not o.undistort:
                raise CameraError(
                    f"{self.name}: the lens distortion {list(distortion)} moves pixels by up to {shift:.1f} px "
                    f"(tolerance {o.distortion_tolerance:g} px) and perception models a pinhole camera; set "
                    "[camera] undistort = true"
                )
            self._undistort = Undistortion(K_lens, distortion, K)
        return _COLOR_FORMATS[color_format]

    def _capture(self) -> o3d.t.geometry.RGBDImage:
        """The next frame set; CameraError naming the camera when the capture fails or brings nothing."""
        try:
            im = self._sensor.capture_frame(True, True)
        except RuntimeError as e:
            raise CameraError(f"{self.name}: capture failed: {str(e).strip().splitlines()[-1]}") from None
        if im.is_empty() or im.color.is_empty() or im.depth.is_empty():
            raise CameraError(
                f"{self.name} delivered no frame within librealsense's {CAPTURE_TIMEOUT_S:g} s wait (an empty image "
                "from Open3D's capture_frame): check the USB 3 connection and that no other process streams from it"
            )
        return im

    def read(self) -> Frame | None:
        im = self._capture()
        K = self.intrinsics
        color = np.asarray(im.color.as_tensor().numpy())
        raw = np.asarray(im.depth.as_tensor().numpy())
        if color.shape[:2] != (K.height, K.width) or raw.shape[:2] != (K.height, K.width) or color.ndim != 3:
            raise CameraError(
                f"{self.name}: a frame of color {color.shape} and depth {raw.shape} for a {K.width}x{K.height} stream"
            )
        color = color[..., :3]
        if self._blue_first:
            color = color[..., ::-1]
        raw = raw.reshape(K.height, K.width)
        if self._undistort is not None:
            color, raw = self._undistort.color(np.ascontiguousarray(color)), self._undistort.depth(raw)
        timestamp = self._sensor.get_timestamp() * 1e-6
        depth = depth_from_uint16(raw, self.depth_scale)
        # the joints right after the capture: the arm stands still while perception looks
        q = None if self.joints is None else check_joints(self.joints(), "the arm's joints at the capture")
        T = self.mount.pose(q)
        return Frame(np.ascontiguousarray(color, dtype=np.uint8), depth, K, timestamp, T, joints=q)

    def close(self) -> None:
        self._sensor.stop_capture()


class BagSource:
    """Frames from a RealSense ``.bag`` file (depth aligned to color when it was recorded)."""

    def __init__(
        self,
        path: str | os.PathLike,
        T_base_camera: npt.ArrayLike | None = None,
        extrinsics_path: str | os.PathLike | None = None,
    ) -> None:
        import open3d as o3d

        self.path = Path(path)
        if not self.path.is_file():
            raise RecordingFormatError(self.path, "<file>", "no such bag file")
        self.T_base_camera = resolve_T_base_camera(T_base_camera, extrinsics_path)
        self._reader = o3d.t.io.RSBagReader()
        if not self._reader.open(str(self.path)):
            raise RecordingFormatError(
                self.path, "<file>", "Open3D RSBagReader cannot open it (not a RealSense bag, or corrupted)"
            )
        md = self._reader.metadata
        self.depth_scale = float(md.depth_scale)
        self.intrinsics = _intrinsics_from_o3d(md.intrinsics, md.width, md.height)

    def read(self) -> Frame | None:
        if self._reader.is_eof():
            return None
        im = self._reader.next_frame()
        if im.is_empty():
            return None
        return _frame_from_rgbd(
            im, self.intrinsics, self.depth_scale, self._reader.get_timestamp() * 1e-6, self.T_base_camera
        )

    def close(self) -> None:
        self._reader.close()


# ----------------------------------------------------------------------------- recordings


def _read_png(path: Path, file_field: str, manifest: Path, *, color: bool) -> np.ndarray:
    import cv2

    if not path.is_file():
        raise RecordingFormatError(manifest, file_field, f"image {path.name!r} does not exist")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR if color else cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RecordingFormatError(path, file_field, "not a readable PNG (truncated or corrupted?)")
    if color:
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    if img.dtype != np.uint16 or img.ndim != 2:
        raise RecordingFormatError(
            path, file_field, f"expected a 16-bit single-channel PNG, got {img.dtype} with shape {img.shape}"
        )
    return img


def _check_inside(root: Path, rel: str, manifest: Path, field: str) -> None:
    """RecordingFormatError unless ``rel`` is a relative path that stays inside the recording ``root``."""
    target = (root / rel).resolve()
    if Path(rel).is_absolute() or root.resolve() not in target.parents:
        raise RecordingFormatError(
            manifest, field, f"image path {rel!r} leaves the recording directory; paths are relative to {root}"
        )


class RecordingSource:
    """Frames of a recording directory (format in the module docstring). Validates the manifest on open."""

    def __init__(self, path: str | os.PathLike) -> None:
        root = Path(path)
        self.root = root
        self.manifest = root / "recording.json"
        m = self.manifest
        if not root.is_dir():
            raise RecordingFormatError(root, "<dir>", "no such recording directory")
        doc, _ = read_json_document(
            m,
            RECORDING_FORMAT,
            RECORDING_VERSION,
            "missing; a recording directory holds recording.json, color/ and depth/",
            RecordingFormatError,
        )
        scale = doc.get("depth_scale")
        if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not scale > 0:
            raise RecordingFormatError(
                m, "depth_scale", f"expected a positive number of counts per meter, got {scale!r}"
            )
        self.depth_scale = float(scale)
        try:
            self.intrinsics = Intrinsics.from_json(doc["intrinsics"])
        except (KeyError, TypeError, ValueError) as e:
            raise RecordingFormatError(
                m, "intrinsics", f"expected an object with fx, fy, cx, cy, width, height: {e!r}"
            ) from None
        except FrameError as e:
            raise RecordingFormatError(m, "intrinsics", str(e)) from None
        frames = doc.get("frames")
        if not isinstance(frames, list):
            raise RecordingFormatError(m, "frames", "expected a list")
        self._entries: list[_Entry] = []
        for i, fd in enumerate(frames):
            p = f"frames[{i}]"
            if not isinstance(fd, dict):
                raise RecordingFormatError(m, p, "expected an object")
            for key in ("color", "depth"):
                rel = fd.get(key)
                if not isinstance(rel, str):
                    raise RecordingFormatError(m, f"{p}.{key}", f"expected a relative image path, got {rel!r}")
                _check_inside(root, rel, m, f"{p}.{key}")
                if not (root / rel).is_file():
                    raise RecordingFormatError(m, f"{p}.{key}", f"image {rel!r} does not exist")
            ts = fd.get("timestamp")
            if isinstance(ts, bool) or not isinstance(ts, (int, float)) or not np.isfinite(ts):
                raise RecordingFormatError(m, f"{p}.timestamp", f"expected seconds as a number, got {ts!r}")
            try:
                T = check_transform(np.asarray(fd.get("T_base_camera"), dtype=float), "T_base_camera")
            except (FrameError, ValueError, TypeError) as e:
                raise RecordingFormatError(m, f"{p}.T_base_camera", str(e)) from None
            inst = fd.get("instances")
            if isinstance(inst, str):
                _check_inside(root, inst, m, f"{p}.instances")
            if inst is not None and (not isinstance(inst, str) or not (root / inst).is_file()):
                raise RecordingFormatError(m, f"{p}.instances", f"instance image {inst!r} does not exist")
            labels = fd.get("labels")
            if labels is not None:
                if not isinstance(labels, dict) or not all(isinstance(v, str) for v in labels.values()):
                    raise RecordingFormatError(
                        m, f"{p}.labels", "expected an object mapping instance ids to label strings"
                    )
                try:
                    labels = {int(k): v for k, v in labels.items()}
                except ValueError:
                    raise RecordingFormatError(
                        m, f"{p}.labels", f"instance ids must be integers, got {list(labels)}"
                    ) from None
            q = fd.get("joints")
            if q is not None:
                try:
                    q = check_joints(q)
                except FrameError as e:
                    raise RecordingFormatError(m, f"{p}.joints", str(e)) from None
            self._entries.append((fd["color"], fd["depth"], float(ts), T, inst, labels, q))
        self._next = 0

    def __len__(self) -> int:
        return len(self._entries)

    def frame(self, i: int) -> Frame:
        """Frame ``i`` (random access); raises RecordingFormatError naming a bad image."""
        color_rel, depth_rel, ts, T, inst_rel, labels, q = self._entries[i]
        p = f"frames[{i}]"
        K = self.intrinsics
        color = _read_png(self.root / color_rel, f"{p}.color", self.manifest, color=True)
        raw = _read_png(self.root / depth_rel, f"{p}.depth", self.manifest, color=False)
        for name, img in ((f"{p}.color", color), (f"{p}.depth", raw)):
            if img.shape[:2] != (K.height, K.width):
                raise RecordingFormatError(
                    self.manifest,
                    name,
                    f"image is {img.shape[1]}x{img.shape[0]} but intrinsics say {K.width}x{K.height}",
                )
        ids = None
        if inst_rel is not None:
            ids_raw = _read_png(self.root / inst_rel, f"{p}.instances", self.manifest, color=False)
            if ids_raw.shape != (K.height, K.width):
                raise RecordingFormatError(
                    self.manifest,
                    f"{p}.instances",
                    f"image is {ids_raw.shape[1]}x{ids_raw.shape[0]} but intrinsics say {K.width}x{K.height}",
                )
            ids = ids_raw.astype(np.int32) - 1
        return Frame(color, depth_from_uint16(raw, self.depth_scale), K, ts, T, ids, labels, q)

    def read(self) -> Frame | None:
        if self._next >= len(self._entries):
            return None
        self._next += 1
        return self.frame(self._next - 1)

    def close(self) -> None:
        pass


class Recorder:
    """Writes frames from any source as a recording directory; the manifest is rewritten after every frame,
    so an interrupted recording is still readable up to its last frame."""

    def __init__(self, path: str | os.PathLike, depth_scale: float = DEFAULT_DEPTH_SCALE) -> None:
        if not depth_scale > 0:
            raise FrameError(f"depth_scale must be > 0 counts per meter, got {depth_scale}")
        self.root = Path(path)
        self.depth_scale = float(depth_scale)
        if (self.root / "recording.json").exists():
            raise FrameError(f"{self.root} already holds a recording; choose a new directory")
        for sub in ("color", "depth"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        self.intrinsics: Intrinsics | None = None
        self._frames: list[dict[str, Any]] = []

    def write(self, frame: Frame) -> None:
        import cv2

        if self.intrinsics is None:
            self.intrinsics = frame.intrinsics
        elif frame.intrinsics != self.intrinsics:
            raise FrameError(
                f"recording {self.root}: intrinsics changed from {self.intrinsics} to {frame.intrinsics}; start a new recording"
            )
        i = len(self._frames)
        entry = {
            "timestamp": float(frame.timestamp),
            "color": f"color/{i:06d}.png",
            "depth": f"depth/{i:06d}.png",
            "T_base_camera": frame.T_base_camera.tolist(),
            "instances": None,
            "labels": None,
            "joints": None if frame.joints is None else [float(v) for v in frame.joints],
        }
        try:
            self._imwrite(entry["color"], cv2.cvtColor(frame.color, cv2.COLOR_RGB2BGR))
            self._imwrite(entry["depth"], depth_to_uint16(frame.depth, self.depth_scale))
            if frame.instance_ids is not None:
                (self.root / "instances").mkdir(exist_ok=True)
                entry["instances"] = f"instances/{i:06d}.png"
                self._imwrite(entry["instances"], np.clip(frame.instance_ids + 1, 0, 65535).astype(np.uint16))
                entry["labels"] = {str(k): v for k, v in (frame.instance_labels or {}).items()}
            self._frames.append(entry)
            self._write_manifest(self.intrinsics)
        except BaseException:
            self._forget_frame(entry)
            raise

    def _imwrite(self, rel: str, img: np.ndarray) -> None:
        """One image, complete or not at all (the manifest names it only after this returns). Encoded in
        memory and written with every write checked: cv2.imwrite reports success for a PNG that a full
        disk cut short."""
        import cv2

        from casco_robot.errors import OutputError
        from casco_robot.jsondoc import write_bytes_atomic

        ok, png = cv2.imencode(".png", img)
        if not ok:
            raise OutputError(f"cannot write {self.root / rel}: OpenCV could not encode the image as PNG")
        write_bytes_atomic(self.root / rel, png.tobytes())

    def _forget_frame(self, entry: dict) -> None:
        """After a failed write: the frame's images already in place go (the manifest never named them)."""
        if self._frames and self._frames[-1] is entry:
            self._frames.pop()
        for key in ("color", "depth", "instances"):
            rel = entry.get(key)
            if isinstance(rel, str):
                (self.root / rel).unlink(missing_ok=True)

    def _write_manifest(self, intrinsics: Intrinsics) -> None:
        doc = {
            "format": RECORDING_FORMAT,
            "version": RECORDING_VERSION,
            "depth_scale": self.depth_scale,
            "intrinsics": intrinsics.to_json(),
            "frames": self._frames,
        }
        write_json_atomic(self.root / "recording.json", doc, indent=1)

    @property
    def frames_written(self) -> int:
        """Whole frames in the recording so far (what an interrupted recording can be read up to)."""
        return len(self._frames)

    def record(self, source: FrameSource, max_frames: int | None = None) -> int:
        """Copy frames of ``source`` (until it ends or ``max_frames``); returns how many were written."""
        n = 0
        for f in iter_frames(source, max_frames):
            self.write(f)
            n += 1
        return n

    def close(self) -> None:
        pass

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
