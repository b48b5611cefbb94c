"""What every articulated object declares: :class:`ObjectInstance` and its :class:`Placement`.

Conventions shared by the generated families and PartNet-Mobility folders:

* The object frame has z up, its origin at the middle of the footprint; an object stands on
  the table when its lowest point is at z = 0 of that frame (``rest_z`` says where it is).
* The front of the object (lid free edge, toilet seat, spout) faces the robot once the task's
  base yaw (``PLACEMENT_NOISE[task].base_yaw_rad``) is applied: laptop and faucet front along
  -x, bucket handle rests down along +x (yaw pi turns it to the robot), toilet front along -y
  (yaw -pi/2 turns it to the robot).
* One functional joint. ``progress(q)`` is 0 at ``start_q`` and 1 at ``done_q``:

  ========  ===========================  ==========================================
  task      start_q                      done_q (progress 1)
  ========  ===========================  ==========================================
  laptop    lid 0.2 rad open             lid pi/2 open (upright)
  toilet    lid 0.25 rad open            lid pi/2 open (upright)
  faucet    handle at 0                  handle turned pi/2; the benchmark's success
                                         (> 1.5 rad) is progress > 0.955
  bucket    handle down (on its stop)    handle up (q = 0); either side counts
  ========  ===========================  ==========================================
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from stages.core.errors import ConfigError, UnknownNameError
from stages.sim.layout import BIG_WORKSPACE_SCALE, PLACEMENT_NOISE, ROBOT_BASE_POS

SPLITS: tuple[str, ...] = ("train", "test")
N_INSTANCES: dict[str, int] = {"train": 20, "test": 12}

# Bump when any generator's output changes: the cache folder is keyed by it.
GENERATOR_VERSION = 1

LAPTOP_START_Q = 0.2
TOILET_START_Q = 0.25
LID_DONE_Q = np.pi / 2
FAUCET_TARGET_RAD = np.pi / 2
FAUCET_SUCCESS_RAD = 1.5  # dexart-benchmark.md
JOINT_FRICTION_NM = 0.5  # pybullet-physics.md: a velocity motor with 0.5 N m acts as friction

GRAVITY_MPS2 = 9.81
# A lid's weight about its hinge at the start state may use this share of the joint friction,
# so the lid stays where an episode starts it.
HOLD_SHARE = 0.85


def holding_mass_kg(lever_m: float, start_q: float, friction_nm: float = JOINT_FRICTION_NM) -> float:
    """The heaviest lid whose centre ``lever_m`` from the hinge the joint friction holds at ``start_q``."""
    return HOLD_SHARE * friction_nm / (GRAVITY_MPS2 * lever_m * np.cos(start_q))


# Where the functional part works, in the robot base frame: the midpoint of the goal point's
# path from start to done sits this far in front of the robot (DexArt objects stand about
# 0.4-0.6 m in front of the base). The toilet is closer because its lid swings far and high.
REACH_X_M: dict[str, float] = {"laptop": 0.45, "faucet": 0.45, "bucket": 0.45, "toilet": 0.42}


def check_split(split: str) -> str:
    """Return ``split`` if known, else raise a one-line error listing the splits."""
    if split not in SPLITS:
        raise UnknownNameError(f"unknown split {split!r}; expected one of {', '.join(SPLITS)}")
    return split


def instance_count(split: str, objects_dir: Path | None = None) -> int:
    """Instances in ``split``: the generated families' count, or the objects of a folder's split."""
    check_split(split)
    if objects_dir is None:
        return N_INSTANCES[split]
    from stages.sim.objects.partnet import object_folders

    return len(object_folders(Path(objects_dir), split)[1])


def check_instances(split: str, instances: Sequence[int], objects_dir: Path | None = None) -> tuple[int, ...]:
    """Return ``instances`` if every one is an index of ``split``, else raise a one-line error."""
    count = instance_count(split, objects_dir)
    bad = [i for i in instances if not 0 <= i < count]
    if bad:
        raise ConfigError(f"instance {bad[0]} is out of range for the {split} split; "
                          f"expected 0 to {count - 1}")
    return tuple(instances)


def cache_root() -> Path:
    """Root of generated assets: ``$DEX_CACHE``, default ``~/.cache/dex``."""
    return Path(os.environ.get("DEX_CACHE") or "~/.cache/dex").expanduser()


@dataclass(frozen=True)
class Placement:
    """Where an object stands: a nominal pose in the robot base frame and its noise."""

    nominal_xyz_robot: tuple[float, float, float]  # object origin; z puts it on the table top
    base_yaw_rad: float
    position_noise_m: float  # half-width of the uniform xy noise
    yaw_noise_rad: float  # half-width of the uniform yaw noise

    @classmethod
    def for_task(cls, task: str, xyz_robot: ArrayLike) -> Placement:
        noise = PLACEMENT_NOISE[task]
        x, y, z = (round(float(v), 6) + 0.0 for v in np.asarray(xyz_robot, dtype=float))  # no -0.0
        return cls((x, y, z), float(noise.base_yaw_rad), float(noise.position_m),
                   float(noise.yaw_rad))

    def sample(self, rng: np.random.Generator, big: bool = False) -> tuple[np.ndarray, float]:
        """A placement ``(xyz_robot, yaw_rad)``; ``big`` widens x and y by BIG_WORKSPACE_SCALE."""
        scale = BIG_WORKSPACE_SCALE if big else 1.0
        dxy = rng.uniform(-1.0, 1.0, size=2) * self.position_noise_m * scale
        dyaw = rng.uniform(-1.0, 1.0) * self.yaw_noise_rad
        xyz = np.asarray(self.nominal_xyz_robot, dtype=float) + np.array([dxy[0], dxy[1], 0.0])
        return xyz, float(self.base_yaw_rad + dyaw)


@dataclass(frozen=True)
class ObjectInstance:
    """One articulated object ready to load: its URDF and what a task needs to know about it.

    Load it with pybullet as ``loadURDF(urdf_path, useFixedBase=fixed_base,
    globalScaling=scale)`` (or :func:`stages.sim.objects.spawner.spawn`). Lengths here
    (``goal_point_local``, placement) are already scaled.
    """

    task: str
    split: str
    index: int
    name: str  # "laptop-train-003", or the PartNet-Mobility folder name
    params: dict[str, Any]  # shape parameters (JSON values)
    urdf_path: Path
    fixed_base: bool  # False for the bucket: a free body (heavy body, light handle)
    functional_link: str
    functional_joint: str
    joint_range: tuple[float, float]  # (lower, upper) in rad (m for a prismatic joint)
    start_q: float
    done_q: float
    progress_kind: str  # "linear": (q - start) / (done - start); "symmetric": 1 - |q - done| / |start - done|
    goal_point_local: tuple[float, float, float]  # the red ball, in the functional link frame
    joint_friction_nm: float
    placement: Placement
    rest_z: float = 0.0  # lowest point of the object at start_q, in its (scaled) frame
    scale: float = 1.0  # pybullet globalScaling
    source: str = "generated"  # "generated" or "partnet"
    extra: dict[str, Any] = field(default_factory=dict)

    def progress(self, q: ArrayLike) -> float | np.ndarray:
        """Task progress of joint position(s) ``q``, clipped to [0, 1]."""
        q = np.asarray(q, dtype=float)
        span = self.done_q - self.start_q
        if self.progress_kind == "symmetric":
            p = 1.0 - np.abs(q - self.done_q) / abs(span)
        else:
            p = (q - self.start_q) / span
        p = np.clip(p, 0.0, 1.0)
        return float(p) if p.ndim == 0 else p

    def sample_placement(self, rng: np.random.Generator, big: bool = False) -> tuple[np.ndarray, float]:
        """A random placement ``(xyz_robot, yaw_rad)``, see :meth:`Placement.sample`."""
        return self.placement.sample(rng, big=big)

    @property
    def folder(self) -> Path:
        return self.urdf_path.parent


def nominal_xyz_robot(task: str, goal_start_obj: ArrayLike, goal_done_obj: ArrayLike,
                      rest_z: float) -> np.ndarray:
    """Object origin in the robot frame that puts the goal path's midpoint at ``REACH_X_M``.

    Args:
        task: the task (its base yaw turns the object).
        goal_start_obj: goal point at the start state, object frame.
        goal_done_obj: goal point at the done state, object frame.
        rest_z: lowest point of the object in its frame; it is lifted onto the table top.
    """
    yaw = PLACEMENT_NOISE[task].base_yaw_rad
    c, s = np.cos(yaw), np.sin(yaw)
    mid = (np.asarray(goal_start_obj, float) + np.asarray(goal_done_obj, float)) / 2
    mid_xy = np.array([c * mid[0] - s * mid[1], s * mid[0] + c * mid[1]])
    table_z = -ROBOT_BASE_POS[task][2]
    return np.array([REACH_X_M[task] - mid_xy[0], -mid_xy[1], table_z - rest_z])
