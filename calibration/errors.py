"""Errors of the calibration package; all subclass casco_robot.errors.CascoError."""

from __future__ import annotations

from casco_robot.errors import CascoError


class CalibrationError(CascoError):
    """Calibration cannot give a trustworthy answer (too few usable views, degenerate motions, bad views)."""


class CalibrationFormatError(CalibrationError):
    """An extrinsics file or a captured-views directory is malformed. Names the file and the field."""

    def __init__(self, file: str, field: str, problem: str) -> None:
        self.file = str(file)
        self.field = field
        self.problem = problem
        super().__init__(f"{self.file}: field '{field}': {problem}")
