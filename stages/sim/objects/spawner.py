"""Put an :class:`ObjectInstance` into a pybullet world.

pybullet reports a free base by its centre of mass, not its URDF link frame: for the bucket,
``getBasePositionAndOrientation`` is the body's COM. Use :func:`base_link_position` for the
link frame the placement refers to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from stages.core.errors import SimulationError
from stages.sim.bullet import p, stdout_to_stderr
from stages.sim.objects.base import ObjectInstance

# Other moving joints (a PartNet toilet's seat, a second faucet switch) are held by a motor
# this strong, so only the functional joint moves (DexArt: "only the lid joint moves").
LOCK_FORCE_NM = 1000.0


@dataclass(frozen=True)
class SpawnedObject:
    """An instance loaded into a pybullet client."""

    body_id: int
    joint_index: int  # pybullet index of the functional joint; its child link has the same index
    client: int

    @property
    def link_index(self) -> int:
        return self.joint_index

    def joint_position(self) -> float:
        return float(p.getJointState(self.body_id, self.joint_index, physicsClientId=self.client)[0])


def joint_index(body_id: int, name: str, client: int) -> int:
    """pybullet index of the joint called ``name``."""
    names = []
    for i in range(p.getNumJoints(body_id, physicsClientId=client)):
        joint_name = p.getJointInfo(body_id, i, physicsClientId=client)[1].decode()
        if joint_name == name:
            return i
        names.append(joint_name)
    raise SimulationError(f"body {body_id} has no joint {name!r}; it has {', '.join(names) or 'none'}")


def spawn(instance: ObjectInstance, client: int, position_world: ArrayLike, yaw_rad: float,
          q: float | None = None) -> SpawnedObject:
    """Load ``instance`` with its URDF link frame at ``position_world`` turned by ``yaw_rad``.

    The functional joint starts at ``q`` (default ``instance.start_q``) and gets its joint
    friction as a velocity motor with target 0 and ``joint_friction_nm`` of force; every other
    moving joint is locked.
    """
    orientation = p.getQuaternionFromEuler((0.0, 0.0, float(yaw_rad)))
    try:
        with stdout_to_stderr():  # pybullet's warnings about the URDF are not our output
            body = p.loadURDF(str(instance.urdf_path), basePosition=[float(v) for v in position_world],
                              baseOrientation=orientation, useFixedBase=instance.fixed_base,
                              globalScaling=instance.scale, flags=p.URDF_USE_INERTIA_FROM_FILE,
                              physicsClientId=client)
    except p.error as e:
        raise SimulationError(f"pybullet cannot load {instance.urdf_path}: {e}") from e
    functional = joint_index(body, instance.functional_joint, client)
    p.resetJointState(body, functional, instance.start_q if q is None else q, physicsClientId=client)
    for i in range(p.getNumJoints(body, physicsClientId=client)):
        if p.getJointInfo(body, i, physicsClientId=client)[2] == p.JOINT_FIXED:
            continue
        force = instance.joint_friction_nm if i == functional else LOCK_FORCE_NM
        p.setJointMotorControl2(body, i, p.VELOCITY_CONTROL, targetVelocity=0.0, force=force,
                                physicsClientId=client)
    return SpawnedObject(body, functional, client)


def base_link_position(spawned: SpawnedObject) -> np.ndarray:
    """World position of the base's URDF link frame (pybullet's base pose is its COM)."""
    com, orn = p.getBasePositionAndOrientation(spawned.body_id, physicsClientId=spawned.client)
    info = p.getDynamicsInfo(spawned.body_id, -1, physicsClientId=spawned.client)
    # The inertial frame may also be turned onto the principal axes of inertia.
    inv_pos, inv_orn = p.invertTransform(info[3], info[4])
    pos, _ = p.multiplyTransforms(com, orn, inv_pos, inv_orn)
    return np.asarray(pos)
