"""The xArm6 arm with dex's Allegro right hand in a pybullet world.

A ``Robot`` loads ``data/robots/xarm6_allegro.urdf``, sets its motors, contacts and friction, and
reads its state; it knows nothing of tasks. Joint vectors are 22 long in ``JOINT_NAMES`` order
(xArm joint1..joint6, then Allegro ff, mf, rf, th j0..j3). Poses are in the *robot base frame*
(``link_base``; the base stands at ``base_pos`` with no rotation) unless a name ends in ``_world``.

Example:
    >>> client = pybullet.connect(pybullet.DIRECT)
    >>> robot = Robot.load(client, base_pos=(-0.5, 0.0, 0.0))
    >>> robot.reset_joints(np.zeros(22))
    >>> robot.link_pose(PALM_CENTER_LINK)[:3, 3]  # palm centre in the robot base frame
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet_data

from stages.core.errors import SimulationError
from stages.sim.bullet import p as pybullet
from stages.sim.bullet import rotation_matrix
from stages.sim.robots.kinematics import (
    ARM_JOINT_NAMES,
    ARM_LINK_NAMES,
    HAND_JOINT_NAMES,
    IMAGINED_LINKS,
    JOINT_LOWER,
    JOINT_NAMES,
    JOINT_UPPER,
    PALM_CENTER_LINK,
    PALM_LINK,
    ROBOT_URDF,
    TIP_LINK_NAMES,
    imagined_points_from_poses,
)

__all__ = [
    "ARM_JOINT_NAMES",
    "ARM_LINK_NAMES",
    "ARM_MOTOR_FORCE",
    "HAND_JOINT_NAMES",
    "HAND_MOTOR_FORCE",
    "IMAGINED_LINKS",
    "JOINT_LOWER",
    "JOINT_NAMES",
    "JOINT_UPPER",
    "MOTOR_POSITION_GAIN",
    "MOTOR_VELOCITY_GAIN",
    "PALM_CENTER_LINK",
    "PALM_LINK",
    "Robot",
    "TIP_LINK_NAMES",
    "imagined_points_from_poses",
    "resolved_urdf",
]

logger = logging.getLogger(__name__)

# Motor settings measured to do all four tasks (pybullet-physics.md). POSITION_CONTROL is a
# velocity-constraint motor: the gains are normalised, the force is a cap in N*m.
ARM_MOTOR_FORCE = 500.0
HAND_MOTOR_FORCE = 0.7  # 0.2 holds bar wraps but is too weak for lid pinches
MOTOR_POSITION_GAIN = 0.3
MOTOR_VELOCITY_GAIN = 1.0
HAND_LATERAL_FRICTION = 1.0

# The palm box overlaps each finger base and the thumb proximal by design (allegro-hand.md).
# The bases are the palm's children, already excluded with their parent; the thumb proximal is not.
_PALM_OVERLAPS = ("ff_base", "mf_base", "rf_base", "th_base", "th_proximal")

_XARM_PACKAGE = "package://xarm_description/"


def xarm_package_dir() -> Path:
    """The installed pybullet_data's ``xarm_description`` folder, which the URDF's xArm meshes
    (``package://xarm_description/...``) name."""
    meshes = Path(pybullet_data.getDataPath()) / "xarm" / "xarm_description"
    if not meshes.is_dir():
        raise SimulationError(
            f"xArm meshes not found at {meshes}; reinstall pybullet (pip install --force-reinstall "
            "pybullet), which ships them in pybullet_data"
        )
    return meshes


def xarm_mesh_path(filename: str, urdf_dir: Path = ROBOT_URDF.parent) -> Path:
    """The file a URDF mesh ``filename`` names: ``package://xarm_description/...`` in the
    installed pybullet_data, a relative path from the URDF's folder ``urdf_dir``."""
    if filename.startswith(_XARM_PACKAGE):
        return xarm_package_dir() / filename[len(_XARM_PACKAGE):]
    return urdf_dir / filename


def resolved_urdf(source: Path = ROBOT_URDF) -> Path:
    """A copy of the robot URDF whose xArm meshes point into the installed pybullet_data.

    pybullet 3.2.7 looks for ``package://`` meshes only relative to the URDF's own directory, not
    on ``setAdditionalSearchPath``, so the committed file (which stores no absolute path) is
    rewritten once per content and pybullet_data location into the temp directory.

    Args:
        source: the committed URDF.

    Returns:
        Path of the resolved copy.
    """
    if not source.is_file():
        raise SimulationError(
            f"robot URDF not found at {source}; it is part of the dex repository (data/robots/), "
            "restore it with git checkout"
        )
    text = source.read_text().replace(_XARM_PACKAGE, f"{xarm_package_dir().as_posix()}/")
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    target = Path(tempfile.gettempdir()) / "dex-urdf" / f"{source.stem}-{digest}.urdf"
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        # Write-then-rename: parallel workers never see a half-written file.
        handle, partial = tempfile.mkstemp(dir=target.parent, suffix=".partial")
        with os.fdopen(handle, "w") as out:
            out.write(text)
        os.replace(partial, target)
        logger.debug("wrote resolved robot URDF %s", target)
    return target


def _pose_matrix(position: Sequence[float], orientation: Sequence[float]) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = rotation_matrix(orientation)
    pose[:3, 3] = position
    return pose


class Robot:
    """One xArm6 + Allegro body in a pybullet client. Build it with ``Robot.load``.

    Attributes:
        client_id: the pybullet client holding the body.
        body_id: the pybullet body id.
        base_pos: world position of the robot base frame (fixed base) or where it was loaded.
        fixed_base: whether the base is welded to the world.
        joint_indices: (22,) pybullet joint indices in ``JOINT_NAMES`` order.
        arm_joint_indices: (6,) the arm's part of ``joint_indices``.
        hand_joint_indices: (16,) the hand's part of ``joint_indices``.
        palm_center_link: pybullet link index of ``palm_center``.
        tip_links: (4,) link indices of ``ff_tip, mf_tip, rf_tip, th_tip``.
        imagined_links: (12,) link indices of ``IMAGINED_LINKS``.
        lower: (22,) lower joint limits, radians.
        upper: (22,) upper joint limits, radians.
    """

    def __init__(self, client_id: int, body_id: int, base_pos: np.ndarray, fixed_base: bool):
        self.client_id = client_id
        self.body_id = body_id
        self.base_pos = base_pos
        self.fixed_base = fixed_base
        self._links = {ARM_LINK_NAMES[0]: -1}
        joints = {}
        for index in range(pybullet.getNumJoints(body_id, physicsClientId=client_id)):
            info = pybullet.getJointInfo(body_id, index, physicsClientId=client_id)
            joints[info[1].decode()] = index
            self._links[info[12].decode()] = index
        self.joint_indices = np.array([joints[name] for name in JOINT_NAMES])
        self.arm_joint_indices = self.joint_indices[: len(ARM_JOINT_NAMES)]
        self.hand_joint_indices = self.joint_indices[len(ARM_JOINT_NAMES) :]
        self.palm_center_link = self._links[PALM_CENTER_LINK]
        self.tip_links = np.array([self._links[name] for name in TIP_LINK_NAMES])
        self.imagined_links = np.array([self._links[name] for name in IMAGINED_LINKS])
        self.lower = JOINT_LOWER.copy()
        self.upper = JOINT_UPPER.copy()
        self._forces = np.array(
            [ARM_MOTOR_FORCE] * len(ARM_JOINT_NAMES) + [HAND_MOTOR_FORCE] * len(HAND_JOINT_NAMES)
        )

    @classmethod
    def load(cls, client_id: int, base_pos: Sequence[float], fixed_base: bool = True) -> Robot:
        """Load the robot into a pybullet client, base unrotated at ``base_pos``.

        Self-collision is on between every pair of links except parent and child and the palm's
        by-design overlaps; hand links get lateral friction 1.0. The motors hold the zero pose
        until ``set_targets`` or ``reset_joints`` is called.

        Args:
            client_id: pybullet physics client id.
            base_pos: world position of the robot base frame, metres (``layout.ROBOT_BASE_POS``).
            fixed_base: weld the base to the world.

        Returns:
            The loaded robot.
        """
        body_id = pybullet.loadURDF(
            str(resolved_urdf()),
            basePosition=list(base_pos),
            useFixedBase=fixed_base,
            # Not URDF_USE_INERTIA_FROM_FILE: the shipped xArm link2/link3 tensors are not
            # physical (triangle inequality fails) and pybullet would zero them.
            flags=pybullet.URDF_USE_SELF_COLLISION
            | pybullet.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT,
            physicsClientId=client_id,
        )
        robot = cls(client_id, body_id, np.asarray(base_pos, dtype=float), fixed_base)
        palm = robot.link_index(PALM_LINK)
        for name in _PALM_OVERLAPS:
            pybullet.setCollisionFilterPair(
                body_id, body_id, palm, robot.link_index(name), 0, physicsClientId=client_id
            )
        for link in robot.hand_link_indices():
            pybullet.changeDynamics(
                body_id, link, lateralFriction=HAND_LATERAL_FRICTION, physicsClientId=client_id
            )
        robot.reset_joints(np.zeros(len(JOINT_NAMES)))
        return robot

    def link_index(self, name: str) -> int:
        """The pybullet link index of a link name (``-1`` for ``link_base``)."""
        try:
            return self._links[name]
        except KeyError:
            raise ValueError(
                f"unknown link {name!r}; expected one of {', '.join(self._links)}"
            ) from None

    def arm_link_indices(self) -> tuple[int, ...]:
        """Link indices of the arm, ``link_base`` (-1) to ``link6``: cloud points labelled ARM."""
        return tuple(self._links[name] for name in ARM_LINK_NAMES)

    def hand_link_indices(self) -> tuple[int, ...]:
        """Link indices of the hand: the palm, every finger link and the fixed frames on them."""
        arm = set(self.arm_link_indices())
        return tuple(index for index in self._links.values() if index not in arm)

    def _check_q(self, q: Sequence[float]) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (len(JOINT_NAMES),):
            raise ValueError(f"expected {len(JOINT_NAMES)} joint values, got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise ValueError(f"joint values must be finite, got {q}")
        return q

    def reset_joints(self, q: Sequence[float]) -> None:
        """Teleport the joints to ``q`` at rest and make it the motors' target, so they hold it.

        Args:
            q: (22,) joint positions in ``JOINT_NAMES`` order, radians.
        """
        q = self._check_q(q)
        for index, value in zip(self.joint_indices, q, strict=True):
            pybullet.resetJointState(
                self.body_id, int(index), float(value), 0.0, physicsClientId=self.client_id
            )
        self.set_targets(q)

    def set_targets(self, q: Sequence[float]) -> None:
        """Drive every joint toward ``q`` with the position motors (arm 500 N*m, fingers 0.7 N*m).

        Args:
            q: (22,) joint targets in ``JOINT_NAMES`` order, radians. Not clipped: the URDF limits
                stop the joints.
        """
        q = self._check_q(q)
        n = len(JOINT_NAMES)
        pybullet.setJointMotorControlArray(
            self.body_id,
            self.joint_indices.tolist(),
            pybullet.POSITION_CONTROL,
            targetPositions=q.tolist(),
            forces=self._forces.tolist(),
            positionGains=[MOTOR_POSITION_GAIN] * n,
            velocityGains=[MOTOR_VELOCITY_GAIN] * n,
            physicsClientId=self.client_id,
        )

    def joint_positions(self) -> np.ndarray:
        """(22,) joint positions in ``JOINT_NAMES`` order, radians."""
        states = pybullet.getJointStates(
            self.body_id, self.joint_indices.tolist(), physicsClientId=self.client_id
        )
        return np.array([state[0] for state in states])

    def joint_velocities(self) -> np.ndarray:
        """(22,) joint velocities in ``JOINT_NAMES`` order, rad/s."""
        states = pybullet.getJointStates(
            self.body_id, self.joint_indices.tolist(), physicsClientId=self.client_id
        )
        return np.array([state[1] for state in states])

    def _base_pose_world(self) -> np.ndarray:
        if self.fixed_base:
            return _pose_matrix(self.base_pos, (0.0, 0.0, 0.0, 1.0))
        # pybullet reports the base's inertial frame; the robot base frame is the link frame.
        com_pos, com_orn = pybullet.getBasePositionAndOrientation(
            self.body_id, physicsClientId=self.client_id
        )
        info = pybullet.getDynamicsInfo(self.body_id, -1, physicsClientId=self.client_id)
        inv_pos, inv_orn = pybullet.invertTransform(info[3], info[4])
        return _pose_matrix(*pybullet.multiplyTransforms(com_pos, com_orn, inv_pos, inv_orn))

    def _link_poses_world(self, links: Sequence[int]) -> np.ndarray:
        moving = [int(link) for link in links if link != -1]
        states = (
            pybullet.getLinkStates(
                self.body_id, moving, computeForwardKinematics=True, physicsClientId=self.client_id
            )
            if moving
            else []
        )
        # Entries 4 and 5 are the URDF link frame; 0 and 1 would be the inertial frame.
        frames = iter(_pose_matrix(*state[4:6]) for state in states)
        return np.stack([self._base_pose_world() if link == -1 else next(frames) for link in links])

    def _to_base(self, poses_world: np.ndarray) -> np.ndarray:
        return np.linalg.inv(self._base_pose_world()) @ poses_world

    def link_pose_world(self, link: int | str) -> np.ndarray:
        """(4, 4) pose of a link's URDF frame in the world frame."""
        index = self.link_index(link) if isinstance(link, str) else link
        return self._link_poses_world([index])[0]

    def link_pose(self, link: int | str) -> np.ndarray:
        """(4, 4) pose of a link's URDF frame in the robot base frame."""
        return self._to_base(self.link_pose_world(link))

    def palm_poses(self, arm_qpos: np.ndarray) -> np.ndarray:
        """(n, 4, 4) ``palm_center`` poses in the base frame by pybullet's forward kinematics,
        for n arm configurations (the hand at zero); leaves the robot at the last of them."""
        poses = []
        for q in np.asarray(arm_qpos, dtype=np.float64):
            self.reset_joints(np.concatenate([q, np.zeros(len(self.joint_indices) - len(q))]))
            poses.append(self.link_pose(self.palm_center_link))
        return np.stack(poses)

    def link_velocity(self, link: int | str) -> tuple[np.ndarray, np.ndarray]:
        """Linear (m/s) and angular (rad/s) velocity of a link, world axes.

        The linear velocity is that of the link's centre of mass, which for the massless frames
        (``palm_center``, the tips) is the frame origin. The robot base is unrotated, so these are
        the robot base frame's axes too.
        """
        index = self.link_index(link) if isinstance(link, str) else link
        if index == -1:
            linear, angular = pybullet.getBaseVelocity(self.body_id, physicsClientId=self.client_id)
        else:
            state = pybullet.getLinkState(
                self.body_id,
                index,
                computeLinkVelocity=True,
                computeForwardKinematics=True,
                physicsClientId=self.client_id,
            )
            linear, angular = state[6], state[7]
        return np.array(linear), np.array(angular)

    def imagined_points(self) -> np.ndarray:
        """(96, 3) DexArt imagined hand points in the robot base frame (``IMAGINED_LINKS`` order)."""
        return imagined_points_from_poses(
            self._to_base(self._link_poses_world(self.imagined_links))
        )
