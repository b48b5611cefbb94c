"""One simulated scene: table, (raised) robot, one placed articulated object, cameras.

The world is the only place that puts robot, object and sensors together; a robot knows
nothing of tasks and an object nothing of robots. Every pose it takes or returns is in the robot
base frame (see :mod:`stages.sim.layout`).

What the task environments read from it, each in one or two pybullet queries: the hand's
frames (`hand_frames`), the functional part's pose, goal point and joint (`functional_state`,
`functional_axis`), who touches what (`hand_contacts`), the palm Jacobian (`palm_jacobian`) and
the imagined hand points; `reload` rebuilds the simulation (a new instance, or a clean replay).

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
from scipy.spatial.transform import Rotation

from stages.core.errors import SimulationError
from stages.sim.bullet import p, rotation_matrix
from stages.sim.cameras import Camera
from stages.sim.layout import ROBOT_BASE_POS, TABLE_HALF_SIZE_M, PointLabel, check_task
from stages.sim.objects import ObjectInstance, spawn
from stages.sim.pointcloud import CloudSensor, render_cloud
from stages.sim.robots.kinematics import FINGERS, imagined_points_from_poses
from stages.sim.robots.xarm_allegro import JOINT_LOWER, JOINT_UPPER, PALM_LINK, Robot

TABLE_THICKNESS_M = 0.05
# The links of each finger group: what the "grasped" rule counts (dexart-benchmark.md).
FINGER_GROUP_LINKS: dict[str, tuple[str, ...]] = {
    finger: tuple(f"{finger}_{part}" for part in ("base", "proximal", "medial", "distal", "tip"))
    for finger in FINGERS
}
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


@dataclass(frozen=True)
class HandFrames:
    """The palm and fingertip frames now (one pybullet query), robot base frame."""

    palm_pos: NDArray[np.float64]  # (3,) palm_center origin
    palm_rot: NDArray[np.float64]  # (3, 3) palm_center rotation
    palm_linear: NDArray[np.float64]  # (3,) m/s
    palm_angular: NDArray[np.float64]  # (3,) rad/s
    tips: NDArray[np.float64]  # (4, 3) ff, mf, rf, th tip origins


@dataclass(frozen=True)
class FunctionalState:
    """The functional part now (one link and one joint query), robot base frame."""

    link_pos: NDArray[np.float64]  # (3,) the functional link's URDF frame origin
    link_rot: NDArray[np.float64]  # (3, 3)
    goal_point: NDArray[np.float64]  # (3,) the red ball, where the part is now
    q: float  # the functional joint's position
    qvel: float  # and velocity


@dataclass(frozen=True)
class HandContacts:
    """Who touches the object now (from pybullet's contact points of the last step)."""

    finger_groups: frozenset[str]  # finger groups (ff, mf, rf, th) touching the functional part
    palm: bool  # the palm link touches the functional part
    arm_links: int  # moving arm links (link1 to link6) touching any link of the object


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
        # Cloud sensors by instance name, with the (robot, object) body ids they were built for.
        self._sensors: dict[str, tuple[CloudSensor, tuple[int, int]]] = {}
        self.client = p.connect(p.GUI if connection == "gui" else p.DIRECT)
        if self.client < 0:
            raise SimulationError("pybullet could not connect; is another GUI session open?")
        try:
            self._build(with_robot)
        except BaseException:
            p.disconnect(self.client)
            raise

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
            robot = self.robot
            # The moving arm links, link1 to link6: the base cannot move out of a contact (a
            # toilet placed near the pedestal can touch it from the start).
            self._arm_links = frozenset(robot.arm_link_indices()) - {-1}
            self._palm_link = robot.link_index(PALM_LINK)
            self._finger_group_of = {
                robot.link_index(name): finger
                for finger, names in FINGER_GROUP_LINKS.items()
                for name in names
            }
            # calculateJacobian wants every movable joint in index order; palm_jacobian passes
            # JOINT_NAMES order, which the composed URDF keeps.
            if list(robot.joint_indices) != sorted(robot.joint_indices):
                raise SimulationError("the robot URDF's joint order is not JOINT_NAMES order")
            self._imagined_links = [int(link) for link in robot.imagined_links]
        self._load_object()

    def _static_box(self, half, pos, rgba) -> int:
        c = self.client
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c)
        body = p.createMultiBody(0, col, vis, basePosition=pos, physicsClientId=c)
        p.changeDynamics(body, -1, lateralFriction=self.physics.lateral_friction, physicsClientId=c)
        return body

    def reload(self, instance: ObjectInstance | None = None) -> None:
        """Rebuild the simulation from scratch, with ``instance`` (same task) as its object.

        pybullet replays a scene exactly only from a fresh world: teleports and even
        ``restoreState`` leave contact and solver caches behind (bullet3 issues 2442, 3993,
        4387), so an environment that must repeat a seeded episode rebuilds at every reset.
        The bodies come back with the same ids, so each instance's cloud sensor is kept (the
        robot's meshes take about 0.1 s to sample; the rebuild itself about 40 ms).

        Args:
            instance: the new object; None keeps the current one.
        """
        if instance is not None:
            if instance.task != self.task:
                raise SimulationError(f"cannot put a {instance.task} instance into a {self.task} world")
            self.instance = instance
        p.resetSimulation(physicsClientId=self.client)
        self._build(self.robot is not None)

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
        inside it, but they are most of a scene's surface. One is kept per instance, for
        `reload`.
        """
        ids = (-1 if self.robot is None else self.robot.body_id, self.object_id)
        cached = self._sensors.get(self.instance.name)
        if cached is None or cached[1] != ids:
            labels = self.link_labels()
            bodies = [(b, lab) for b, lab in labels.items() if b not in self.static_ids]
            sensor = CloudSensor(bodies, client=self.client, robot_base_pos=self.base_pos)
            self._sensors[self.instance.name] = cached = (sensor, ids)
        return cached[0]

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

    def object_bottom_z(self) -> float:
        """Height (robot frame) of the lowest point of the object's base link (its collision
        shapes' world box): what rises when the object is lifted off the table, and stays put when
        it is only tipped over (the base link's origin, at the bottom of the footprint, rises by
        the object's half-width when it lies on its side)."""
        lower, _ = p.getAABB(self.object_id, -1, physicsClientId=self.client)
        return float(lower[2]) - float(self.base_pos[2])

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
        rot = rotation_matrix(quat)
        return pos + rot @ np.asarray(self.instance.goal_point_local) - self.base_pos

    def functional_state(self) -> FunctionalState:
        """Pose, goal point and joint state of the functional part, in two pybullet calls."""
        c = self.client
        state = p.getLinkState(self.object_id, self.functional_link, computeForwardKinematics=True,
                               physicsClientId=c)
        rot = rotation_matrix(state[5])
        pos = np.asarray(state[4])
        q, qvel = p.getJointState(self.object_id, self.functional_joint, physicsClientId=c)[:2]
        goal = pos + rot @ np.asarray(self.instance.goal_point_local) - self.base_pos
        return FunctionalState(pos - self.base_pos, rot, goal, float(q), float(qvel))

    def hand_frames(self) -> HandFrames:
        """Palm and fingertip frames and the palm's velocity, in one pybullet call.

        The robot base is unrotated, so world axes are robot base axes.
        """
        robot = self._require_robot()
        links = [robot.palm_center_link, *robot.tip_links.tolist()]
        states = p.getLinkStates(robot.body_id, links, computeLinkVelocity=True,
                                 computeForwardKinematics=True, physicsClientId=self.client)
        palm = states[0]
        return HandFrames(
            palm_pos=np.asarray(palm[4]) - self.base_pos,
            palm_rot=rotation_matrix(palm[5]),
            palm_linear=np.asarray(palm[6]),
            palm_angular=np.asarray(palm[7]),
            tips=np.asarray([s[4] for s in states[1:]]) - self.base_pos,
        )

    def joint_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(22,) robot joint positions and (22,) velocities, ``JOINT_NAMES`` order, one call."""
        robot = self._require_robot()
        states = p.getJointStates(robot.body_id, robot.joint_indices.tolist(),
                                  physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    def functional_pose(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The functional link's URDF frame now: position and (3, 3) rotation, robot base frame."""
        state = p.getLinkState(self.object_id, self.functional_link, computeForwardKinematics=True,
                               physicsClientId=self.client)
        rot = rotation_matrix(state[5])
        return np.asarray(state[4]) - self.base_pos, rot

    def functional_axis(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """A point on the functional joint's axis and its unit direction now, robot base frame.

        pybullet puts a link's URDF frame at its parent joint, so the frame origin is on the axis.
        """
        pos, rot = self.functional_pose()
        axis = np.asarray(p.getJointInfo(self.object_id, self.functional_joint,
                                         physicsClientId=self.client)[13], dtype=float)
        axis = rot @ axis
        return pos, axis / np.linalg.norm(axis)

    def object_velocity(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The object base's linear (m/s) and angular (rad/s) velocity."""
        linear, angular = p.getBaseVelocity(self.object_id, physicsClientId=self.client)
        return np.asarray(linear), np.asarray(angular)

    def hand_contacts(self) -> HandContacts:
        """Finger groups and palm touching the functional part, arm links touching the object.

        Reads the contact points of the last physics step; call it after `step`.
        """
        robot = self._require_robot()
        groups: set[str] = set()
        palm = False
        arm: set[int] = set()
        for contact in p.getContactPoints(robot.body_id, self.object_id, physicsClientId=self.client):
            link, object_link = contact[3], contact[4]
            if link in self._arm_links:
                arm.add(link)
            elif object_link in self.functional_links:
                if link == self._palm_link:
                    palm = True
                elif link in self._finger_group_of:
                    groups.add(self._finger_group_of[link])
        return HandContacts(frozenset(groups), palm, len(arm))

    @property
    def palm_link(self) -> int:
        """The hand link whose contact with the functional part is DexArt's palm contact."""
        self._require_robot()
        return self._palm_link

    def refresh_contacts(self) -> None:
        """Recompute contact points without stepping (after teleporting bodies at a reset)."""
        p.performCollisionDetection(physicsClientId=self.client)

    def palm_jacobian(self, q: ArrayLike | None = None, link: int | None = None) -> NDArray[np.float64]:
        """(6, 6) arm Jacobian of a hand frame (default ``palm_center``).

        Rows are the frame origin's linear velocity then the angular velocity, in the robot base
        frame (the base is unrotated, so pybullet's world axes are the base axes); columns are
        the six arm joints.

        Args:
            q: (22,) joint positions in ``JOINT_NAMES`` order to take it at (the current ones
                when just read: saves a query); None reads them.
            link: the hand frame's link index; None is ``palm_center``.
        """
        robot = self._require_robot()
        if q is None:
            q, _ = self.joint_state()
        linear, angular = self.link_jacobian(q, robot.palm_center_link if link is None else link)
        return np.vstack([linear[:, :6], angular[:, :6]])

    def link_jacobian(self, q: ArrayLike, link: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(3, 22) linear and (3, 22) angular Jacobian of a robot link's origin at joints ``q``
        (``JOINT_NAMES`` order), robot base axes; columns are every joint, arm then hand."""
        robot = self._require_robot()
        q = [float(v) for v in np.asarray(q)]
        zeros = [0.0] * len(q)
        linear, angular = p.calculateJacobian(robot.body_id, link, [0.0, 0.0, 0.0], q, zeros, zeros,
                                              physicsClientId=self.client)
        return np.asarray(linear), np.asarray(angular)

    def robot_part(self, link: int) -> str | None:
        """What robot link ``link`` is: a finger group ("ff", ... as ``FINGER_GROUP_LINKS``),
        "palm", "arm" (link1 to link6), or None (the base, other hand links)."""
        if link in self._finger_group_of:
            return self._finger_group_of[link]
        if link == self._palm_link:
            return "palm"
        if link in self._arm_links:
            return "arm"
        return None

    def imagined_points(self) -> NDArray[np.float64]:
        """(96, 3) DexArt's imagined hand points now, robot base frame: `Robot.imagined_points`
        in one pybullet query (about 5x faster)."""
        robot = self._require_robot()
        states = p.getLinkStates(robot.body_id, self._imagined_links, computeForwardKinematics=True,
                                 physicsClientId=self.client)
        poses = np.zeros((len(states), 4, 4))
        # pybullet's quaternions are (x, y, z, w), scipy's default order
        poses[:, :3, :3] = Rotation.from_quat([s[5] for s in states]).as_matrix()
        poses[:, :3, 3] = np.array([s[4] for s in states]) - self.base_pos
        poses[:, 3, 3] = 1.0
        return imagined_points_from_poses(poses)

    def _require_robot(self) -> Robot:
        if self.robot is None:
            raise SimulationError("this world has no robot; build it with with_robot=True")
        return self.robot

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
