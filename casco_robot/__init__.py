"""casco-robot: cascade-aware soft-collision motion planning for a Franka arm.

This package is the shared model every other package stands on; it imports none of them. The
app that drives them all, the pipeline and the ``casco-robot`` command, is :mod:`casco_app`.
The names a user needs, importable from here (``from casco_robot import Scene, MovableObject``);
each is imported from its module on first use, so ``import casco_robot`` stays cheap.

- :mod:`casco_robot.scene`: ``Scene``, ``StaticObstacle``, ``MovableObject``, ``Shape``,
  ``Pose``, ``Goal``, ``Workspace``, ``Arrangement``, ``load_scene`` / ``save_scene``.
- :mod:`casco_robot.robot`: ``Robot`` (pinocchio kinematics, IK), ``default_robot``, ``Q_HOME``,
  the Panda's limits ``Q_MIN``, ``Q_MAX``, ``V_MAX``, ``A_MAX``, ``J_MAX``.
- :mod:`casco_robot.world`: ``World`` (the MuJoCo model of a scene), ``PhysicsOptions``, ``build_spec``.
- :mod:`casco_robot.timing`: ``time_edge`` (the one Ruckig time law of an edge), ``EdgeTrajectory``.
- :mod:`casco_robot.rerun_log`: ``RerunLog``, ``RerunTarget``, ``read_rrd_entities`` (docs/rerun.md).
- :mod:`casco_robot.scenarios`: the seeded scene families ``tabletop``, ``tabletop_instance``,
  ``shelf_instance``; :mod:`casco_robot.instances`: ``benchmark_instance(family, i)``, the i-th
  verified benchmark instance (``casco_robot/instances.json``).
- :mod:`casco_robot.objectsets`: object sets as bitmasks (bit i = object i in scene order):
  ``bits``, ``mask_of``, ``names_of``, ``pay_once_risk``.
- :mod:`casco_robot.errors`: ``CascoError`` (base of every error the project raises),
  ``SceneFormatError``, ``ConfigError``, ``IKError``, ``TrajectoryError``.

Conventions: lengths in m, angles in rad, masses in kg, times in s. Poses are (position,
unit quaternion (w, x, y, z)) in the world frame, z up; the robot base sits at
``Scene.robot_base`` (identity in the shipped scenes); shapes are given in their body's frame.
Joint configurations are the Panda's 7 arm joints in rad.

Importing the package limits NumPy's BLAS to one thread (unless ``OPENBLAS_NUM_THREADS``,
``OMP_NUM_THREADS`` or ``MKL_NUM_THREADS`` is set): its products are small and its processes fill
the cores, where BLAS helper threads only wait (:mod:`casco_robot.blas`).
"""

__version__ = "0.1.0"

from casco_robot.blas import one_blas_thread as _one_blas_thread
from casco_robot.lazy import lazy_exports

_one_blas_thread()  # every process that plans: the CLI, benchmark and roadmap workers, Ray tasks, examples, tests

_EXPORTS = {
    "bits": "casco_robot.objectsets",
    "mask_of": "casco_robot.objectsets",
    "names_of": "casco_robot.objectsets",
    "pay_once_risk": "casco_robot.objectsets",
    "Scene": "casco_robot.scene",
    "StaticObstacle": "casco_robot.scene",
    "MovableObject": "casco_robot.scene",
    "Shape": "casco_robot.scene",
    "Pose": "casco_robot.scene",
    "Goal": "casco_robot.scene",
    "Workspace": "casco_robot.scene",
    "Arrangement": "casco_robot.scene",
    "load_scene": "casco_robot.scene_file",
    "save_scene": "casco_robot.scene_file",
    "Robot": "casco_robot.robot",
    "IKOptions": "casco_robot.robot",
    "default_robot": "casco_robot.robot",
    "Q_HOME": "casco_robot.robot",
    "Q_MIN": "casco_robot.robot",
    "Q_MAX": "casco_robot.robot",
    "V_MAX": "casco_robot.robot",
    "A_MAX": "casco_robot.robot",
    "J_MAX": "casco_robot.robot",
    "World": "casco_robot.world",
    "PhysicsOptions": "casco_robot.world",
    "build_spec": "casco_robot.world",
    "time_edge": "casco_robot.timing",
    "EdgeTrajectory": "casco_robot.timing",
    "RerunLog": "casco_robot.rerun_log",
    "RerunTarget": "casco_robot.rerun_log",
    "read_rrd_entities": "casco_robot.rerun_log",
    "tabletop": "casco_robot.scenarios",
    "tabletop_instance": "casco_robot.scenarios",
    "shelf_instance": "casco_robot.scenarios",
    "benchmark_instance": "casco_robot.instances",
    "CascoError": "casco_robot.errors",
    "SceneFormatError": "casco_robot.errors",
    "ConfigError": "casco_robot.errors",
    "IKError": "casco_robot.errors",
    "TrajectoryError": "casco_robot.errors",
}
__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
