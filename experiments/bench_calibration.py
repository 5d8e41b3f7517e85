"""Calibration accuracy and timing benchmark (see calibration/bench.py)."""

from calibration.bench import main

if __name__ == "__main__":
    raise SystemExit(main())
