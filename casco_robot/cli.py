"""The ``casco-robot`` command line. Each subcommand is a thin wrapper over a library function."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from casco_robot.errors import CascoError


def _cmd_demo(args: argparse.Namespace) -> int:
    import numpy as np

    from casco_robot.robot import default_robot
    from casco_robot.timing import time_edge
    from casco_robot.world import World
    from experiments.scenarios import tabletop

    t0 = time.perf_counter()
    scene = tabletop(seed=args.seed, n_objects=args.objects)
    robot = default_robot()
    world = World(scene)
    t_build = time.perf_counter() - t0
    print(f"scene {scene.name}: {len(scene.statics)} statics, {len(scene.objects)} movable objects, goal: {scene.goal.kind} {scene.goal.target or ''}")
    for o in scene.objects:
        p = o.pose.position
        print(f"  {o.name:<20} {o.label:<15} level {o.risk_level}  mass {o.mass:.2f} kg  at ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})")
    m = world.model
    print(f"pinocchio model: nq={robot.model.nq}, {len(robot.geom_model.geometryObjects)} collision geometries, {len(robot.geom_model.collisionPairs)} self-collision pairs (SRDF)")
    print(f"MuJoCo world: {m.nbody} bodies, {m.ngeom} geoms, nq={m.nq}, nu={m.nu}, timestep {m.opt.timestep * 1e3:.1f} ms (built in {t_build:.2f} s)")
    q0 = np.asarray(scene.q_start)
    tr = time_edge(q0, q0 + 0.3, args.speed)
    print(f"sample edge (0.3 rad per joint) at speed factor {args.speed}: {tr.duration:.3f} s")
    return 0


def _cmd_scene_export(args: argparse.Namespace) -> int:
    from casco_robot.scene import load_scene
    from casco_robot.world import build_spec

    scene = load_scene(args.scene)
    spec = build_spec(scene)
    spec.compile()
    Path(args.mjcf).write_text(spec.to_xml())
    print(f"wrote {args.mjcf}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="casco-robot", description="Cascade-aware soft-collision motion planning for a Franka arm.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("demo", help="the embedded default: a simulated tabletop scene, no camera, robot or network")
    d.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    d.add_argument("--objects", type=int, default=10, help="number of movable objects (default 10)")
    d.add_argument("--speed", type=float, default=0.5, help="speed factor of the time law, (0, 1] (default 0.5)")
    d.set_defaults(func=_cmd_demo)

    s = sub.add_parser("scene", help="scene file tools")
    ssub = s.add_subparsers(dest="scene_command", required=True, metavar="SUBCOMMAND")
    e = ssub.add_parser("export", help="export a scene as a MuJoCo MJCF file")
    e.add_argument("scene", help="scene directory or scene.json")
    e.add_argument("--mjcf", required=True, help="output .xml path")
    e.set_defaults(func=_cmd_scene_export)

    for name, (_, help_text) in _delegated().items():
        sub.add_parser(name, help=help_text, add_help=False)  # listed in --help; parsed by its package
    return p


def _delegated() -> dict[str, tuple[str, str]]:
    """Subcommands whose parser lives with their package: name -> (module:function, help)."""
    return {
        "risk": ("risk.cli:risk_main", "assess and print each object's risk level and rationale"),
        "calibrate": ("calibration.cli:calibrate_main", "ChArUco hand-eye calibration; writes the extrinsics file perception reads"),
    }


def _run_delegated(name: str, argv: list[str]) -> int:
    import importlib

    target, _ = _delegated()[name]
    mod, fn = target.split(":")
    return int(getattr(importlib.import_module(mod), fn)(argv) or 0)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in _delegated():
        return _run_delegated(argv[0], argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CascoError as e:
        print(f"casco-robot: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
