"""World builder: Scene -> MuJoCo model (robot, fixed statics, free movable objects) with id maps.

Collision filtering (contype/conaffinity bits): robot links do not collide with each other
(the roadmap already keeps the arm free of self-collision, and MuJoCo's convex hulls of the
link meshes overlap at the joints), statics do not collide with statics; every other pair does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from casco_robot.geometry import normalize_quaternion
from casco_robot.robot import ARM_JOINTS, mujoco_robot_spec
from casco_robot.scene import Arrangement, Scene, Shape

if TYPE_CHECKING:
    import mujoco

ROBOT_BITS = (2, 1)  # contype, conaffinity
STATIC_BITS = (1, 2)
OBJECT_BITS = (1, 3)


# Rolling and torsional resistance per object category, as MuJoCo's contact lengths (m): rolling
# torque = rolling * normal force, spin torque = torsional * normal force. Rolling values are the
# lever arms of rolling friction of the engineering handbooks (Lust CDA3000 Engineering Guide
# Table 7.22, NORD drive calculator: steel on steel 0.5 mm, wood on steel 1.2 mm, plastic on steel
# 2.0 mm): a rigid glass, metal or ceramic body on a wooden or laminate table is the "wood on steel"
# pair, a plastic bottle the "plastic" one; cardboard, sponge and paper deform more. Torsional
# values are mu * a * 2/3 of a contact patch of radius a = 5 mm spinning under Coulomb friction
# (a rigid rim on a table; a soft sponge has a wider patch). With elliptic cones and impratio 10 a
# rolling can then stops where Coulomb rolling resistance says (d = v0^2 (1 + I/mr^2) r / (2 b g));
# MuJoCo's default soft pyramidal cone lets it roll on with an exponential tail instead.
# Measured: docs/transition.md, "Rolling and torsional resistance".
RESISTANCE_PRIORS: dict[str, tuple[float, float]] = {  # label -> (rolling m, torsional m)
    "soda can": (0.0012, 0.0017),
    "glass bottle": (0.0012, 0.0013),
    "wine glass": (0.0012, 0.0013),
    "mug": (0.0012, 0.002),
    "bowl": (0.0012, 0.002),
    "plastic bottle": (0.002, 0.0017),
    "book": (0.003, 0.0017),
    "cardboard box": (0.003, 0.002),
    "sponge": (0.005, 0.006),
}
DEFAULT_RESISTANCE = (0.0012, 0.0017)  # an unknown label: a rigid body on a wooden table


def resistance_of(label: str) -> tuple[float, float]:
    """(rolling, torsional) contact lengths (m) of an object category (``RESISTANCE_PRIORS``)."""
    return RESISTANCE_PRIORS.get(label, DEFAULT_RESISTANCE)


@dataclass
class PhysicsOptions:
    """Simulation settings of the world model."""

    timestep: float = 0.002  # s
    integrator: str = "implicitfast"
    # None: per category from RESISTANCE_PRIORS; a number overrides every object's value
    torsional_friction: float | None = None
    rolling_friction: float | None = None
    noslip_iterations: int = 0
    # Elliptic cones with impratio 10 make friction, torsional and rolling resistance act like dry
    # (Coulomb) friction: a toppled can stops instead of rolling on with a soft constraint's creep.
    cone: str = "elliptic"  # friction cone: "pyramidal" or "elliptic"
    impratio: float = 10.0  # friction-to-normal impedance ratio (> 1 with elliptic cones: less slip)
    # MuJoCo 4 island sleeping (mjENBL_SLEEP); measured in docs/transition.md, "Making the settle phase cheap"
    sleep: bool = False
    sleep_tolerance: float = 1e-3  # velocity below which a tree may fall asleep


class World:
    """A compiled MuJoCo model of a Scene and the maps between scene entities and MuJoCo ids.

    Attributes that hot loops use are plain numpy arrays: ``object_qpos_adr`` (m,) start of each
    object's free-joint qpos, ``object_dof_adr`` (m,), ``geom_object`` (ngeom,) object index of a
    geom or -1, ``geom_is_robot`` (ngeom,) bool, ``arm_qpos_adr``/``arm_dof_adr`` (7,).
    """

    def __init__(self, scene: Scene, options: PhysicsOptions | None = None) -> None:
        import mujoco

        self.scene = scene
        self.options = options or PhysicsOptions()
        self.spec = build_spec(scene, self.options)
        self.model = self.spec.compile()
        m = self.model
        self.object_body = np.array([m.body(f"obj:{o.name}").id for o in scene.objects], dtype=int)
        self.object_qpos_adr = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in self.object_body], dtype=int)
        self.object_dof_adr = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in self.object_body], dtype=int)
        self.arm_qpos_adr = np.array([m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS], dtype=int)
        self.arm_dof_adr = np.array([m.jnt_dofadr[m.joint(j).id] for j in ARM_JOINTS], dtype=int)
        self.arm_actuators = np.array([m.actuator(f"{j}_position").id for j in ARM_JOINTS], dtype=int)
        robot_bodies = {i for i in range(m.nbody) if m.body(i).name.startswith("panda_")}
        self.geom_is_robot = np.array([m.geom_bodyid[g] in robot_bodies for g in range(m.ngeom)])
        body_object = np.full(m.nbody, -1, dtype=int)
        body_object[self.object_body] = np.arange(len(scene.objects))
        self.geom_object = body_object[m.geom_bodyid]
        self.geom_is_static = ~self.geom_is_robot & (self.geom_object < 0)
        self.tcp_site = m.site("tcp").id
        self._mujoco = mujoco

    @property
    def num_objects(self) -> int:
        """Number of movable objects."""
        return len(self.scene.objects)

    def make_data(self) -> mujoco.MjData:
        """New MjData at the scene's start configuration and arrangement."""
        d = self._mujoco.MjData(self.model)
        self.reset(d, np.asarray(self.scene.q_start), self.scene.arrangement())
        return d

    def reset(self, data: mujoco.MjData, q_arm: np.ndarray, arrangement: Arrangement) -> None:
        """Robot at rest at ``q_arm`` (actuators holding it), objects at rest at ``arrangement``."""
        mujoco = self._mujoco
        mujoco.mj_resetData(self.model, data)
        data.qpos[self.arm_qpos_adr] = q_arm
        data.ctrl[self.arm_actuators] = q_arm
        self.set_arrangement(data, arrangement)
        mujoco.mj_forward(self.model, data)

    def set_arrangement(self, data: mujoco.MjData, arrangement: Arrangement) -> None:
        """Put the objects at ``arrangement``, at rest."""
        if len(arrangement) != self.num_objects:
            raise ValueError(f"arrangement has {len(arrangement)} poses, world has {self.num_objects} objects")
        for i, adr in enumerate(self.object_qpos_adr):
            data.qpos[adr : adr + 3] = arrangement.positions[i]
            data.qpos[adr + 3 : adr + 7] = arrangement.quaternions[i]
            data.qvel[self.object_dof_adr[i] : self.object_dof_adr[i] + 6] = 0.0

    def object_positions(self, data: mujoco.MjData) -> np.ndarray:
        """(m, 3) object positions in ``data`` (world frame)."""
        return data.qpos[self.object_qpos_adr[:, None] + np.arange(3)]

    def object_quaternions(self, data: mujoco.MjData) -> np.ndarray:
        """(m, 4) object quaternions (w, x, y, z) in ``data``, as MuJoCo holds them."""
        return data.qpos[self.object_qpos_adr[:, None] + 3 + np.arange(4)]

    def get_arrangement(self, data: mujoco.MjData) -> Arrangement:
        """The objects' poses in ``data`` as an Arrangement (quaternions normalised)."""
        return Arrangement(self.object_positions(data), normalize_quaternion(self.object_quaternions(data)))

    def arm_q(self, data: mujoco.MjData) -> np.ndarray:
        """A copy of the arm's 7 joint positions in ``data``."""
        return data.qpos[self.arm_qpos_adr].copy()

    def tcp_position(self, data: mujoco.MjData) -> np.ndarray:
        """A copy of the tool centre point's world position in ``data``."""
        return data.site_xpos[self.tcp_site].copy()


def _add_shape_geom(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    shape: Shape,
    name: str,
    rgba: tuple[float, float, float, float],
    friction: float,
    bits: tuple[int, int],
    resistance: tuple[float, float],
    mass: float | None = None,
) -> mujoco.MjsGeom:
    """Add ``shape`` to ``body`` as a geom; ``resistance`` is (torsional, rolling), MuJoCo's order after sliding."""
    import mujoco

    g = body.add_geom()
    g.name = name
    g.pos = list(shape.pose.position)
    g.quat = list(shape.pose.quaternion)
    if shape.kind == "box":
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.size = list(shape.size)
    elif shape.kind == "cylinder":
        g.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        g.size = [shape.size[0], shape.size[1], 0.0]
    elif shape.kind == "sphere":
        g.type = mujoco.mjtGeom.mjGEOM_SPHERE
        g.size = [shape.size[0], 0.0, 0.0]
    else:
        mesh = spec.add_mesh()
        mesh.name = f"mesh:{name}"
        mesh.uservert = np.asarray(shape.vertices, dtype=np.float32).ravel().tolist()
        mesh.userface = np.asarray(shape.faces, dtype=np.int32).ravel().tolist()
        g.type = mujoco.mjtGeom.mjGEOM_MESH
        g.meshname = mesh.name
    g.rgba = list(rgba)
    g.friction = [friction, *resistance]
    g.contype, g.conaffinity = bits
    if mass is not None:
        g.mass = mass
    return g


def build_spec(scene: Scene, options: PhysicsOptions | None = None) -> mujoco.MjSpec:
    """The MjSpec of ``scene``: the Panda at ``robot_base``, statics welded to the world, objects on free joints."""
    import mujoco

    opt = options or PhysicsOptions()
    spec = mujoco_robot_spec()
    spec.modelname = f"casco-{scene.name}"
    spec.option.timestep = opt.timestep
    spec.option.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{opt.integrator.upper()}")
    spec.option.noslip_iterations = opt.noslip_iterations
    spec.option.cone = getattr(mujoco.mjtCone, f"mjCONE_{opt.cone.upper()}")
    spec.option.impratio = opt.impratio
    if opt.sleep:
        spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        spec.option.sleep_tolerance = opt.sleep_tolerance
    base = spec.body("panda_link0")
    base.pos = list(scene.robot_base.position)
    base.quat = list(scene.robot_base.quaternion)
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = ROBOT_BITS
    world = spec.worldbody
    light = world.add_light()
    light.pos = [0.0, 0.0, 3.0]
    light.dir = [0.0, 0.0, -1.0]
    for st in scene.statics:
        body = world.add_body()
        body.name = f"static:{st.name}"
        body.pos = list(st.pose.position)
        body.quat = list(st.pose.quaternion)
        for k, shape in enumerate(st.shapes):
            # zero resistance on statics: MuJoCo takes the larger of two geoms' values, so the object's category decides
            _add_shape_geom(spec, body, shape, f"static:{st.name}:{k}", st.rgba, st.friction, STATIC_BITS, (0.0, 0.0))
    for obj in scene.objects:
        body = world.add_body()
        body.name = f"obj:{obj.name}"
        body.pos = list(obj.pose.position)
        body.quat = list(obj.pose.quaternion)
        body.add_freejoint().name = f"obj:{obj.name}"
        rolling, torsional = resistance_of(obj.label)
        resistance = (
            opt.torsional_friction if opt.torsional_friction is not None else torsional,
            opt.rolling_friction if opt.rolling_friction is not None else rolling,
        )
        vols = np.array([s.volume() for s in obj.shapes])
        masses = obj.mass * vols / vols.sum()
        for k, shape in enumerate(obj.shapes):
            g = _add_shape_geom(
                spec,
                body,
                shape,
                f"obj:{obj.name}:{k}",
                obj.rgba,
                obj.friction,
                OBJECT_BITS,
                resistance,
                mass=float(masses[k]),
            )
            g.condim = 6  # every contact of an object gets torsional and rolling friction (condim 3 ignores them)
    return spec
