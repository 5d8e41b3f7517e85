"""Exception hierarchy: every error names what was wrong and, where it helps, what would be valid."""

from __future__ import annotations

import os


class CascoError(Exception):
    """Base class of every error casco-robot raises on purpose."""


class SceneFormatError(CascoError):
    """A scene file is malformed. Names the file and the field (a JSON path such as ``objects[2].pose.quaternion``)."""

    def __init__(self, file: str | os.PathLike, field: str, problem: str) -> None:
        self.file = str(file)
        self.field = field
        self.problem = problem
        super().__init__(f"{self.file}: field '{field}': {problem}")


class IKError(CascoError):
    """No joint configuration reaches the requested pose within tolerance (within joint limits, collision-free)."""


class TrajectoryError(CascoError):
    """A trajectory cannot be timed or would violate the robot's limits."""


class ConfigError(CascoError):
    """A configuration value is missing or out of range."""


class OutputError(CascoError):
    """An output file or folder cannot be written (read-only folder, a parent that is a file, disk full)."""


class ImplausibleSceneError(CascoError):
    """A scene cannot exist physically (bodies overlap beyond tolerance). Names the bodies and the depth."""
