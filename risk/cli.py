"""``casco-robot risk SCENE``: assess a scene's objects and print each one's level and rationale.

The API key is read from the environment only (CASCO_VLM_API_KEY or OPENAI_API_KEY), never
from the command line, where other users could read it in the process list.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from casco_robot.errors import CascoError
from casco_robot.scene import load_scene, save_scene
from risk.cache import AssessmentCache
from risk.estimators import DEFAULT_LEVEL, LabelTableEstimator, ManualEstimator
from risk.labels import LabelTable
from risk.levels import RiskLevel, RiskWeights
from risk.report import apply_report, format_risk_table
from risk.vlm import VLMConfig, VLMEstimator


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="casco-robot risk", description="Assess the semantic risk of every movable object of a scene.")
    p.add_argument("scene", help="scene directory (or its scene.json)")
    p.add_argument("--estimator", choices=("table", "manual", "vlm"), default="table", help="table: shipped label table (default, offline); manual: levels in the scene file; vlm: OpenAI-compatible endpoint")
    p.add_argument("--default-level", default=str(int(DEFAULT_LEVEL)), help="level for objects with no usable label/crop: 0..4 or a name (default: 2 medium)")
    p.add_argument("--labels", help="a custom label table (TOML or JSON) instead of the shipped one")
    p.add_argument("--missing", choices=("error", "default"), default="error", help="manual estimator: objects without a level are an error (default) or get the default level")
    p.add_argument("--vlm-base-url", help="endpoint root, e.g. http://127.0.0.1:11434/v1 (default: $CASCO_VLM_BASE_URL)")
    p.add_argument("--vlm-model", help="model name (default: $CASCO_VLM_MODEL)")
    p.add_argument("--vlm-timeout", type=float, help="seconds per request (default: $CASCO_VLM_TIMEOUT or 60)")
    p.add_argument("--cache", help="JSON assessment cache: read if it exists, updated after a VLM run")
    p.add_argument("--weights", default=None, help="five comma-separated weights for levels 0..4 (default 0,1,3,10,30)")
    p.add_argument("--critical-never-disturb", action="store_true", help="make every critical object a hard constraint")
    p.add_argument("--save", nargs="?", const="", default=None, metavar="PATH", help="write the assessed scene (to PATH, or over SCENE if no PATH)")
    return p


def risk_main(argv: list[str] | None = None) -> int:
    """Entry point of ``casco-robot risk``. Returns the process exit code (0 ok, 1 error)."""
    args = build_parser().parse_args(argv)
    try:
        scene = load_scene(args.scene)
        weights = RiskWeights.parse(args.weights) if args.weights else RiskWeights()
        default_level = RiskLevel.parse(args.default_level)
        cache = None
        if args.estimator == "table":
            table = LabelTable.load(args.labels) if args.labels else None
            estimator = LabelTableEstimator(table, default_level)
        elif args.estimator == "manual":
            estimator = ManualEstimator(args.missing, default_level)
        else:
            config = VLMConfig.from_env(base_url=args.vlm_base_url, model=args.vlm_model, timeout_s=args.vlm_timeout)
            cache = AssessmentCache.load(args.cache) if args.cache and Path(args.cache).is_file() else AssessmentCache()
            estimator = VLMEstimator(config, cache, default_level)
        try:
            report = estimator.assess(scene)
        finally:
            if cache is not None and args.cache and len(cache):
                cache.save(args.cache)  # keep what was paid for, even if a later object failed
        print(format_risk_table(scene, report, weights), end="")
        if args.save is not None:
            target = args.save or args.scene
            out = save_scene(apply_report(scene, report, critical_never_disturb=args.critical_never_disturb), target)
            print(f"saved assessed scene to {out}")
    except CascoError as e:
        print(f"casco-robot risk: error: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(risk_main())
