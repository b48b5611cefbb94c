"""Batched arm IK: success on reachable targets, checked by pybullet's forward kinematics."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stages.grasping.ik import ArmIK, rotation_errors, solve_first_reachable
from stages.sim.robots.kinematics import ARM_LOWER, ARM_UPPER

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def ik() -> ArmIK:
    """The solver as `dex solve-ik` runs it by default (its rounds and seeds per round)."""
    from stages.solve_ik import SolveIKConfig

    fields = SolveIKConfig.__dataclass_fields__
    return ArmIK(rounds=fields["rounds"].default, seeds_per_round=fields["seeds_per_round"].default)


@pytest.fixture(scope="module")
def robot():
    from stages.sim.bullet import p
    from stages.sim.robots.xarm_allegro import Robot

    client = p.connect(p.DIRECT)
    yield Robot.load(client, base_pos=(-0.5, 0.0, 0.3))
    p.disconnect(client)


def test_solves_reachable_targets_verified_in_pybullet(ik, robot):
    # Targets: random arm configurations within the limits, through pybullet's forward kinematics
    # (not the solver's own model); the solver starts from its seeds, never from these.
    rng = np.random.default_rng(2024)
    truth = rng.uniform(ARM_LOWER, ARM_UPPER, size=(200, 6))
    targets = robot.palm_poses(truth)
    result = ik.solve(targets)
    assert result.success.mean() >= 0.99
    solved = result.qpos[result.success]
    assert np.all((solved >= ARM_LOWER - 1e-9) & (solved <= ARM_UPPER + 1e-9))
    reached = robot.palm_poses(solved)
    goal = targets[result.success]
    position_error = np.linalg.norm(reached[:, :3, 3] - goal[:, :3, 3], axis=1)
    rotation_error = rotation_errors(reached, goal)
    assert position_error.max() < 1e-3
    assert np.degrees(rotation_error.max()) < 0.5
    # The reported errors are those of the solution.
    np.testing.assert_allclose(result.position_error_m[result.success], position_error, atol=1e-5)
    assert np.all(result.rotation_error_rad[result.success] < 2e-3)


def test_reference_keeps_the_solution_near_it(ik):
    q0 = np.array([[0.1, 0.1, -1.1, 0.2, 1.0, 0.3]])
    target = ik.forward(q0)
    target[0, :3, 3] += [0.0, 0.0, 0.03]  # a short move up, as a pre-grasp after its grasp
    result = ik.solve(target, reference=q0)
    assert result.success[0]
    assert np.abs(result.qpos[0] - q0[0]).max() < 0.3


def test_unreachable_target_fails_cleanly(ik):
    far = np.eye(4)[None].copy()
    far[0, :3, 3] = (2.0, 0.0, 0.3)
    result = ik.solve(far)
    assert not result.success[0]
    assert np.isnan(result.qpos).all() and np.isnan(result.position_error_m[0])


def test_same_seed_same_solutions():
    targets = ArmIK().forward(np.random.default_rng(5).uniform(ARM_LOWER, ARM_UPPER, size=(10, 6)))
    first, second = ArmIK(seed=3).solve(targets), ArmIK(seed=3).solve(targets)
    np.testing.assert_array_equal(first.qpos, second.qpos)


def test_first_reachable_in_rank_order_wins(ik):
    q = np.array([[0.0, 0.2, -1.0, 0.0, 0.8, 0.0], [0.3, 0.1, -0.9, 0.1, 0.9, 0.2]])
    reachable = ik.forward(q)
    far = np.eye(4)
    far[:3, 3] = (2.0, 0.0, 0.3)
    palm = np.stack([reachable[0], far, reachable[1]])  # candidates 0, 1, 2
    pregrasp = palm.copy()
    pregrasp[:, :3, 3] -= 0.05 * palm[:, :3, 0]
    result = solve_first_reachable(ik, palm, pregrasp, order=np.array([1, 2, 0]), batch=2)
    assert result.candidate == 2 and result.tried == 2
    np.testing.assert_allclose(ik.forward(result.grasp_arm_qpos[None])[0], palm[2], atol=1e-3)
    np.testing.assert_allclose(ik.forward(result.pregrasp_arm_qpos[None])[0], pregrasp[2], atol=1e-3)
    none = solve_first_reachable(ik, palm, pregrasp, order=np.array([1]))
    assert none.candidate == -1 and np.isnan(none.grasp_arm_qpos).all()


class _ArmsNear:
    """A stand-in arm checker: an arm collides when its link4 is within 1 cm of a listed point."""

    def __init__(self, points: np.ndarray) -> None:
        self.points = points
        self.calls = 0

    def collides(self, link_poses: dict[str, np.ndarray]) -> np.ndarray:
        self.calls += 1
        at = link_poses["link4"][:, :3, 3]
        return np.linalg.norm(at[:, None] - self.points[None], axis=2).min(axis=1) < 0.01


def test_first_reachable_passes_over_arms_that_touch_the_scene(ik):
    """Candidates 0..5 in one batch: 1's grasp and 2's pre-grasp are unreachable, the arms of 0,
    3 and 5 touch the scene, so 4 wins (with its own pre-grasp: the bookkeeping skips the rows of
    1 and 2); 0 and 3 count as passed over, 5 (ranked after the winner) does not."""
    q = np.array([[0.0, 0.2, -1.0, 0.0, 0.8, 0.0], [0.3, 0.1, -0.9, 0.1, 0.9, 0.2],
                  [-0.3, 0.1, -0.9, 0.1, 0.9, -0.2], [0.5, 0.3, -1.1, 0.0, 0.9, 0.0],
                  [-0.5, 0.3, -1.1, 0.0, 0.9, 0.0], [0.2, 0.4, -1.2, 0.0, 0.8, 0.1]])
    palm = ik.forward(q)
    pregrasp = palm.copy()
    pregrasp[:, :3, 3] -= 0.05 * palm[:, :3, 0]
    palm[1, :3, 3] = (2.0, 0.0, 0.3)  # out of reach
    pregrasp[2, :3, 3] = (2.0, 0.0, 0.3)
    plain = solve_first_reachable(ik, palm, pregrasp, order=np.arange(6), batch=6)
    assert plain.candidate == 0 and plain.arm_collisions == 0
    link4 = lambda k: ik.link_poses(ik.solve(palm[k : k + 1]).qpos)["link4"][0, :3, 3]  # noqa: E731
    checker = _ArmsNear(np.stack([link4(0), link4(3), link4(5)]))
    result = solve_first_reachable(ik, palm, pregrasp, order=np.arange(6), batch=6, arm_check=checker)
    assert result.candidate == 4 and result.arm_collisions == 2
    np.testing.assert_allclose(ik.forward(result.grasp_arm_qpos[None])[0], palm[4], atol=1e-3)
    np.testing.assert_allclose(ik.forward(result.pregrasp_arm_qpos[None])[0], pregrasp[4], atol=1e-3)
    assert not checker.collides(ik.link_poses(result.grasp_arm_qpos[None]))[0]
    # One candidate per batch gives the same winner and the same count.
    one = solve_first_reachable(ik, palm, pregrasp, order=np.arange(6), batch=1, arm_check=checker)
    assert (one.candidate, one.arm_collisions) == (4, 2)
    np.testing.assert_allclose(ik.forward(one.pregrasp_arm_qpos[None])[0], pregrasp[4], atol=1e-3)
