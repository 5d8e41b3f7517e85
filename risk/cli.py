"""``casco-robot risk SCENE``: assess a scene's objects and print each one's level and rationale.

The API key is read from the environment only (CASCO_VLM_API_KEY or OPENAI_API_KEY), never
from the command line, where other users could read it in the process list.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from casco_robot.errors import CascoError
from casco_robot.jsondoc import check_writable, check_writable_dir
from casco_robot.scene_file import load_scene, save_scene
from risk.cache import AssessmentCache
from risk.estimators import DEFAULT_LEVEL, FallbackChain, LabelTableEstimator, ManualEstimator
from risk.labels import LabelTable
from risk.levels import RiskLevel, RiskWeights
from risk.report import RiskEstimator, apply_report, format_risk_table
from risk.vlm import VLMConfig, VLMEstimator

ESTIMATORS = ("table", "manual", "vlm")


def _estimator_list(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in ESTIMATORS]
    if not names or bad or len(set(names)) != len(names):
        raise argparse.ArgumentTypeError(
            f"invalid estimator {text!r}; choose from {', '.join(ESTIMATORS)} or a comma-separated chain of distinct ones"
        )
    return names


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="casco-robot risk", description="Assess the semantic risk of every movable object of a scene."
    )
    p.add_argument("scene", help="scene directory (or its scene.json)")
    p.add_argument(
        "--estimator",
        type=_estimator_list,
        default=["table"],
        help="table: shipped label table (default, offline); manual: levels in the scene file; vlm: OpenAI-compatible endpoint; "
        "a comma-separated chain such as manual,table or table,vlm asks each next estimator only about the previous one's fallbacks",
    )
    p.add_argument(
        "--default-level",
        default=str(int(DEFAULT_LEVEL)),
        help="level for objects with no usable label/crop: 0..4 or a name (default: 2 medium)",
    )
    p.add_argument("--labels", help="a custom label table (TOML or JSON) instead of the shipped one")
    p.add_argument(
        "--missing",
        choices=("error", "default"),
        default="error",
        help="manual estimator: objects without a level are an error (default) or get the default level",
    )
    p.add_argument(
        "--vlm-base-url", help="endpoint root, e.g. http://127.0.0.1:11434/v1 (default: $CASCO_VLM_BASE_URL)"
    )
    p.add_argument("--vlm-model", help="model name (default: $CASCO_VLM_MODEL)")
    p.add_argument("--vlm-timeout", type=float, help="seconds per request (default: $CASCO_VLM_TIMEOUT or 60)")
    p.add_argument(
        "--vlm-text-only",
        action="store_true",
        default=None,
        help="the model reads text only: send the label and scene context, no crop (default: $CASCO_VLM_IMAGES=0)",
    )
    p.add_argument("--cache", help="JSON assessment cache: read if it exists, updated after a VLM run")
    p.add_argument("--weights", default=None, help="five comma-separated weights for levels 0..4 (default 0,1,3,10,30)")
    p.add_argument("--critical-never-disturb", action="store_true", help="make every critical object a hard constraint")
    p.add_argument(
        "--save",
        nargs="?",
        const="",
        default=None,
        metavar="PATH",
        help="write the assessed scene (to PATH, or over SCENE if no PATH)",
    )
    return p


def risk_main(argv: list[str] | None = None) -> int:
    """Entry point of ``casco-robot risk``. Returns the process exit code (0 ok, 2 bad input)."""
    args = build_parser().parse_args(argv)
    try:
        if args.save is not None:  # an unwritable destination fails now, not after paid VLM requests
            check_writable_dir(Path(args.save or args.scene).resolve().parent)
        if args.cache:
            check_writable(args.cache)
        scene = load_scene(args.scene)
        weights = RiskWeights.parse(args.weights) if args.weights else RiskWeights()
        default_level = RiskLevel.parse(args.default_level)
        cache = None
        chain: list[RiskEstimator] = []
        for k, kind in enumerate(args.estimator):
            last = k == len(args.estimator) - 1
            if kind == "table":
                table = LabelTable.load(args.labels) if args.labels else None
                chain.append(LabelTableEstimator(table, default_level))
            elif kind == "manual":
                chain.append(ManualEstimator(args.missing if last else "default", default_level))
            else:
                config = VLMConfig.from_env(
                    base_url=args.vlm_base_url,
                    model=args.vlm_model,
                    timeout_s=args.vlm_timeout,
                    images=False if args.vlm_text_only else None,
                )
                cache = (
                    AssessmentCache.load(args.cache) if args.cache and Path(args.cache).is_file() else AssessmentCache()
                )
                chain.append(VLMEstimator(config, cache, default_level))
        estimator = chain[0] if len(chain) == 1 else FallbackChain(chain)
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
        return 2  # bad input, as every casco-robot command (see the README's exit codes)
    return 0


if __name__ == "__main__":
    sys.exit(risk_main())
