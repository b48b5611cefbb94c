"""Batched arm inverse kinematics: xArm6 joints that put the palm frame on a target pose.

The hand is mounted on link6, so the arm's end frame is the palm frame ``PALM_CENTER_LINK`` (the
frame every ``palm_pose`` of dex names); the hand joints B do not move it. The solver is
pytorch-kinematics' damped least-squares ``PseudoInverseIK`` in float64 on the serial chain
``link_base`` -> ``palm_center``, within the arm's joint limits. Each round tries every target
from several seeds at once; targets no seed solved get fresh seeds in the next round. Of the
seeds that converged, the one closest to a reference configuration wins (the previous solution
for a pre-grasp, so the approach is a short move), which makes the answer deterministic.
:func:`solve_first_reachable` tries a scene's candidates in rank order and, given an
:class:`~stages.grasping.collision.ArmCloudChecker`, passes over those whose arm touches the
scene cloud at the grasp or the pre-grasp.

Example:
    >>> ik = ArmIK()
    >>> targets = ik.forward(np.array([[0.3, 0.2, -1.0, 0.0, 0.8, 0.0]]))  # (N, 4, 4) palm poses
    >>> result = ik.solve(targets)
    >>> result.success.tolist(), result.qpos.shape
    ([True], (1, 6))
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pytorch_kinematics as pk
import torch
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from stages.core.seeding import rng_for
from stages.sim.robots.kinematics import (
    ARM_JOINT_NAMES,
    ARM_LOWER,
    ARM_UPPER,
    PALM_CENTER_LINK,
    ROBOT_URDF,
    urdf_bytes_for_pk,
)

if TYPE_CHECKING:
    from stages.grasping.collision import ArmCloudChecker

log = logging.getLogger(__name__)

# Seeds every first round starts from: the arm reaching forward with the palm down, elbow up,
# turned to either side, and folded up and back (dex's home and retracted poses).
_FIXED_SEEDS = np.array(
    [
        [0.0, 0.2, -1.0, 0.0, 0.8, 0.0],
        [0.0, -1.5, -0.5, 0.0, 1.5, 0.0],
        [0.0, 0.2, -1.0, 0.0, 0.8, np.pi],
        [0.6, 0.2, -1.0, 0.0, 0.8, 0.0],
        [-0.6, 0.2, -1.0, 0.0, 0.8, 0.0],
        [0.0, 0.0, -1.5, 0.0, 1.5, 0.0],
    ]
)
# Random seeds are drawn over +-pi on the joints that turn 2 pi either way: the same poses, and
# the solver wraps its answer into the limits anyway.
_SEED_LOWER = np.maximum(ARM_LOWER, -np.pi)
_SEED_UPPER = np.minimum(ARM_UPPER, np.pi)


@dataclass(frozen=True)
class IKResult:
    """Solutions of a batch of targets.

    Attributes:
        qpos: (N, 6) arm joints in ``ARM_JOINT_NAMES`` order (NaN where no seed converged).
        success: (N,) a seed converged within both tolerances.
        position_error_m: (N,) palm position error of ``qpos`` by forward kinematics.
        rotation_error_rad: (N,) palm rotation error (angle of the residual rotation).
    """

    qpos: NDArray[np.float64]
    success: NDArray[np.bool_]
    position_error_m: NDArray[np.float64]
    rotation_error_rad: NDArray[np.float64]


class ArmIK:
    """Batched IK of the xArm6 for palm-frame targets.

    Args:
        seeds_per_round: seeds tried per target in one batched solve.
        rounds: most rounds; later rounds retry only the unsolved targets with new seeds.
        position_tolerance_m: convergence threshold on the palm position.
        rotation_tolerance_rad: convergence threshold on the palm rotation.
        max_iterations: solver iterations per round.
        seed: root of the random seeds (deterministic results).
    """

    def __init__(
        self,
        seeds_per_round: int = 8,
        rounds: int = 8,
        position_tolerance_m: float = 1e-4,
        rotation_tolerance_rad: float = 1e-3,
        max_iterations: int = 50,
        seed: int = 0,
    ) -> None:
        chain = pk.build_chain_from_urdf(urdf_bytes_for_pk(ROBOT_URDF))
        self.chain = pk.SerialChain(chain, PALM_CENTER_LINK, "link_base").to(dtype=torch.float64)
        names = self.chain.get_joint_parameter_names()
        if tuple(names) != ARM_JOINT_NAMES:
            raise ValueError(f"arm chain joints {names} differ from {ARM_JOINT_NAMES}")
        self.seeds_per_round = seeds_per_round
        self.rounds = rounds
        self.position_tolerance_m = position_tolerance_m
        self.rotation_tolerance_rad = rotation_tolerance_rad
        self.max_iterations = max_iterations
        self.seed = seed
        self._limits = torch.tensor(np.stack([ARM_LOWER, ARM_UPPER], axis=1))

    def forward(self, qpos: NDArray[np.floating]) -> NDArray[np.float64]:
        """(N, 4, 4) palm poses of arm joints (N, 6)."""
        q = torch.as_tensor(np.asarray(qpos, dtype=np.float64))
        return self.chain.forward_kinematics(q).get_matrix().numpy()

    def link_poses(self, qpos: NDArray[np.floating]) -> dict[str, NDArray[np.float64]]:
        """Every frame of the arm chain (``link_base`` .. ``link6``, ``palm``, ``palm_center``) as
        (N, 4, 4) robot-base poses for arm joints (N, 6)."""
        q = torch.as_tensor(np.asarray(qpos, dtype=np.float64))
        frames = self.chain.forward_kinematics(q, end_only=False)
        return {name: frame.get_matrix().numpy() for name, frame in frames.items()}

    def _seeds(self, n: int, round_index: int, extra: NDArray[np.float64] | None) -> NDArray[np.float64]:
        """(n, seeds_per_round, 6): the fixed seeds and ``extra`` first in round 0, then random."""
        rng = rng_for("arm-ik", self.seed, round_index)
        seeds = rng.uniform(_SEED_LOWER, _SEED_UPPER, size=(n, self.seeds_per_round, 6))
        if round_index == 0:
            head = np.broadcast_to(_FIXED_SEEDS, (n, *_FIXED_SEEDS.shape))
            if extra is not None:
                head = np.concatenate([extra[:, None], head], axis=1)
            k = min(head.shape[1], self.seeds_per_round)
            seeds[:, :k] = head[:, :k]
        return seeds

    def solve(self, targets: NDArray[np.floating], reference: NDArray[np.floating] | None = None) -> IKResult:
        """Arm joints for palm-frame targets.

        Args:
            targets: (N, 4, 4) palm poses, robot base frame.
            reference: (N, 6) configurations to stay near (tried first as seeds, and the
                nearest converged seed wins); the first fixed seed (home) when omitted.

        Returns:
            One solution per target.
        """
        targets = np.asarray(targets, dtype=np.float64)
        n = len(targets)
        ref = np.broadcast_to(_FIXED_SEEDS[0], (n, 6)) if reference is None else np.asarray(reference, float)
        qpos = np.full((n, 6), np.nan)
        success = np.zeros(n, dtype=bool)
        for round_index in range(self.rounds):
            todo = np.flatnonzero(~success)
            if len(todo) == 0:
                break
            seeds = self._seeds(len(todo), round_index, None if reference is None else ref[todo])
            solver = pk.PseudoInverseIK(
                self.chain,
                retry_configs=torch.as_tensor(seeds[0]),
                joint_limits=self._limits,
                pos_tolerance=self.position_tolerance_m,
                rot_tolerance=self.rotation_tolerance_rad,
                max_iterations=self.max_iterations,
                early_stopping_any_converged=True,
                early_stopping_no_improvement="all",
            )
            # The constructor checks a (seeds, 6) shape; solve() also takes per-target seeds.
            solver.initial_config = torch.as_tensor(seeds)
            solution = solver.solve(pk.Transform3d(matrix=torch.as_tensor(targets[todo])))
            converged = solution.converged.numpy()  # (len(todo), seeds)
            candidates = solution.solutions.numpy()
            distance = np.linalg.norm(candidates - ref[todo, None], axis=-1)
            distance[~converged] = np.inf
            best = distance.argmin(axis=1)
            solved = converged.any(axis=1)
            qpos[todo[solved]] = candidates[solved, best[solved]]
            success[todo[solved]] = True
            log.debug("IK round %d: %d of %d solved", round_index, int(solved.sum()), len(todo))
        position_error, rotation_error = self.pose_errors(qpos, targets)
        return IKResult(qpos, success, position_error, rotation_error)

    def pose_errors(self, qpos: NDArray[np.floating], targets: NDArray[np.floating]
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Position and rotation errors of ``qpos`` against ``targets`` (NaN where qpos is)."""
        qpos = np.asarray(qpos, dtype=np.float64)
        ok = np.all(np.isfinite(qpos), axis=1)
        position, rotation = np.full(len(qpos), np.nan), np.full(len(qpos), np.nan)
        if ok.any():
            reached = self.forward(qpos[ok])
            goal = np.asarray(targets, dtype=np.float64)[ok]
            position[ok] = np.linalg.norm(reached[:, :3, 3] - goal[:, :3, 3], axis=1)
            rotation[ok] = rotation_errors(reached, goal)
        return position, rotation


def rotation_errors(a: NDArray[np.floating], b: NDArray[np.floating]) -> NDArray[np.float64]:
    """(n,) angle (rad) between the rotations of (n, 4, 4) or (n, 3, 3) poses ``a`` and ``b``."""
    residual = np.einsum("nji,njk->nik", np.asarray(a)[:, :3, :3], np.asarray(b)[:, :3, :3])
    # The rotation vector's length; arccos of the trace loses precision near zero.
    return Rotation.from_matrix(residual).magnitude()


@dataclass(frozen=True)
class GraspIK:
    """The first reachable candidate of one scene and its arm solutions.

    Attributes:
        candidate: index of the candidate solved, -1 if none was reachable.
        grasp_arm_qpos: (6,) arm joints at the grasp (NaN when none).
        pregrasp_arm_qpos: (6,) arm joints at the pre-grasp, solved from the grasp's.
        position_error_m: the grasp's palm position error.
        rotation_error_rad: the grasp's palm rotation error.
        tried: candidates tried.
        arm_collisions: candidates passed over (ranked before the winner, or all when none won)
            because the arm touched the scene at the grasp or the pre-grasp.
    """

    candidate: int
    grasp_arm_qpos: NDArray[np.float64]
    pregrasp_arm_qpos: NDArray[np.float64]
    position_error_m: float
    rotation_error_rad: float
    tried: int
    arm_collisions: int = 0


def solve_first_reachable(
    ik: ArmIK,
    palm_pose: NDArray[np.floating],
    pregrasp_palm_pose: NDArray[np.floating],
    order: NDArray[np.integer],
    batch: int = 8,
    arm_check: ArmCloudChecker | None = None,
) -> GraspIK:
    """Try candidates in rank order until the grasp and its pre-grasp are both reachable (and,
    with ``arm_check``, the arm at both is clear of the scene cloud).

    Candidates are solved ``batch`` at a time (one batched solve each), so a scene whose best
    candidate is reachable costs one small solve.

    Args:
        ik: the solver.
        palm_pose: (K, 4, 4) grasp palm poses of all candidates.
        pregrasp_palm_pose: (K, 4, 4) their pre-grasp palm poses.
        order: candidate indices, best first.
        batch: candidates per solve.
        arm_check: the scene cloud's arm checker; None checks no arm collisions.

    Returns:
        The first candidate in ``order`` with both solutions, or ``candidate`` -1.
    """
    none = np.full(6, np.nan)
    order = np.asarray(order, dtype=np.intp)
    collisions = 0
    for start in range(0, len(order), batch):
        chunk = order[start : start + batch]
        grasp = ik.solve(palm_pose[chunk])
        reached = np.flatnonzero(grasp.success)
        if len(reached) == 0:
            continue
        # The pre-grasp seeds from (and stays near) its grasp's solution: a short approach.
        pregrasp = ik.solve(pregrasp_palm_pose[chunk[reached]], reference=grasp.qpos[reached])
        both = reached[pregrasp.success]
        both_k = np.flatnonzero(pregrasp.success)  # rows of ``pregrasp`` for ``both``
        if arm_check is not None and len(both):
            # One forward kinematics and one check for the grasps and their pre-grasps.
            hits = arm_check.collides(ik.link_poses(np.concatenate([grasp.qpos[both],
                                                                    pregrasp.qpos[both_k]])))
            clear = ~(hits[: len(both)] | hits[len(both):])
            # Passed over: the colliding ones ranked before the first clear one (or all).
            first = int(np.argmax(clear)) if clear.any() else len(clear)
            collisions += int((~clear[:first]).sum())
            both, both_k = both[clear], both_k[clear]
        if len(both) == 0:
            continue
        j, k = both[0], both_k[0]
        return GraspIK(int(chunk[j]), grasp.qpos[j], pregrasp.qpos[k], float(grasp.position_error_m[j]),
                       float(grasp.rotation_error_rad[j]), start + j + 1, collisions)
    return GraspIK(-1, none, none, float("nan"), float("nan"), len(order), collisions)
