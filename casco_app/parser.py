"""The ``casco-robot`` argument parser: its subcommands and their flags, apart from what the commands
do (:mod:`casco_app.cli`), so a new flag is added here, beside the flags it sits with.

The parser knows the commands only by name: :func:`build_parser` is given the function behind each
(``casco_app.cli.build_parser`` passes its own), so this module imports nothing of the pipeline.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping

Command = Callable[[argparse.Namespace], int]


def _add_planning_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="TOML configuration file (see `casco-robot config`)")
    p.add_argument("--budget", type=float, help="search time budget in seconds")
    p.add_argument("--heuristic", choices=["zero", "mcr", "certain", "max", "combined"], help="search heuristic")
    p.add_argument("--nodes", type=int, help="roadmap nodes (paper: 1200)")
    p.add_argument(
        "--routes", type=int, help="diversified routes K (default 30, RoadmapParams.n_routes; the paper used 15)"
    )
    p.add_argument("--cache-dir", help="roadmap cache directory (default .casco-cache)")
    p.add_argument(
        "--force-limit",
        type=float,
        metavar="N",
        help="largest robot-object contact force (N) a plan may need; the same value sets the Franka's "
        "collision thresholds ([rollout] force_limit; default off)",
    )
    p.add_argument(
        "--hypotheses",
        type=int,
        metavar="M",
        help="plan against M physics hypotheses, the nominal scene one of them (risk-bounded CaSCo; "
        "[planner.hypotheses] members; default 1 = the nominal scene only)",
    )
    p.add_argument("--estimator", help="risk estimator chain: table, manual, vlm, or e.g. manual,table")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _add_target_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--target", help="name of the perceived object to reach")
    p.add_argument("--target-label", help="label of the object to reach (nearest to --target-point if several)")
    p.add_argument(
        "--target-point",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="reach the object nearest to this point (robot base frame, m)",
    )


def _add_rerun_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rerun", nargs="+", metavar="MODE", help="'spawn', 'save FILE', 'connect ADDR' or 'off'")


def version_line() -> str:
    """``casco-robot 0.1.0 (mujoco 4.0.1, open3d 0.20.0, Python 3.11.7)``: the package's installed version
    and the two packages an upgrade of which changes the answers (docs/measurements.md, reproducibility)."""
    import platform
    from importlib import metadata

    def version(name: str) -> str:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return "not installed"

    deps = ", ".join(f"{name} {version(name)}" for name in ("mujoco", "open3d"))
    return f"casco-robot {version('casco-robot')} ({deps}, Python {platform.python_version()})"


def build_parser(commands: Mapping[str, Command]) -> argparse.ArgumentParser:
    """The ``casco-robot`` argument parser with its subcommands, each calling its entry of ``commands``
    (keys ``demo``, ``run``, ``record``, ``plan``, ``scene export``, ``config``) as ``args.func``."""
    p = argparse.ArgumentParser(
        prog="casco-robot", description="Cascade-aware soft-collision motion planning for a Franka arm."
    )
    p.add_argument("--version", action="version", version=version_line(), help="print the versions and exit")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = sub.add_parser("demo", help="the embedded default: simulated tabletop, simulated camera and robot, no network")
    d.add_argument("--seed", type=int, help="scene seed (default 3)")
    d.add_argument("--objects", type=int, help="number of movable objects (default 6)")
    d.add_argument("--save-plan", metavar="FILE", help="write the plan as JSON")
    _add_planning_flags(d)
    _add_target_flags(d)
    _add_rerun_flag(d)
    d.set_defaults(func=commands["demo"])

    r = sub.add_parser("run", help="perceive, assess, plan and execute from a camera or a recording")
    src = r.add_mutually_exclusive_group(required=True)
    src.add_argument("--camera", action="store_true", help="live RealSense camera")
    src.add_argument("--recording", metavar="DIR", help="a recording directory (offline replay)")
    r.add_argument(
        "--calibration", metavar="FILE", help="extrinsics file from `casco-robot calibrate` (needed with --camera)"
    )
    r.add_argument(
        "--robot",
        choices=["sim", "franka"],
        default=None,
        help="execution backend (default: sim with --recording; with --camera, none: plan only)",
    )
    r.add_argument("--robot-ip", help="Franka control address (with --robot franka)")
    r.add_argument(
        "--no-force-limit",
        action="store_true",
        help="with --robot franka: run without a force limit (refused by default: the planner and the robot's "
        "reflexes should share one, --force-limit N)",
    )
    r.add_argument(
        "--yes",
        action="store_true",
        help="with --robot franka: show the plan and start moving without asking (default: ask in the terminal)",
    )
    r.add_argument("--frames", type=int, default=1, help="frames fused by perception (default 1)")
    r.add_argument("--plan-only", action="store_true", help="stop after planning")
    r.add_argument("--save-plan", metavar="FILE", help="write the plan as JSON")
    _add_planning_flags(r)
    _add_target_flags(r)
    _add_rerun_flag(r)
    r.set_defaults(func=commands["run"])

    rec = sub.add_parser("record", help="record RGB-D frames to a recording directory")
    rec.add_argument("--out", required=True, help="new directory to write")
    rec.add_argument("--sim", action="store_true", help="record the demo scene through the simulated camera")
    rec.add_argument("--calibration", metavar="FILE", help="extrinsics file (camera recordings)")
    rec.add_argument("--config", help="TOML configuration file: its [camera] table (camera recordings)")
    rec.add_argument(
        "--robot-ip",
        help="Franka control address: each frame stores the arm's joints (a wrist camera's pose needs them)",
    )
    rec.add_argument("--frames", type=int, default=1, help="frames to record (default 1)")
    rec.add_argument("--seed", type=int, default=3, help="demo scene seed (with --sim; default 3, the demo's)")
    rec.add_argument("--objects", type=int, default=6, help="demo scene objects (with --sim)")
    rec.set_defaults(func=commands["record"])

    pl = sub.add_parser("plan", help="plan on a scene file and print the plan")
    pl.add_argument("scene", help="scene directory or scene.json")
    _add_planning_flags(pl)
    pl.set_defaults(func=commands["plan"])

    s = sub.add_parser("scene", help="scene file tools")
    ssub = s.add_subparsers(dest="scene_command", required=True, metavar="SUBCOMMAND")
    e = ssub.add_parser("export", help="export a scene as a MuJoCo MJCF file")
    e.add_argument("scene", help="scene directory or scene.json")
    e.add_argument("--mjcf", required=True, help="output .xml path")
    e.set_defaults(func=commands["scene export"])

    c = sub.add_parser("config", help="print the configuration sections with their defaults")
    c.set_defaults(func=commands["config"])

    for name, (_, help_text) in delegated_commands().items():
        sub.add_parser(name, help=help_text, add_help=False)  # listed in --help; parsed by its package
    return p


def delegated_commands() -> dict[str, tuple[str, str]]:
    """Subcommands whose parser lives with their package: name -> (module:function, help)."""
    return {
        "risk": ("risk.cli:risk_main", "assess and print each object's risk level and rationale"),
        "calibrate": (
            "calibration.cli:calibrate_main",
            "ChArUco hand-eye calibration; writes the extrinsics file perception reads",
        ),
        "bench": (
            "experiments.cli:bench_main",
            "the paper's evaluation (families x methods, replayed, reports) and the topic benchmarks",
        ),
    }
