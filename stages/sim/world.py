"""One simulated scene: table, (raised) robot, one placed articulated object, cameras.

The world is the only place that puts robot, object and sensors together; a robot knows
nothing of tasks and an object nothing of robots. Every pose it takes or returns is in the robot
base frame (see :mod:`stages.sim.layout`).

Example::

    from stages.sim.objects import get_instance
    with World("laptop", get_instance("laptop", "train", 3)) as world:
        world.place_object(*world.instance.sample_placement(rng))
        points, labels = world.cloud(rl_camera("laptop"))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stages.core.errors import SimulationError
from stages.sim.bullet import p
from stages.sim.cameras import Camera
from stages.sim.layout import ROBOT_BASE_POS, TABLE_HALF_SIZE_M, PointLabel, check_task
from stages.sim.objects import ObjectInstance, spawn
from stages.sim.pointcloud import CloudSensor, render_cloud
from stages.sim.robots.xarm_allegro import JOINT_LOWER, JOINT_UPPER, Robot

TABLE_THICKNESS_M = 0.05
PEDESTAL_HALF_XY_M = 0.12

# A DexArt-like fixed start: palm 0.49 m in front of the base, facing down, hand open.
HOME_ARM_QPOS = (0.0, 0.2, -1.0, 0.0, 0.8, 0.0)
HOME_QPOS = np.clip(np.array([*HOME_ARM_QPOS, *([0.0] * 16)]), JOINT_LOWER, JOINT_UPPER)
# Arm folded up and back (palm 0.15 m in front of the base, 0.44 m up): out of the object's way
# while the initial camera looks at it, as before the robot reaches in.
RETRACTED_ARM_QPOS = (0.0, -1.5, -0.5, 0.0, 1.5, 0.0)
RETRACTED_QPOS = np.clip(np.array([*RETRACTED_ARM_QPOS, *([0.0] * 16)]), JOINT_LOWER, JOINT_UPPER)


@dataclass(frozen=True)
class PhysicsConfig:
    """pybullet settings (reference/pybullet-physics.md measured these to work for all tasks)."""

    time_step_s: float = 0.004  # physics step
    substeps: int = 5  # physics steps per 50 Hz control step
    solver_iterations: int = 50
    gravity_mps2: float = -9.81
    lateral_friction: float = 1.0  # hand links, object links and table


def _quat_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, float(np.sin(yaw / 2)), float(np.cos(yaw / 2)))


class World:
    """A pybullet scene of one task and one object instance.

    Args:
        task: one of ``layout.TASKS``.
        instance: the object to load.
        with_robot: load the xArm6 + Allegro (off for object-only views such as segmentation data).
        physics: pybullet settings.
        connection: ``"direct"`` (headless) or ``"gui"``.
    """

    def __init__(
        self,
        task: str,
        instance: ObjectInstance,
        *,
        with_robot: bool = True,
        physics: PhysicsConfig = PhysicsConfig(),
        connection: Literal["direct", "gui"] = "direct",
    ) -> None:
        self.task = check_task(task)
        self.instance = instance
        self.physics = physics
        self.base_pos = np.asarray(ROBOT_BASE_POS[task], dtype=float)
        self.client = p.connect(p.GUI if connection == "gui" else p.DIRECT)
        if self.client < 0:
            raise SimulationError("pybullet could not connect; is another GUI session open?")
        try:
            self._build(with_robot)
        except BaseException:
            p.disconnect(self.client)
            raise
        self._sensor: CloudSensor | None = None

    # ---- construction -------------------------------------------------------------------
    def _build(self, with_robot: bool) -> None:
        c = self.client
        p.setTimeStep(self.physics.time_step_s, physicsClientId=c)
        p.setGravity(0, 0, self.physics.gravity_mps2, physicsClientId=c)
        p.setPhysicsEngineParameter(numSolverIterations=self.physics.solver_iterations, physicsClientId=c)
        hx, hy = TABLE_HALF_SIZE_M
        half = (hx, hy, TABLE_THICKNESS_M / 2)
        self.table_id = self._static_box(half, (0.0, 0.0, -TABLE_THICKNESS_M / 2), (0.8, 0.7, 0.6, 1))
        self.static_ids = [self.table_id]
        if self.base_pos[2] > 0:  # DexArt raises the robot on a fixed box for bucket and toilet
            ph = self.base_pos[2] / 2
            pid = self._static_box(
                (PEDESTAL_HALF_XY_M, PEDESTAL_HALF_XY_M, ph), (self.base_pos[0], self.base_pos[1], ph),
                (0.3, 0.3, 0.3, 1),
            )
            self.static_ids.append(pid)
        self.robot: Robot | None = None
        if with_robot:
            self.robot = Robot.load(c, self.base_pos, fixed_base=True)
            # The base and first link sit on the table or pedestal: never let them collide.
            for static in self.static_ids:
                for link in (-1, 0):
                    p.setCollisionFilterPair(self.robot.body_id, static, link, -1, 0, physicsClientId=c)
        self._load_object()

    def _static_box(self, half, pos, rgba) -> int:
        c = self.client
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c)
        body = p.createMultiBody(0, col, vis, basePosition=pos, physicsClientId=c)
        p.changeDynamics(body, -1, lateralFriction=self.physics.lateral_friction, physicsClientId=c)
        return body

    def _load_object(self) -> None:
        c, inst = self.client, self.instance
        if not inst.urdf_path.is_file():
            raise SimulationError(f"object URDF {inst.urdf_path} is missing; regenerate the instance")
        nominal = np.asarray(inst.placement.nominal_xyz_robot)
        spawned = spawn(inst, c, nominal + self.base_pos, inst.placement.base_yaw_rad)
        self.object_id = spawned.body_id
        self.functional_joint = spawned.joint_index
        parents: dict[int, int] = {}
        link_names: dict[str, int] = {}
        for j in range(p.getNumJoints(self.object_id, physicsClientId=c)):
            info = p.getJointInfo(self.object_id, j, physicsClientId=c)
            link_names[info[12].decode()] = j  # the child link of joint j has link index j
            parents[j] = info[16]
        if inst.functional_link not in link_names:
            raise SimulationError(f"{inst.name}: functional link {inst.functional_link!r} is not in "
                                  f"{inst.urdf_path.name}")
        self.functional_link = link_names[inst.functional_link]
        # The functional part is its link and every link below it (a handle's knob, a lid's hinge cap).
        functional = {self.functional_link}
        for j in sorted(parents):
            if parents[j] in functional:
                functional.add(j)
        self.functional_links = functional
        for link in [-1, *parents]:
            p.changeDynamics(self.object_id, link, lateralFriction=self.physics.lateral_friction,
                             physicsClientId=c)
        # pybullet's base pose is its centre of mass; placements name the URDF link frame.
        info = p.getDynamicsInfo(self.object_id, -1, physicsClientId=c)
        self._base_inertial = (info[3], info[4])

    # ---- labels and clouds ----------------------------------------------------------------
    def link_labels(self) -> dict[int, dict[int, int]]:
        """body id -> {link index -> PointLabel} for every body of the scene."""
        c = self.client
        n_obj = p.getNumJoints(self.object_id, physicsClientId=c)
        labels = {
            self.object_id: {
                link: int(PointLabel.FUNCTIONAL_PART if link in self.functional_links else PointLabel.OBJECT_BODY)
                for link in range(-1, n_obj)
            }
        }
        for sid in self.static_ids:
            labels[sid] = {-1: int(PointLabel.BACKGROUND)}
        if self.robot is not None:
            robot = {link: int(PointLabel.ARM) for link in self.robot.arm_link_indices()}
            robot.update({link: int(PointLabel.HAND) for link in self.robot.hand_link_indices()})
            labels[self.robot.body_id] = robot
        return labels

    @property
    def sensor(self) -> CloudSensor:
        """The fast cloud renderer of the object and robot, built on first use.

        The table and pedestal are left out: the task crop removes them and they hide nothing
        inside it, but they are most of a scene's surface.
        """
        if self._sensor is None:
            labels = self.link_labels()
            bodies = [(b, lab) for b, lab in labels.items() if b not in self.static_ids]
            self._sensor = CloudSensor(bodies, client=self.client, robot_base_pos=self.base_pos)
        return self._sensor

    def cloud(self, camera: Camera, fast: bool = True) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        """A labelled cloud (robot base frame) seen by ``camera``: fast path or TinyRenderer."""
        if fast:
            return self.sensor.render(camera)
        keyed = {(b, link): lab for b, per in self.link_labels().items() for link, lab in per.items()}
        cloud = render_cloud(camera, keyed, client=self.client, robot_base_pos=self.base_pos)
        return cloud.points, cloud.labels

    # ---- state ------------------------------------------------------------------------------
    def place_object(self, xyz_robot: ArrayLike, yaw_rad: float) -> None:
        """Put the object's origin at ``xyz_robot`` (robot base frame) with yaw ``yaw_rad``."""
        pos = np.asarray(xyz_robot, dtype=float) + self.base_pos
        com, orn = p.multiplyTransforms(pos.tolist(), _quat_yaw(yaw_rad), *self._base_inertial)
        p.resetBasePositionAndOrientation(self.object_id, com, orn, physicsClientId=self.client)
        p.resetBaseVelocity(self.object_id, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def object_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The object's URDF base link frame: position (robot frame) and quaternion (x, y, z, w)."""
        com, orn = p.getBasePositionAndOrientation(self.object_id, physicsClientId=self.client)
        pos, quat = p.multiplyTransforms(com, orn, *p.invertTransform(*self._base_inertial))
        return np.asarray(pos) - self.base_pos, np.asarray(quat)

    def set_functional_q(self, q: float) -> None:
        p.resetJointState(self.object_id, self.functional_joint, float(q), 0.0, physicsClientId=self.client)

    def functional_q(self) -> float:
        return float(p.getJointState(self.object_id, self.functional_joint, physicsClientId=self.client)[0])

    def progress(self) -> float:
        return float(self.instance.progress(self.functional_q()))

    def goal_point(self) -> NDArray[np.float64]:
        """The goal point (the paper's red ball) in the robot base frame, where the part is now."""
        state = p.getLinkState(self.object_id, self.functional_link, computeForwardKinematics=True,
                               physicsClientId=self.client)
        pos, quat = np.asarray(state[4]), state[5]
        rot = np.asarray(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        return pos + rot @ np.asarray(self.instance.goal_point_local) - self.base_pos

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            p.stepSimulation(physicsClientId=self.client)

    def close(self) -> None:
        if self.client >= 0:
            p.disconnect(self.client)
            self.client = -1

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
