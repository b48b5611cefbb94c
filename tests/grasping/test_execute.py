"""Executing planned grasps in simulation: pre-grasp -> approach -> close the hand.

A few test placements are planned with the ground-truth functional part (the trained
segmentation models are not in the repository) and executed in the env's physics.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator

import numpy as np
import pytest

from stages.core.errors import ConfigError
from stages.grasping.execute import (
    ExecuteSettings,
    GraspExecution,
    execute_grasp,
    place_for_execution,
)
from stages.grasping.planning import PlanSpec, close_worker, plan_one
from stages.sim.objects import get_instance
from stages.sim.robots.kinematics import FINGERS
from stages.sim.world import RETRACTED_QPOS, World

# (task, placement): grasps the bench executes with two or more finger groups on the part.
GOOD = [("faucet", 0), ("bucket", 1)]


@functools.cache
def _planned(task: str, k: int):
    spec = PlanSpec(task, "test", n=24)
    try:
        row, plan = plan_one(spec, k)
    finally:
        close_worker()
    assert plan.valid, f"{task} placement {k} found no grasp"
    return row, plan


@pytest.fixture
def world_for() -> Iterator:
    """Factory: a world of the placement's instance with its object placed for execution."""
    worlds: list[World] = []

    def make(task: str, row: dict) -> World:
        inst = get_instance(task, "test", int(row["instance"]))
        world = World(task, inst)
        worlds.append(world)
        place_for_execution(world, row["object_xyz"], row["object_yaw"])
        return world

    yield make
    for world in worlds:
        world.close()


@pytest.mark.parametrize(("task", "k"), GOOD)
def test_a_planned_grasp_holds_the_functional_part(world_for, task: str, k: int) -> None:
    row, plan = _planned(task, k)
    world = world_for(task, row)
    result = execute_grasp(world, plan.pregrasp_qpos, plan.grasp_qpos, plan.hand_type)
    assert isinstance(result, GraspExecution)
    assert result.grasped and len(result.finger_groups) >= 2
    assert set(result.finger_groups) <= set(result.touched_groups) <= set(FINGERS)
    assert result.finger_groups == tuple(f for f in FINGERS if f in result.finger_groups)
    # The plan's pre-grasp starts clear of the object and the arm reaches the grasp.
    assert result.pregrasp_clearance_m > 0
    assert result.palm_error_m < 0.03
    assert not result.knocked and result.arm_links == 0
    s = ExecuteSettings()
    dt = world.physics.time_step_s * world.physics.substeps
    expected = sum(round(t / dt) for t in (s.approach_s, s.settle_s, s.close_s, s.hold_s))
    assert result.steps == expected


def test_execution_repeats_exactly(world_for) -> None:
    task, k = GOOD[0]
    row, plan = _planned(task, k)
    world = world_for(task, row)
    first = execute_grasp(world, plan.pregrasp_qpos, plan.grasp_qpos, plan.hand_type)
    place_for_execution(world, row["object_xyz"], row["object_yaw"])
    again = execute_grasp(world, plan.pregrasp_qpos, plan.grasp_qpos, plan.hand_type)
    assert again == first


def test_a_hand_far_above_the_object_touches_nothing(world_for) -> None:
    task, k = GOOD[0]
    row, plan = _planned(task, k)
    world = world_for(task, row)
    # The arm folded up and back (palm 0.44 m up, 0.15 m in front of the base), the hand at B.
    away = np.concatenate([RETRACTED_QPOS[:6], plan.grasp_qpos[6:]])
    result = execute_grasp(world, away, away, plan.hand_type)
    assert result.finger_groups == () and result.touched_groups == ()
    assert not result.grasped and not result.palm
    assert result.approach_contacts == () and not result.approach_body_contact
    assert result.grasp_clearance_m > 0.04 and result.part_moved < 1e-3 and not result.knocked


def test_an_invalid_plan_is_refused(world_for) -> None:
    task, k = GOOD[0]
    row, plan = _planned(task, k)
    world = world_for(task, row)
    with pytest.raises(ConfigError, match="22 finite joint values"):
        execute_grasp(world, np.full(22, np.nan), plan.grasp_qpos)
    with pytest.raises(ConfigError, match="22 finite joint values"):
        execute_grasp(world, plan.pregrasp_qpos, plan.grasp_qpos[:6])
    with pytest.raises(ConfigError, match="must be >= 0"):
        ExecuteSettings(close_s=-1.0)
    with pytest.raises(ConfigError, match="press_s must be a finite number"):
        ExecuteSettings(press_s=float("nan"))
