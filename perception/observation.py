"""What one camera observation after an edge reports: the tracked arrangement and what happened to
each object (tracked, occluded, vanished, fell) or appeared unexplained. The tracker
(:mod:`perception.tracking`) produces it; the executor reads ``lost`` and ``events`` from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from casco_robot.scene import Arrangement


@dataclass
class TrackedObject:
    name: str
    status: str  # "tracked" | "occluded" | "vanished" | "fell"
    n_points: int  # voxels assigned on the last stage
    rmse: float  # m, ICP inlier RMSE on the last stage (nan when not registered)


@dataclass
class Appeared:
    centroid: tuple[float, float, float]
    n_voxels: int


@dataclass
class Observation:
    """One camera observation: the tracked arrangement (scene order) and what happened to each object."""

    arrangement: Arrangement
    objects: list[TrackedObject]
    appeared: list[Appeared]
    timestamp: float  # of the frame it came from
    seconds: float  # wall time of the estimate (frame capture excluded)
    phases: dict[str, float] = field(default_factory=dict)  # wall s per step: points, register, search, status

    @property
    def lost(self) -> int:
        """Bitmask (scene order) of the objects that vanished or fell."""
        return sum(1 << i for i, o in enumerate(self.objects) if o.status in ("vanished", "fell"))

    @property
    def vanished(self) -> int:
        """Bitmask of the lost objects with no observed pose (their pose is the prior's: a ghost)."""
        return sum(1 << i for i, o in enumerate(self.objects) if o.status == "vanished")

    def events(self) -> list[str]:
        out = [f"{o.name} {o.status}" for o in self.objects if o.status in ("vanished", "fell")]
        out += [
            f"unknown object appeared at ({a.centroid[0]:.3f}, {a.centroid[1]:.3f}, {a.centroid[2]:.3f}), {a.n_voxels} voxels"
            for a in self.appeared
        ]
        return out
