"""The 22-D action into joint targets, as DexArt does it.

``action[:6]`` is a palm twist, linear then angular (robot base frame), scaled by
``ControlConfig.max_linear_mps`` and ``max_angular_radps``; damped least squares on the arm
Jacobian turns it into arm joint velocities, clipped to ``max_arm_qvel_radps``, and the arm
target is ``q + qvel * dt`` with ``dt`` the control period. ``action[6:]`` are the 16 hand joint
targets, ``-1`` to ``1`` mapped linearly onto each joint's range. Actions outside ``[-1, 1]`` are
clipped first.

The arm Jacobian comes from pybullet's ``calculateJacobian`` (about 15 us); the rest is a
6x6 solve.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stages.core.errors import ConfigError
from stages.sim.tasks.config import ControlConfig

ARM_DOF = 6
HAND_DOF = 16
ACTION_DIM = ARM_DOF + HAND_DOF


def check_action(action: ArrayLike) -> NDArray[np.float64]:
    """The action as a (22,) float array, clipped to [-1, 1]; NaN or inf raise ConfigError."""
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.shape != (ACTION_DIM,):
        raise ConfigError(f"action must have {ACTION_DIM} values (6 palm twist + 16 hand), got "
                          f"shape {np.shape(action)}")
    bad = np.flatnonzero(~np.isfinite(a))
    if len(bad):
        raise ConfigError(f"action has NaN or inf at indices {bad.tolist()}; the policy's "
                          "outputs diverged, check its last update")
    return np.clip(a, -1.0, 1.0)


def twist_from_action(action: NDArray[np.float64], cfg: ControlConfig) -> NDArray[np.float64]:
    """(6,) palm twist (m/s, rad/s) of a clipped action."""
    return np.concatenate([action[:3] * cfg.max_linear_mps, action[3:6] * cfg.max_angular_radps])


def action_from_twist(twist: ArrayLike, cfg: ControlConfig) -> NDArray[np.float64]:
    """(6,) twist part of an action that asks for ``twist`` (clipped to the limits)."""
    t = np.asarray(twist, dtype=np.float64)
    scaled = np.concatenate([t[:3] / cfg.max_linear_mps, t[3:6] / cfg.max_angular_radps])
    return np.clip(scaled, -1.0, 1.0)


def arm_qvel(twist: NDArray[np.float64], jacobian: NDArray[np.float64],
             cfg: ControlConfig) -> NDArray[np.float64]:
    """Damped least squares: the arm joint velocities that best make ``twist``, clipped.

    Args:
        twist: (6,) linear then angular palm velocity, robot base frame.
        jacobian: (6, 6) palm Jacobian, rows linear then angular.
        cfg: damping and velocity limit.
    """
    qvel = damped_least_squares(jacobian, twist, cfg.damping)
    return np.clip(qvel, -cfg.max_arm_qvel_radps, cfg.max_arm_qvel_radps)


def damped_least_squares(jacobian: NDArray[np.float64], v: NDArray[np.float64],
                         damping: float) -> NDArray[np.float64]:
    """The joint step that best moves a frame by ``v``: J^T (J J^T + damping^2 I)^-1 v."""
    jjt = jacobian @ jacobian.T + damping**2 * np.eye(len(jacobian))
    return jacobian.T @ np.linalg.solve(jjt, v)


def hand_targets(action: NDArray[np.float64], lower: ArrayLike, upper: ArrayLike) -> NDArray[np.float64]:
    """(16,) hand joint targets: ``action[6:]`` from [-1, 1] onto [lower, upper]."""
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    return lo + (action[ARM_DOF:] + 1.0) * 0.5 * (hi - lo)


def hand_action(targets: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> NDArray[np.float64]:
    """(16,) hand part of an action whose targets are ``targets`` (inverse of `hand_targets`)."""
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    return np.clip(2.0 * (np.asarray(targets, dtype=np.float64) - lo) / (hi - lo) - 1.0, -1.0, 1.0)
