"""`casco-robot calibrate`: hand-eye calibration from a directory of captured views."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from calibration.board import CharucoBoardSpec
from calibration.calibrate import CalibrationOptions, calibrate_views
from calibration.extrinsics import save_extrinsics
from calibration.handeye import METHODS, SETUPS, HandEyeOptions
from calibration.intrinsics import Intrinsics
from calibration.views import load_views
from casco_robot.errors import CascoError
from casco_robot.jsondoc import check_writable, write_json_atomic


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="casco-robot calibrate",
        description="Hand-eye calibration of a camera against the robot from ChArUco views.",
    )
    p.add_argument("--from-dir", required=True, type=Path, help="views directory (views.json + images)")
    p.add_argument(
        "--setup", required=True, choices=SETUPS, help="fixed camera (eye-to-hand) or wrist camera (eye-in-hand)"
    )
    p.add_argument("--method", default="PARK", type=str.upper, choices=METHODS, help="closed-form hand-eye solver")
    p.add_argument("--out", required=True, type=Path, help="extrinsics file to write (JSON)")
    p.add_argument(
        "--intrinsics", type=Path, help="JSON camera metadata; default: views.json's, else calibrate from the views"
    )
    p.add_argument("--board", type=Path, help="JSON board description; default: views.json's, else the default board")
    p.add_argument("--min-corners", type=int, default=8, help="fewest ChArUco corners for a view to count")
    p.add_argument(
        "--no-refine", action="store_true", help="skip the reprojection refinement of the closed-form solution"
    )
    p.add_argument("--report", type=Path, metavar="FILE", help="also write the residual report (JSON) to FILE")
    return p


def calibrate_main(argv: Sequence[str] | None = None) -> int:
    """Run calibration from a views directory; prints the report. Returns a process exit code."""
    args = build_parser().parse_args(argv)
    try:
        for out in (args.out, args.report):  # unwritable outputs fail before the solve
            if out is not None:
                check_writable(out)
        viewset = load_views(args.from_dir)
        board = viewset.board or CharucoBoardSpec()
        if args.board is not None:
            board = CharucoBoardSpec.from_dict(_read_json(args.board))
        intrinsics = viewset.intrinsics
        if args.intrinsics is not None:
            intrinsics = Intrinsics.from_metadata(_read_json(args.intrinsics))
        options = CalibrationOptions(
            min_corners=args.min_corners,
            hand_eye=HandEyeOptions(method=args.method, refine=not args.no_refine),
        )
        result = calibrate_views(viewset.views, args.setup, board=board, intrinsics=intrinsics, options=options)
        save_extrinsics(args.out, result.to_extrinsics())
        if args.report is not None:
            write_json_atomic(args.report, result.summary(), indent=2)
    except CascoError as exc:
        print(f"casco-robot calibrate: error: {exc}", file=sys.stderr)
        return 2  # bad input, as every casco-robot command (see the README's exit codes)
    print(result.report())
    print(f"wrote {args.out}")
    return 0


def _read_json(path: Path) -> dict:
    from casco_robot.textfile import read_text

    text = read_text(path, "JSON file", CascoError)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CascoError(f"{path}: cannot read JSON: {exc}") from None


if __name__ == "__main__":
    raise SystemExit(calibrate_main())
