"""The ``casco-robot`` command line. Each subcommand is a thin wrapper over a library function.

Configuration: one TOML file (``--config FILE``) whose sections fill the option dataclasses
(``[roadmap]``, ``[rollout]``, ``[search]``, ``[planner]``, ``[executor]``, ``[pipeline]``,
``[target]``); flags override it. ``casco-robot config`` prints every default. The subcommands and
their flags are declared in :mod:`casco_app.parser`; this module holds what each command does.

Exit codes, the same for every subcommand (delegated ones included): 0 done; 1 the command ran
but its outcome is negative (no plan found, goal not reached); 2 bad input or environment (a
usage error, an invalid file or value, an unwritable output, a missing device), reported as one
line ``casco-robot: error: ...``; 130 interrupted (Ctrl-C), 143 terminated (SIGTERM, what systemd and
``docker stop`` send), each reported as one line.

Every output file is written to a temporary file and renamed into place (``casco_robot.jsondoc``),
so an interrupt never leaves a truncated recording, plan or export; outputs are probed for
writability before any long computation.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from types import FrameType
from typing import Any, TextIO

import numpy as np

from casco_app import parser, signals
from casco_app.config import read_text
from casco_app.parser import delegated_commands
from casco_app.parser import version_line as version_line  # re-exported: its home was here
from casco_app.pipeline import (
    PipelineOptions,
    PipelineResult,
    _weights,
    assess_risk,
    camera_observer,
    frame_settle,
    franka_factory,
    run_pipeline,
)
from casco_app.run_config import RunConfig, load_config
from casco_robot.errors import CascoError, ConfigError, OutputError
from casco_robot.jsondoc import check_writable, check_writable_dir, write_json_atomic, write_text_atomic
from casco_robot.objectsets import names_of
from casco_robot.plausibility import check_plausible
from casco_robot.rerun_log import RerunLog, RerunTarget
from casco_robot.scenarios import tabletop_instance
from casco_robot.scene import Scene
from casco_robot.scene_file import load_scene
from casco_robot.world import build_spec
from execution.backend import RobotBackend
from execution.preflight import require_realtime
from execution.reflexes import DEFAULT_FORCE_LIMIT
from execution.sim_backend import SimulatedBackend
from perception.evaluation import tracking_observer
from perception.frames import Frame
from perception.observer import simulated_capture
from perception.simcamera import SimulatedCamera, SimulatedSource
from perception.sources import FrameSource, RealSenseSource, Recorder, RecordingSource, require_realsense
from planning.planner import Planner

EXIT_OK, EXIT_NEGATIVE, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 2, 130

DEMO_RRD = "out/demo.rrd"
TASK_FILE = "casco-task.json"  # beside a recording: what to reach (written by `record --sim`)


# ----------------------------------------------------------------------------- configuration

# flag (argparse dest) -> the configuration value it overrides
FLAG_VALUES = {
    "budget": "planner.search.time_budget_s",
    "heuristic": "planner.search.heuristic",
    "force_limit": "robot.force_limit",
    "nodes": "planner.roadmap.n_nodes",
    "routes": "planner.roadmap.n_routes",
    "hypotheses": "planner.hypotheses.members",
    "cache_dir": "planner.cache_dir",
    "target": "target.name",
    "target_label": "target.label",
    "target_point": "target.point",
    "estimator": "pipeline.estimator",
}


def _check_flag(args: argparse.Namespace, name: str, low: float, what: str = "an integer") -> None:
    """Refuse ``--name`` below ``low`` (0 objects, negative seeds): argparse only checks the type."""
    v = getattr(args, name.replace("-", "_"), None)
    if v is not None and v < low:
        raise ConfigError(f"--{name} must be {what} >= {low:g}, got {v:g}")


def _apply_common_flags(cfg: RunConfig, args: argparse.Namespace) -> RunConfig:
    """``cfg`` with the planning and target flags applied, each checked where its option is defined."""
    for dest, dotted in FLAG_VALUES.items():
        value = getattr(args, dest, None)
        if value is not None and value != "":
            cfg = cfg.set(
                dotted, list(value) if isinstance(value, tuple) else value, flag="--" + dest.replace("_", "-")
            )
    progress = not getattr(args, "quiet", False)
    cfg = cfg.set("planner.progress", progress).set("pipeline.progress", progress)
    return cfg.set("planner.cache_dir", _usable_cache_dir(cfg.pipeline.planner.cache_dir))


def _usable_cache_dir(cache_dir: str | None) -> str | None:
    """The roadmap cache folder, or None (plan without a cache) with a warning when it cannot be written."""
    if cache_dir is None:
        return None

    try:
        check_writable_dir(cache_dir)
    except OutputError as e:
        _warn(f"{e}; planning without the roadmap cache")
        return None
    return cache_dir


def _warn(message: str) -> None:
    print(f"casco-robot: warning: {message}", file=sys.stderr)


def _rerun_target(args: argparse.Namespace, default_save: str | None) -> RerunTarget:
    """The Rerun target, with a save file probed for writability (before any computation)."""
    spec = " ".join(args.rerun) if getattr(args, "rerun", None) else (f"save {default_save}" if default_save else None)
    target = RerunTarget.parse(spec)
    if target.mode == "save" and target.path:
        check_writable(target.path)
    return target


def _rerun(target: RerunTarget) -> RerunLog:
    return RerunLog(target)


def _check_outputs(*paths: str | None) -> None:
    for p in paths:
        if p:
            check_writable(p)


# ----------------------------------------------------------------------------- commands


def demo_world(seed: int, objects: int) -> tuple[Scene, SimulatedCamera]:
    """The embedded default: a generated tabletop scene and the simulated camera looking at it."""
    return tabletop_instance(seed, objects), SimulatedCamera(seed=seed)


def _sim_backend_factory(true_scene: Scene | None = None) -> Callable[[Scene], RobotBackend]:
    def make(perceived: Scene) -> RobotBackend:
        if true_scene is None:  # offline: the perceived scene stands in for the world
            return SimulatedBackend(perceived)
        return SimulatedBackend(true_scene, observer=tracking_observer(perceived, true_scene))

    return make


def _simulated(backend: RobotBackend) -> SimulatedBackend:
    """The simulated backend the demo drives (its camera renders that backend's world)."""
    if not isinstance(backend, SimulatedBackend):
        raise TypeError(f"the simulated camera needs the simulated backend, got {type(backend).__name__}")
    return backend


def _finish(result: PipelineResult, log: RerunLog, rrd: str | None, save_plan: str | None) -> int:
    """Print the summary, then write the outputs: a failing save never hides the result."""
    _raise_if_interrupted(log)
    print()
    print(result.summary())
    log.close()
    if rrd:
        print(f"\nRerun recording saved to {rrd} (open it with: rerun {rrd})")
    if save_plan:
        _save_plan(result, Path(save_plan))
    ok = result.execution is None or result.execution.reached_goal
    return EXIT_OK if ok else EXIT_NEGATIVE


def _pipeline_with_log(
    target: RerunTarget, run: Callable[[RerunLog], PipelineResult]
) -> tuple[PipelineResult, RerunLog]:
    """``run(log)`` with a RerunLog on ``target``; an error or interrupt discards the partial recording."""
    log = _rerun(target)
    try:
        return run(log), log
    except BaseException:
        log.abort()
        raise


def _cmd_demo(args: argparse.Namespace) -> int:
    _check_flag(args, "objects", 1)
    _check_flag(args, "seed", 0)
    cfg = _apply_common_flags(load_config(args.config), args)
    seed = args.seed if args.seed is not None else cfg.demo.seed
    n = args.objects if args.objects is not None else cfg.demo.objects
    rrd = None if args.rerun else DEMO_RRD
    target_spec = _rerun_target(args, rrd)
    _check_outputs(args.save_plan)
    true_scene, camera = demo_world(seed, n)
    target = true_scene.objects[0]
    spec = cfg.pipeline.target
    opt = replace(cfg.pipeline, target=replace(spec, point=spec.point or target.pose.position))
    print(
        f"demo: tabletop scene seed {seed} with {n} objects, simulated camera, table risk estimator, simulated robot; target: the {target.label} at {tuple(round(v, 3) for v in target.pose.position)}"
    )

    # the first frame shows the arm at its start (the scene builder masks it), as a real capture would
    first = camera.render(true_scene, arm_q=np.asarray(true_scene.q_start))
    # observe through the simulated camera rendering the true world after each edge, not ground truth
    opt = replace(
        opt, observer=camera_observer(lambda backend: simulated_capture(camera, _simulated(backend)), opt.tracking)
    )
    result, log = _pipeline_with_log(
        target_spec, lambda log: run_pipeline([first], _sim_backend_factory(true_scene), opt, log)
    )
    return _finish(result, log, rrd, args.save_plan)


def _read_task(recording: Path) -> dict[str, Any]:
    f = recording / TASK_FILE
    if not f.is_file():
        return {}
    try:
        return json.loads(read_text(f, "task file"))
    except json.JSONDecodeError as e:
        raise ConfigError(f"{f}: not valid JSON: {e}") from None


def _task_target(cfg: RunConfig, task: dict[str, Any], rec: Path) -> PipelineOptions:
    """The recording's task names its target (label at a point) and how many objects it shows:
    replay reaches that object or refuses (TargetSpec.choose), unless target flags override it."""
    opt = cfg.pipeline
    if task.get("expected_objects") is not None:
        n = task["expected_objects"]
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ConfigError(f"{rec / TASK_FILE}: 'expected_objects' must be a positive integer, got {n!r}")
        opt = replace(opt, expected_objects=n)
    spec = opt.target
    if spec.point is None and spec.name is None and spec.label is None and task.get("target_point"):
        point = task["target_point"]
        if not (isinstance(point, list) and len(point) == 3 and all(isinstance(v, (int, float)) for v in point)):
            raise ConfigError(f"{rec / TASK_FILE}: 'target_point' must be three numbers, got {point!r}")
        label = task.get("target_label")
        opt = replace(
            opt,
            target=replace(
                spec,
                point=(float(point[0]), float(point[1]), float(point[2])),
                label=label if isinstance(label, str) else None,
            ),
        )
    return opt


def _cmd_run(args: argparse.Namespace) -> int:
    _check_flag(args, "frames", 1)
    cfg = _apply_common_flags(load_config(args.config), args)
    target_spec = _rerun_target(args, None)
    _check_outputs(args.save_plan)
    robot = args.robot or ("sim" if args.recording else None)
    if robot == "franka" and not args.plan_only:
        if not args.robot_ip:
            raise ConfigError("--robot franka needs --robot-ip ADDRESS")
        _require_force_limit(cfg, args)
        if not args.yes and not _stdin_is_terminal():
            raise ConfigError(
                "run --robot franka asks for a confirmation before the arm moves and stdin is not a terminal: "
                "run it from a terminal, or pass --yes to start without asking"
            )
        require_realtime(
            cfg.franka.backend, cfg.franky.realtime if cfg.franka.backend == "franky" else cfg.franka.realtime
        )
    if args.recording:
        rec = Path(args.recording)
        recording = RecordingSource(rec)
        source: FrameSource = recording
        if args.frames > len(recording):
            recording.close()
            raise ConfigError(f"--frames {args.frames}: recording {rec} has only {len(recording)} frame(s)")
        task = _read_task(rec)
        cfg = replace(cfg, pipeline=_task_target(cfg, task, rec))
        make_backend = _sim_backend_factory(None) if robot == "sim" else None
        wrist: _ArmJoints | None = None  # a recording stores each frame's pose (and the joints it was taken at)
    else:
        wrist = _ArmJoints() if _is_wrist_camera(args.calibration) else None
        source, make_backend, cfg = _camera_run(args, cfg, robot, wrist)
    if robot == "franka":
        # the robot stops on its estimate of the force at the hand (docs/robot.md, "Contact force and the
        # Franka's estimate"): the planner's force limit reads the same quantity
        planner = cfg.pipeline.planner
        planner = replace(planner, rollout=replace(planner.rollout, force_measure="hand"))
        cfg = replace(cfg, pipeline=replace(cfg.pipeline, planner=planner))
        make_backend = franka_factory(args.robot_ip, cfg.pipeline.planner, cfg.franka, franky=cfg.franky)
        if wrist is not None:  # the wrist camera reads the joints of the robot that executes: one connection
            make_backend = wrist.connect(make_backend)
        cfg = replace(cfg, pipeline=replace(cfg.pipeline, confirm=_terminal_confirmation(args.yes)))
    if args.plan_only:
        make_backend = None
    try:
        result, log = _pipeline_with_log(
            target_spec, lambda log: run_pipeline(source, make_backend, replace(cfg.pipeline, frames=args.frames), log)
        )
    finally:
        source.close()
    return _finish(result, log, target_spec.path if target_spec.mode == "save" else None, args.save_plan)


class _ArmJoints:
    """A wrist camera's joint reader: the real robot's backend, connected at the first frame the camera
    takes and kept for the execution (``connect`` returns the ``make_backend`` that hands out the same one)."""

    def __init__(self) -> None:
        self._factory: Callable[[Any], RobotBackend] | None = None
        self._backend: RobotBackend | None = None

    def connect(self, factory: Callable[[Scene], RobotBackend]) -> Callable[[Scene], RobotBackend]:
        self._factory = factory
        return self.backend

    def backend(self, scene: Scene | None = None) -> RobotBackend:
        if self._backend is None:
            if self._factory is None:
                raise ConfigError(WRIST_NEEDS_ROBOT)
            self._backend = self._factory(scene)  # the Franka's factories connect without the scene
        return self._backend

    def __call__(self) -> np.ndarray:
        return np.asarray(self.backend().read_joints(), dtype=float)


WRIST_NEEDS_ROBOT = (
    "an eye-in-hand camera needs the arm's joints (each frame's pose is FK(joints) @ T_flange_camera): add "
    "--robot franka --robot-ip ADDRESS (--plan-only to plan without moving), or record with the joints "
    "(`casco-robot record --calibration FILE --robot-ip ADDRESS --out DIR`) and replay it (run --recording DIR)"
)


def _is_wrist_camera(calibration: str | None) -> bool:
    """Whether the extrinsics file is an eye-in-hand calibration; False when it cannot be read (the
    camera source reports that)."""
    if not calibration:
        return False
    from perception.frames import load_camera_mount

    try:
        return load_camera_mount(calibration).on_flange
    except (CascoError, OSError):
        return False


def _camera_run(
    args: argparse.Namespace, cfg: RunConfig, robot: str | None, wrist: _ArmJoints | None = None
) -> tuple[FrameSource, Callable[[Scene], RobotBackend] | None, RunConfig]:
    """``run --camera``: the RealSense source, and what executes the plan. The camera watches the real
    table, so it observes only the real robot; without ``--robot`` the run plans only, and with
    ``--robot sim`` the simulated robot runs in the perceived scene, observed in simulation. A wrist
    camera (``wrist``: an eye-in-hand calibration) takes its pose from the real robot's joints at each
    frame, so it needs ``--robot franka``."""
    require_realsense()  # a missing camera is the first thing to report
    if not args.calibration:
        raise ConfigError(
            "run --camera needs --calibration FILE (the extrinsics file written by `casco-robot calibrate`)"
        )
    if wrist is not None and (robot != "franka" or not args.robot_ip):
        raise ConfigError(f"run --camera --calibration {args.calibration}: {WRIST_NEEDS_ROBOT}")
    source = RealSenseSource(extrinsics_path=args.calibration, options=cfg.camera, joints=wrist)
    if robot is None:
        if not args.plan_only:
            print(
                "run --camera without --robot franka: planning only (a simulated robot would push nothing on the "
                "real table the camera watches); add --robot franka --robot-ip ADDRESS to execute"
            )
        return source, None, cfg
    if robot == "sim":
        if not args.plan_only:
            print(
                "run --camera --robot sim: the simulated robot executes in the perceived scene and the simulation "
                "observes it (the camera, watching the real table, does not)"
            )
        return source, _sim_backend_factory(None), cfg
    # the real robot: the camera tracks the objects after each edge
    # the real robot: after each edge the camera waits for the scene to be still, then tracks the objects
    settle = frame_settle(cfg.pipeline.robot)
    observer = camera_observer(lambda backend: lambda: [_next_frame(source)], cfg.pipeline.tracking, settle)
    return source, None, replace(cfg, pipeline=replace(cfg.pipeline, observer=observer))


def _require_force_limit(cfg: RunConfig, args: argparse.Namespace) -> None:
    """The real robot pushes only with a force limit the planner and its reflexes share: without one
    the planner plans pushes of any force and the robot keeps whatever thresholds it has."""
    if cfg.pipeline.robot.force_limit is None and not getattr(args, "no_force_limit", False):
        raise ConfigError(
            f"--robot franka needs a force limit: add --force-limit N or [robot] force_limit = N (measured default "
            f"{DEFAULT_FORCE_LIMIT:g} N: docs/robot.md#the-force-limit), or --no-force-limit to let the planner "
            "plan pushes of any force (the robot still stops at its backend's own thresholds)"
        )


def _stdin_is_terminal() -> bool:
    try:
        return bool(sys.stdin is not None and sys.stdin.isatty())
    except (AttributeError, ValueError, OSError):  # closed or replaced stdin
        return False


def _terminal_confirmation(assume_yes: bool) -> Callable[[str], bool]:
    """The real robot's question before its first motion: the plan's preview printed, then "yes" typed
    (``--yes``: printed and not asked). An end of input is a no; Ctrl-C interrupts the run."""

    def confirm(preview: str) -> bool:
        print()
        print(preview)
        if assume_yes:
            print("--yes: starting the motion without asking")
            return True
        try:
            answer = input("Move the robot now? Type 'yes' to start, anything else stops without moving: ")
        except EOFError:
            return False
        return answer.strip().lower() in ("y", "yes")

    return confirm


def _next_frame(source: FrameSource) -> Frame:
    f = source.read()
    if f is None:
        raise ConfigError("the camera delivered no frame to observe the arrangement after an edge")
    return f


def _save_plan(result: PipelineResult, path: Path) -> None:
    res = result.plan.search
    doc = {
        "format": "casco-plan",
        "version": 1,
        "status": res.status,
        "path": res.path,
        "cost": res.cost,
        "direct": res.direct,
        "cascade": res.cascade,
        "target": result.target,
        "objects": list(result.scene.object_names),
    }
    write_json_atomic(path, doc, indent=1)
    print(f"plan written to {path}")


def _cmd_record(args: argparse.Namespace) -> int:
    _check_flag(args, "frames", 1)
    _check_flag(args, "objects", 1)
    _check_flag(args, "seed", 0)
    out = Path(args.out)
    check_writable_dir(out)
    if args.sim:
        true_scene, camera = demo_world(args.seed, args.objects)
        source: FrameSource = SimulatedSource(camera, true_scene, n_frames=args.frames)
        task = {
            "source": "simulated tabletop",
            "seed": args.seed,
            "objects": args.objects,
            "target_point": list(true_scene.objects[0].pose.position),
            "target_label": true_scene.objects[0].label,
            "expected_objects": len(true_scene.objects),
        }
    else:
        if not args.calibration:
            raise ConfigError("record from a camera needs --calibration FILE")
        cfg = load_config(args.config)
        joints = None
        if args.robot_ip:  # each frame stores the joints it was taken at (a wrist camera's pose is theirs)
            joints = _ArmJoints()
            joints.connect(franka_factory(args.robot_ip, cfg.pipeline.planner, cfg.franka, franky=cfg.franky))
        elif _is_wrist_camera(args.calibration):
            raise ConfigError(
                f"record --calibration {args.calibration}: an eye-in-hand camera needs the arm's joints at each "
                "frame: add --robot-ip ADDRESS (the Franka's joints are read, it does not move)"
            )
        source = RealSenseSource(extrinsics_path=args.calibration, options=cfg.camera, joints=joints)
        task = {"source": "realsense"}
    rec = Recorder(out)
    try:
        n = rec.record(source, max_frames=args.frames)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the recording stays readable up to its last whole frame,
        if rec.frames_written:  # so it keeps its task too (without it a replay would reach another object)
            write_json_atomic(out / TASK_FILE, task, indent=1)
        raise
    finally:
        rec.close()
        source.close()
    write_json_atomic(out / TASK_FILE, task, indent=1)
    print(f"recorded {n} frame(s) to {out}")
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:

    cfg = _apply_common_flags(load_config(args.config), args)
    scene = load_scene(args.scene)
    check_plausible(scene, source=str(args.scene), warn=_warn)
    scene, report, risks = assess_risk(scene, args.estimator or "manual,table", _weights(cfg.pipeline.weights))
    t = time.perf_counter()
    with Planner(scene, risks, cfg.pipeline.planner) as planner:
        res = planner.plan().search
    st = res.stats
    print(f"scene {scene.name}: {len(scene.objects)} objects, risks {np.round(risks, 1).tolist()}")
    print(f"status {res.status}: path {res.path}, planned risk {res.cost:.2f}, length {res.length:.2f} rad")
    names = [o.name for o in scene.objects]
    for k, (a, b) in enumerate(zip(res.direct, res.cascade)):
        print(
            f"  edge {k}: {res.path[k]} -> {res.path[k + 1]}  direct {names_of(a, names)}  cascade {names_of(b, names)}"
        )
    print(
        f"{st.rollouts} rollouts, {st.shortcuts} shortcuts, {st.distinct_states} states, {st.cache_hits} cache hits; search {st.search_time_s:.2f} s, simulation {st.simulation_time_s:.2f} s; total {time.perf_counter() - t:.2f} s"
    )
    return EXIT_OK if res.found else EXIT_NEGATIVE


def _cmd_scene_export(args: argparse.Namespace) -> int:
    check_writable(args.mjcf)
    scene = load_scene(args.scene)
    spec = build_spec(scene)
    spec.compile()
    write_text_atomic(args.mjcf, spec.to_xml())
    print(f"wrote {args.mjcf}")
    return 0


def _cmd_config(args: argparse.Namespace) -> int:
    print("# casco-robot configuration: every table and its defaults (a file may hold any subset)")
    print(RunConfig().to_toml())
    return 0


# ----------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    """The ``casco-robot`` argument parser (:mod:`casco_app.parser`) calling the commands above."""
    return parser.build_parser(
        {
            "demo": _cmd_demo,
            "run": _cmd_run,
            "record": _cmd_record,
            "plan": _cmd_plan,
            "scene export": _cmd_scene_export,
            "config": _cmd_config,
        }
    )


def _run_delegated(name: str, argv: list[str]) -> int:
    import importlib

    target, _ = delegated_commands()[name]
    mod, fn = target.split(":")
    try:
        return int(getattr(importlib.import_module(mod), fn)(argv) or 0)
    except SystemExit as e:  # argparse (2) and `raise SystemExit("message")` (1 by Python's rule) alike
        if isinstance(e.code, str):
            print(f"casco-robot {name}: error: {e.code}", file=sys.stderr)
            return EXIT_ERROR
        return EXIT_OK if e.code is None else int(e.code)


def _one_line_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    """Library warnings (stale caches, overlapping bodies) as one line each, without source lines."""
    print(f"casco-robot: warning: {message}", file=file or sys.stderr)


class _Interrupt:
    """Whether SIGINT arrived during this command. The signal, not the exception, decides: a Ctrl-C
    inside a C extension's initialization surfaces as ``ImportError: initialization failed``, and
    libraries that guard optional imports with ``except BaseException`` (trimesh) swallow it."""

    seen = False
    deferred = False

    @classmethod
    def handler(cls, signum: int, frame: FrameType | None) -> None:
        cls.seen = True
        if not cls.deferred:
            raise KeyboardInterrupt


def _preload_native_modules() -> None:
    """Import the modules whose import a Ctrl-C corrupts (Open3D's pybind11 initialization; trimesh,
    which swallows it in its optional imports) with the interrupt held until they are loaded."""
    import importlib

    _Interrupt.deferred = True
    try:
        for name in ("trimesh", "open3d"):
            try:
                importlib.import_module(name)
            except ImportError:
                pass  # optional here; the stage that needs it reports it
    finally:
        _Interrupt.deferred = False
    if _Interrupt.seen:
        raise KeyboardInterrupt


def _raise_if_interrupted(log: RerunLog | None = None) -> None:
    """Before committing outputs: a Ctrl-C that some library swallowed still stops the command."""
    if _Interrupt.seen:
        if log is not None:
            log.abort()
        raise KeyboardInterrupt


def _install_interrupt_handler() -> Any:
    import signal
    import threading

    _Interrupt.seen = _Interrupt.deferred = False
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        return None  # ignored (a background job) or someone else's handler: leave it
    return signal.signal(signal.SIGINT, _Interrupt.handler)


def _forget_unhandled_interrupt() -> None:
    """CPython 3.11/3.12 remember a KeyboardInterrupt that crossed PyRun_String (pybind11 modules
    such as Open3D run code that way) and then end the process by SIGINT, whatever main returned;
    the interrupt has been handled here, so the exit status must be 130."""
    try:
        import ctypes

        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0
    except (ValueError, AttributeError, OSError):
        pass  # another interpreter: nothing to forget


def main(argv: list[str] | None = None) -> int:
    """Run ``casco-robot`` with ``argv`` (default: the process arguments); returns the exit code."""
    import signal
    import warnings

    argv = list(sys.argv[1:] if argv is None else argv)
    name = argv[0] if argv and argv[0] in delegated_commands() else None
    prog = f"casco-robot{' ' + name if name else ''}"
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warning
    previous = _install_interrupt_handler()
    previous_term = signals.install(_Interrupt.handler)  # SIGTERM (systemd, docker stop) takes Ctrl-C's path
    try:
        if name:  # a delegated command reports its own interrupt; a terminated one still exits 143
            return signals.exit_code(_run_delegated(name, argv[1:]))
        args = build_parser().parse_args(argv)
        if (previous is not None or previous_term is not None) and args.command in ("demo", "run", "record", "plan"):
            _preload_native_modules()
        code = int(args.func(args) or 0)
        _raise_if_interrupted()
        return code
    except BaseException as e:
        if _Interrupt.seen or isinstance(e, KeyboardInterrupt):
            _forget_unhandled_interrupt()
            if signals.terminated():
                print(signals.message(prog), file=sys.stderr)
                return signals.EXIT_TERMINATED
            print(f"{prog}: interrupted; outputs not written (previous files are left as they were)", file=sys.stderr)
            return EXIT_INTERRUPTED
        if isinstance(e, CascoError):
            print(f"{prog}: error: {e}", file=sys.stderr)
            return EXIT_ERROR
        if isinstance(e, OSError):  # a file the command could not read or write that no check above named
            where = f"{e.filename}: " if e.filename else ""
            print(f"{prog}: error: {where}{e.strerror or e}", file=sys.stderr)
            return EXIT_ERROR
        raise
    finally:
        warnings.showwarning = shown
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        signals.uninstall(previous_term)


if __name__ == "__main__":
    sys.exit(main())
