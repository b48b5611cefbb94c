"""Scene layout shared by every part of the simulated world.

Frames: the *world* frame has the table top at z = 0 with its centre at the origin. The robot base
stands at ``ROBOT_BASE_POS[task]`` (no rotation), so a point in the *robot base frame* is
``p_world - ROBOT_BASE_POS[task]``. Poses, clouds and placements handed between stages are in the
robot base frame unless a name says otherwise (``*_world``, ``*_cam``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

TASKS: tuple[str, ...] = ("laptop", "faucet", "bucket", "toilet")

TABLE_HALF_SIZE_M = (0.65, 0.65)

# DexArt raises the robot on a fixed box for bucket and toilet, or the arm cannot reach.
ROBOT_BASE_POS: dict[str, tuple[float, float, float]] = {
    "laptop": (-0.5, 0.0, 0.0),
    "faucet": (-0.5, 0.0, 0.0),
    "bucket": (-0.5, 0.0, 0.3),
    "toilet": (-0.5, 0.0, 0.4),
}


@dataclass(frozen=True)
class PlacementNoise:
    """Uniform placement noise of one task (dexart-benchmark.md)."""

    position_m: float  # half-width of the uniform xy noise
    yaw_rad: float  # half-width of the uniform yaw noise
    base_yaw_rad: float  # yaw added to every placement


PLACEMENT_NOISE: dict[str, PlacementNoise] = {
    "bucket": PlacementNoise(0.05, 0.0, np.pi),
    "laptop": PlacementNoise(0.10, np.deg2rad(60.0), 0.0),
    "faucet": PlacementNoise(0.10, np.deg2rad(90.0), 0.0),
    "toilet": PlacementNoise(0.20, np.deg2rad(45.0), -np.pi / 2),
}

# The paper's "big" workspace enlarges the placement area 16x: 4x per axis.
BIG_WORKSPACE_SCALE = 4.0


class PointLabel(IntEnum):
    """Ground-truth label of a cloud point."""

    BACKGROUND = 0  # table, ground, robot pedestal
    OBJECT_BODY = 1  # the object minus its functional part
    FUNCTIONAL_PART = 2  # lid, handle, switch
    ARM = 3
    HAND = 4


def check_task(task: str) -> str:
    """Return ``task`` if known, else raise a one-line error listing the valid tasks."""
    from stages.core.errors import UnknownNameError

    if task not in TASKS:
        raise UnknownNameError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    return task
