"""The Franka Panda: one URDF (example-robot-data) loaded by pinocchio for kinematics and by MuJoCo for physics.

The fingers are welded open (joint origin shifted by the opening) so both models have exactly
the seven arm joints; the reach-through-clutter task pushes with a fixed hand.
"""

from __future__ import annotations

import functools
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from casco_robot.errors import CascoError, IKError
from casco_robot.geometry import rotation_error

if TYPE_CHECKING:
    import mujoco

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
TCP_FRAME = "panda_hand_tcp"
FLANGE_FRAME = "panda_link8"
FINGER_OPENING = 0.04  # m per finger, fully open

# Franka datasheet / libfranka limits (docs/design.md, Robot).
Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
V_MAX = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
A_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
J_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])

Q_HOME = np.array([0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398])  # the SRDF's "default" state


def panda_description_dir() -> Path:
    """Folder of example-robot-data's panda_description (installed by pip under cmeel.prefix/share)."""
    for entry in sys.path:
        d = Path(entry) / "cmeel.prefix" / "share" / "example-robot-data" / "robots" / "panda_description"
        if (d / "urdf" / "panda.urdf").is_file():
            return d
    raise CascoError(
        "example-robot-data is not installed: no panda_description found on sys.path (pip install example-robot-data)"
    )


@functools.lru_cache(maxsize=2)
def panda_urdf(for_mujoco: bool = False) -> str:
    """The Panda URDF with absolute mesh paths and welded-open fingers; optionally with MuJoCo compiler hints."""
    d = panda_description_dir()
    root = ET.fromstring((d / "urdf" / "panda.urdf").read_text())
    for link in root.iter("link"):  # visuals are .dae, which MuJoCo cannot read; collision STLs stay
        for vis in list(link.findall("visual")):
            link.remove(vis)
    for joint in root.iter("joint"):
        name = joint.get("name", "")
        if name.startswith("panda_finger_joint"):
            axis_el, origin = joint.find("axis"), joint.find("origin")
            axis_xyz = None if axis_el is None else axis_el.get("xyz")
            origin_xyz = None if origin is None else origin.get("xyz")
            if origin is None or axis_xyz is None or origin_xyz is None:
                raise CascoError(f"the Panda URDF's {name} has no axis or origin xyz; cannot weld the finger open")
            axis = np.array([float(v) for v in axis_xyz.split()])
            xyz = np.array([float(v) for v in origin_xyz.split()]) + FINGER_OPENING * axis
            origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
            joint.set("type", "fixed")
            for tag in ("limit", "mimic", "axis", "dynamics", "safety_controller"):
                for el in joint.findall(tag):
                    joint.remove(el)
    if for_mujoco:
        hint = ET.SubElement(root, "mujoco")
        ET.SubElement(hint, "compiler", {"discardvisual": "true", "fusestatic": "false", "strippath": "false"})
    text = ET.tostring(root, encoding="unicode")
    return text.replace("package://example-robot-data/robots/panda_description/", str(d) + "/")


@functools.lru_cache(maxsize=1)
def panda_srdf() -> str:
    """The Panda's SRDF text (self-collision pairs to ignore) from example-robot-data."""
    return (panda_description_dir() / "srdf" / "panda.srdf").read_text()


@dataclass
class IKOptions:
    """Damped least-squares IK. Tolerances are on the final pose; several seeds are tried in order."""

    position_tol: float = 1e-4  # m
    rotation_tol: float = 1e-3  # rad
    damping: float = 1e-3
    max_iterations: int = 300
    seeds: int = 24  # random restarts after the given seeds
    step_max: float = 0.3  # rad per iteration, keeps the linearisation honest
    check_self_collision: bool = True
    rng_seed: int = 0


class Robot:
    """Pinocchio model of the Panda arm: forward kinematics, Jacobians, IK, self-collision.

    Joint vectors are the seven arm joints in order. Poses are in the robot base frame; the
    world builder places the base in the world with the scene's ``robot_base``.
    """

    def __init__(self) -> None:
        import pinocchio as pin

        self._pin = pin
        urdf = panda_urdf(False)
        self.model = pin.buildModelFromXML(urdf)
        self.data = self.model.createData()
        if self.model.nq != 7:
            raise CascoError(f"expected 7 arm joints in the Panda model, got nq={self.model.nq}")
        self.geom_model = pin.buildGeomFromUrdfString(self.model, urdf, pin.GeometryType.COLLISION)
        self.geom_model.addAllCollisionPairs()
        pin.removeCollisionPairsFromXML(self.model, self.geom_model, panda_srdf())
        self._drop_same_joint_pairs()
        self.geom_data = pin.GeometryData(self.geom_model)
        self.tcp_id = self.model.getFrameId(TCP_FRAME)
        self.flange_id = self.model.getFrameId(FLANGE_FRAME)
        self.q_min, self.q_max = Q_MIN.copy(), Q_MAX.copy()

    def _drop_same_joint_pairs(self) -> None:
        """Geometries rigidly attached to one joint (hand, fingers and link7) cannot collide with each other."""
        gm = self.geom_model
        keep = []
        for cp in gm.collisionPairs:
            a, b = gm.geometryObjects[cp.first], gm.geometryObjects[cp.second]
            if a.parentJoint != b.parentJoint:
                keep.append(cp)
        gm.removeAllCollisionPairs()
        for cp in keep:
            gm.addCollisionPair(cp)

    # ------------------------------------------------------------------ kinematics

    def frame_pose(self, q: np.ndarray, frame: str = TCP_FRAME) -> np.ndarray:
        """4x4 pose of ``frame`` in the base frame."""
        pin = self._pin
        fid = self.model.getFrameId(frame)
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[fid].homogeneous.copy()

    def fk(self, q: np.ndarray) -> np.ndarray:
        """TCP pose (4x4) in the base frame."""
        return self.frame_pose(q, TCP_FRAME)

    def flange_pose(self, q: np.ndarray) -> np.ndarray:
        """4x4 world pose of the flange at configuration q."""
        return self.frame_pose(q, FLANGE_FRAME)

    def jacobian(self, q: np.ndarray, frame: str = TCP_FRAME) -> np.ndarray:
        """6x7 frame Jacobian (linear; angular) in the base-aligned frame at the frame origin."""
        pin = self._pin
        fid = self.model.getFrameId(frame)
        q = np.asarray(q, dtype=float)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).copy()

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> bool:
        """True if q lies within the joint limits shrunk by ``margin`` (rad)."""
        q = np.asarray(q)
        return bool(np.all(q >= self.q_min + margin) and np.all(q <= self.q_max - margin))

    def self_collision(self, q: np.ndarray) -> bool:
        """True if any SRDF-enabled pair of links collides at ``q``."""
        pin = self._pin
        return bool(
            pin.computeCollisions(
                self.model, self.data, self.geom_model, self.geom_data, np.asarray(q, dtype=float), True
            )
        )

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration drawn uniformly within the joint limits."""
        return rng.uniform(self.q_min, self.q_max)

    # ------------------------------------------------------------------ inverse kinematics

    def ik(
        self,
        target: np.ndarray,
        seeds: list[np.ndarray] | None = None,
        options: IKOptions | None = None,
        accept: Callable[[np.ndarray], bool] | None = None,
    ) -> np.ndarray:
        """Joint configuration whose TCP reaches ``target`` (4x4, base frame), within limits.

        Tries the given seeds, then random ones. ``accept(q) -> bool`` can veto solutions
        (collision with statics, say). Raises IKError with the best residual reached when no
        seed converges, so an unreachable pose never comes back as a wrong configuration.
        """
        for q in self.ik_solutions(target, seeds, options, accept, max_solutions=1):
            return q
        raise IKError(self._last_ik_failure)

    def ik_solutions(
        self,
        target: np.ndarray,
        seeds: Sequence[ArrayLike] | None = None,
        options: IKOptions | None = None,
        accept: Callable[[np.ndarray], bool] | None = None,
        max_solutions: int = 8,
    ) -> Iterator[np.ndarray]:
        """Distinct IK solutions (generator), one per converging seed."""
        pin = self._pin
        opt = options or IKOptions()
        rng = np.random.default_rng(opt.rng_seed)
        target = np.asarray(target, dtype=float)
        oMdes = pin.SE3(target[:3, :3], target[:3, 3])
        seed_list = [np.asarray(s, dtype=float) for s in (seeds or [])] + [Q_HOME.copy()]
        seed_list += [self.random_configuration(rng) for _ in range(opt.seeds)]
        best = (np.inf, np.inf)
        found: list[np.ndarray] = []
        rejected = 0
        for q0 in seed_list:
            q = np.clip(q0, self.q_min, self.q_max)
            for _ in range(opt.max_iterations):
                pin.framesForwardKinematics(self.model, self.data, q)
                err6 = pin.log6(self.data.oMf[self.tcp_id].actInv(oMdes)).vector  # error in the TCP frame
                if (
                    np.linalg.norm(err6[:3]) < opt.position_tol * 0.5
                    and np.linalg.norm(err6[3:]) < opt.rotation_tol * 0.5
                ):
                    break
                J = pin.computeFrameJacobian(self.model, self.data, q, self.tcp_id, pin.ReferenceFrame.LOCAL)
                Jlog = pin.Jlog6(self.data.oMf[self.tcp_id].actInv(oMdes))
                Je = -Jlog @ J
                dq = -Je.T @ np.linalg.solve(Je @ Je.T + opt.damping * np.eye(6), err6)
                n = np.linalg.norm(dq)
                if n > opt.step_max:
                    dq *= opt.step_max / n
                q = np.clip(q + dq, self.q_min, self.q_max)
            T = self.fk(q)
            pe = float(np.linalg.norm(T[:3, 3] - target[:3, 3]))
            re = rotation_error(target[:3, :3], T[:3, :3])
            if pe < best[0]:
                best = (pe, re)
            if pe > opt.position_tol or re > opt.rotation_tol:
                continue
            if (opt.check_self_collision and self.self_collision(q)) or (accept is not None and not accept(q)):
                rejected += 1
                continue
            if any(np.linalg.norm(q - f) < 1e-3 for f in found):
                continue
            found.append(q)
            yield q
            if len(found) >= max_solutions:
                return
        self._last_ik_failure = (
            f"no IK solution within {opt.position_tol * 1e3:.2g} mm / {opt.rotation_tol:.2g} rad for target position "
            f"{np.round(target[:3, 3], 4).tolist()} after {len(seed_list)} seeds "
            f"(best residual {best[0] * 1e3:.1f} mm, {np.degrees(best[1]):.2f} deg; {rejected} solutions rejected by collision)"
        )


@functools.lru_cache(maxsize=1)
def default_robot() -> Robot:
    """A Robot with the default Panda model."""
    return Robot()


def mujoco_robot_spec() -> mujoco.MjSpec:
    """MuJoCo spec of the Panda from the same URDF: position actuators with the Panda's torque limits, gravity compensated."""
    import mujoco

    spec = mujoco.MjSpec.from_string(panda_urdf(True))
    for body in spec.bodies:
        if body.name.startswith("panda_"):
            body.gravcomp = 1.0
    kp = np.array([4500.0, 4500.0, 3500.0, 3500.0, 2000.0, 2000.0, 2000.0])
    kv = 2.0 * np.sqrt(
        kp * np.array([0.5, 0.5, 0.3, 0.3, 0.05, 0.05, 0.05])
    )  # ~critical damping at typical link inertia
    for i, name in enumerate(ARM_JOINTS):
        j = spec.joint(name)
        j.armature = 0.1
        j.damping = [1.0, 0.0, 0.0]
        act = spec.add_actuator()
        act.name = f"{name}_position"
        act.target = name
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
        act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
        act.gainprm[0] = kp[i]
        act.biasprm[0:3] = [0.0, -kp[i], -kv[i]]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-TAU_MAX[i], TAU_MAX[i]]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [Q_MIN[i], Q_MAX[i]]
    tcp = spec.body(TCP_FRAME)
    site = tcp.add_site()
    site.name = "tcp"
    return spec
