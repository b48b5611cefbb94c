"""What the two cameras see of a placed scene, the same way for datasets and scene captures.

Everything that must not differ between training data and the clouds a trained net is later run
on lives here: how the initial camera aims at a placed object (:func:`aim_initial_camera`), what
its cloud keeps (:func:`initial_cloud`: TinyRenderer's cloud cut to the box around the object,
table rim included, as ``stages.sim.scene`` does), which of its points the segmentation net sees
(:func:`seg_input_mask`: those above the table top), how robot poses near the object are drawn
(:func:`robot_pose_near`) and how ground-truth labels map onto each net's classes.

A :class:`SceneView` holds one world and, for the RL camera, a cloud sensor whose surface
samples are drawn once at a fixed density, so that a cloud depends only on the scene state and the
camera, never on what was rendered before: the same sample gives the same cloud in whichever
worker renders it. (TinyRenderer, used for the initial camera, keeps no state either.)

Example::

    view = SceneView("faucet", "train", 3)
    xyz, yaw = view.instance.sample_placement(rng)
    view.world.place_object(xyz, yaw)
    view.world.robot.reset_joints(RETRACTED_QPOS)
    camera = aim_initial_camera("faucet", xyz, rng)
    points, labels = initial_cloud(view, camera, xyz)
    seen_by_net = seg_input_mask("faucet", points)
    view.close()
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stages.sim.bullet import p
from stages.sim.cameras import Camera, initial_camera, object_crop_box, table_top_z
from stages.sim.layout import PointLabel
from stages.sim.objects import ObjectInstance, get_instance
from stages.sim.pointcloud import DEFAULT_POINTS_PER_M2, CloudSensor
from stages.sim.robots.xarm_allegro import JOINT_LOWER, JOINT_UPPER
from stages.sim.world import HOME_QPOS, RETRACTED_QPOS, World

# The initial camera looks at a point this far above the object's origin (as `show-scene`).
INITIAL_AIM_ABOVE_M = 0.1
# The segmentation net sees the initial cloud's points this far above the table top and more.
SEG_ABOVE_TABLE_M = 0.01
# Surface samples per m^2 of the RL-camera sensor: dense enough for the 64x64 camera down to
# 0.28 m from a surface (the object and hand are about 1 m from it).
RL_POINTS_PER_M2 = 2 * DEFAULT_POINTS_PER_M2

# Segmentation classes of the functional-part net (PointNet1) and the pretraining net.
SEG_CLASSES: tuple[str, ...] = ("non_functional", "functional_part")
PRETRAIN_CLASSES: tuple[str, ...] = ("functional_part", "object_body", "arm", "hand")
IGNORE_LABEL = -1  # points of no class (BACKGROUND in a pretraining cloud); the loss skips them

_SEG_LUT = np.zeros(len(PointLabel), dtype=np.int8)
_SEG_LUT[PointLabel.FUNCTIONAL_PART] = 1
_PRETRAIN_LUT = np.full(len(PointLabel), IGNORE_LABEL, dtype=np.int8)
for _i, _name in enumerate(PRETRAIN_CLASSES):
    _PRETRAIN_LUT[PointLabel[_name.upper()]] = _i

# Robot poses of the pretraining data: most put the palm centre near the goal point (where the
# grasp prior starts an episode and where the hand works), the rest are the fixed start poses
# with noise, so the net also sees the arm away from the object.
NEAR_GOAL_SHARE = 0.8
RETRACTED_SHARE = 0.1  # then retracted with this probability, home with the rest
PALM_OFFSET_STD_M = 0.08  # palm target = goal point + N(0, std) per axis
PALM_ABOVE_TABLE_M = 0.04  # palm targets stay this far above the table top
SEED_POSE_STD_RAD = 0.3  # arm joint noise of the IK start pose (varies the solution's wrist)
START_POSE_STD_RAD = 0.15  # arm joint noise around the home and retracted poses
IK_ITERATIONS = 100


def seg_labels(labels_gt: ArrayLike) -> NDArray[np.int8]:
    """PointLabel values to the functional-part net's classes (1 functional, 0 anything else)."""
    return _SEG_LUT[np.asarray(labels_gt, dtype=np.intp)]


def pretrain_labels(labels_gt: ArrayLike) -> NDArray[np.int8]:
    """PointLabel values to ``PRETRAIN_CLASSES`` indices; BACKGROUND becomes ``IGNORE_LABEL``."""
    return _PRETRAIN_LUT[np.asarray(labels_gt, dtype=np.intp)]


class SceneView:
    """One world (object instance + robot) and a history-free cloud sensor for it.

    Args:
        task: one of ``layout.TASKS``.
        split: train or test.
        instance: instance index within the split.
        objects_dir: a folder of PartNet-Mobility objects instead of the generated ones.
    """

    def __init__(self, task: str, split: str, instance: int, objects_dir: Path | None = None) -> None:
        self.task, self.split, self.index = task, split, instance
        self.objects_dir = None if objects_dir is None else Path(objects_dir)
        self.instance: ObjectInstance = get_instance(task, split, instance, objects_dir=self.objects_dir)
        self.world = World(task, self.instance, with_robot=True)
        self._sensor: CloudSensor | None = None
        self._ik: _IkColumns | None = None

    @property
    def key(self) -> tuple[str, str, int, Path | None]:
        return self.task, self.split, self.index, self.objects_dir

    def render_fast(self, camera: Camera) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        """Every point of the object and robot ``camera`` sees (robot base frame), PointLabels.

        The sampled fast path, for the small RL camera; the table is not in it (the crop box
        removes it anyway).
        """
        if self._sensor is None:
            labels = self.world.link_labels()
            bodies = [(b, lab) for b, lab in labels.items() if b not in self.world.static_ids]
            # A fixed density (its maximum from the start): a sensor that grows on demand gives
            # clouds that depend on the cameras rendered before (see CloudSensor).
            self._sensor = CloudSensor(
                bodies,
                client=self.world.client,
                robot_base_pos=self.world.base_pos,
                points_per_m2=RL_POINTS_PER_M2,
                max_points_per_m2=RL_POINTS_PER_M2,
            )
        return self._sensor.render(camera)

    def render_reference(self, camera: Camera) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
        """Every point ``camera`` sees, table included, from pybullet's TinyRenderer."""
        return self.world.cloud(camera, fast=False)

    def solve_palm_ik(self, target_xyz: ArrayLike, seed_q: NDArray[np.float64]) -> NDArray[np.float64]:
        """Arm joints that put the palm centre at ``target_xyz`` (robot frame), from ``seed_q``.

        Position only: the wrist's orientation follows from the start pose, so varied start
        poses give varied hand orientations. Hand joints are returned as in ``seed_q``.
        """
        if self._ik is None:
            self._ik = _IkColumns(self.world)
        return self._ik.solve(np.asarray(target_xyz, dtype=float), seed_q)

    def close(self) -> None:
        self.world.close()


class _IkColumns:
    """pybullet's damped least squares IK on the world's robot, in ``JOINT_NAMES`` order."""

    def __init__(self, world: World) -> None:
        assert world.robot is not None
        self.world = world
        robot = world.robot
        c = world.client
        movable = [
            j
            for j in range(p.getNumJoints(robot.body_id, physicsClientId=c))
            if p.getJointInfo(robot.body_id, j, physicsClientId=c)[2] != p.JOINT_FIXED
        ]
        # pybullet's IK takes and returns every movable joint in joint-index order.
        self.columns = np.array([movable.index(int(j)) for j in robot.joint_indices])
        self.order = np.argsort(self.columns)

    def solve(self, target_xyz: NDArray[np.float64], seed_q: NDArray[np.float64]) -> NDArray[np.float64]:
        robot = self.world.robot
        assert robot is not None
        seed_q = np.clip(seed_q, JOINT_LOWER, JOINT_UPPER)
        robot.reset_joints(seed_q)  # pybullet's IK starts from the body's current state
        solution = p.calculateInverseKinematics(
            robot.body_id,
            robot.palm_center_link,
            (target_xyz + self.world.base_pos).tolist(),
            lowerLimits=JOINT_LOWER[self.order].tolist(),
            upperLimits=JOINT_UPPER[self.order].tolist(),
            jointRanges=(JOINT_UPPER - JOINT_LOWER)[self.order].tolist(),
            restPoses=seed_q[self.order].tolist(),
            maxNumIterations=IK_ITERATIONS,
            residualThreshold=1e-4,
            physicsClientId=self.world.client,
        )
        q = seed_q.copy()
        q[:6] = np.asarray(solution)[self.columns][:6]
        return np.clip(q, JOINT_LOWER, JOINT_UPPER)


def aim_initial_camera(task: str, object_xyz: ArrayLike, rng: np.random.Generator) -> Camera:
    """The initial camera aimed at a placed object, with DexArt's pose jitter drawn from ``rng``."""
    target = np.asarray(object_xyz, dtype=float) + np.array([0.0, 0.0, INITIAL_AIM_ABOVE_M])
    return initial_camera(task, target=target).jittered(rng)


def initial_cloud(
    view: SceneView, camera: Camera, object_xyz: ArrayLike
) -> tuple[NDArray[np.float32], NDArray[np.int8]]:
    """The initial camera's cloud of the scene as it stands: points near the object, table rim
    included (grasp collision checks need it), robot base frame."""
    points, labels = view.render_reference(camera)
    near = object_crop_box(view.task, object_xyz).contains(points)
    return points[near], labels[near]


def seg_input_mask(task: str, points: ArrayLike) -> NDArray[np.bool_]:
    """The points of an initial cloud the segmentation net sees: those above the table top.

    The table is found by height alone, as DexArt's crop box does it (1 cm above the top), so
    a real depth cloud with its table is cut the same way; points below are never functional.
    """
    z = np.asarray(points, dtype=np.float64).reshape(-1, 3)[:, 2]
    return z > table_top_z(task) + SEG_ABOVE_TABLE_M


def robot_pose_near(view: SceneView, goal_xyz: ArrayLike, rng: np.random.Generator) -> NDArray[np.float64]:
    """A random robot pose for a pretraining cloud: mostly the palm near the goal point.

    With probability ``NEAR_GOAL_SHARE`` the palm centre goes to the goal point plus Gaussian
    noise (IK from a noisy home pose); otherwise the arm is near its home or retracted pose. The
    fingers are uniform within their limits.
    """
    draw = rng.random()
    hand = rng.uniform(JOINT_LOWER[6:], JOINT_UPPER[6:])
    if draw < NEAR_GOAL_SHARE:
        target = np.asarray(goal_xyz, dtype=float) + rng.normal(0.0, PALM_OFFSET_STD_M, 3)
        target[2] = max(target[2], table_top_z(view.task) + PALM_ABOVE_TABLE_M)
        seed_q = HOME_QPOS.copy()
        seed_q[:6] += rng.normal(0.0, SEED_POSE_STD_RAD, 6)
        seed_q[6:] = hand
        return view.solve_palm_ik(target, seed_q)
    start = RETRACTED_QPOS if draw < NEAR_GOAL_SHARE + RETRACTED_SHARE else HOME_QPOS
    q = start.copy()
    q[:6] += rng.normal(0.0, START_POSE_STD_RAD, 6)
    q[6:] = hand
    return np.clip(q, JOINT_LOWER, JOINT_UPPER)
