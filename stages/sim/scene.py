"""Snapshots of a placed scene: object placement, robot pose and both cameras' clouds.

A placement is drawn from a generator seeded by ``(task, split, instance, seed)`` alone
(:func:`placement_rng`), so the same four numbers place the object identically in every stage
that builds this scene (data generation, grasp planning, the task environments).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from stages.core.seeding import rng_for
from stages.sim.cameras import Camera, crop_box, initial_camera, object_crop_box, rl_camera
from stages.sim.objects import get_instance
from stages.sim.pointcloud import sample_cloud
from stages.sim.world import HOME_QPOS, RETRACTED_QPOS, World


def placement_rng(task: str, split: str, instance: int, seed: int) -> np.random.Generator:
    """The generator that places ``instance`` for placement seed ``seed``."""
    return rng_for("placement", task, split, instance, seed)


@dataclass
class SceneSnapshot:
    """One placed scene as both cameras saw it (robot base frame throughout)."""

    task: str
    split: str
    instance: int
    seed: int
    object_xyz: NDArray[np.float64]  # object origin
    object_yaw_rad: float
    robot_qpos: NDArray[np.float64]  # (22,) while the RL camera looks (the initial camera sees
    # the robot retracted, RETRACTED_QPOS)
    initial_camera: Camera
    initial_points: NDArray[np.float32]  # (M, 3) the initial camera's points near the object
    initial_labels: NDArray[np.int8]
    rl_camera: Camera
    rl_points: NDArray[np.float32]  # (512, 3) cropped, resampled, noisy observation
    rl_labels: NDArray[np.int8]
    imagined_points: NDArray[np.float32]  # (96, 3) hand points from the robot model
    goal_point: NDArray[np.float64]  # (3,) the functional part's goal point


def capture_demo_scene(task: str, split: str, instance: int, seed: int, *, big: bool = False,
                       robot_qpos: NDArray[np.float64] | None = None,
                       objects_dir: Path | None = None) -> SceneSnapshot:
    """Build the world of ``instance``, place it for ``seed``, pose the robot and render both clouds.

    ``objects_dir`` reads the instance from a folder of PartNet-Mobility objects instead of the
    generated family (docs/objects.md).
    """
    inst = get_instance(task, split, instance, objects_dir=objects_dir)
    rng = placement_rng(task, split, instance, seed)
    xyz, yaw = inst.sample_placement(rng, big=big)
    qpos = np.asarray(HOME_QPOS if robot_qpos is None else robot_qpos, dtype=float)
    with World(task, inst) as world:
        world.place_object(xyz, yaw)
        assert world.robot is not None
        world.robot.reset_joints(RETRACTED_QPOS)
        init_cam = initial_camera(task, target=xyz + np.array([0.0, 0.0, 0.1])).jittered(rng)
        # TinyRenderer for the 320x240 view: as fast as the sampled path there, and it sees the table
        # too, which grasp collision checks need.
        init_pts, init_lab = world.cloud(init_cam, fast=False)
        near = object_crop_box(task, xyz).contains(init_pts)
        init_pts, init_lab = init_pts[near], init_lab[near]
        world.robot.reset_joints(qpos)
        rl_cam = rl_camera(task).jittered(rng)
        pts, lab = world.cloud(rl_cam)
        rl_pts, rl_lab = sample_cloud(pts, lab, rng, box=crop_box(task))
        imagined = world.robot.imagined_points().astype(np.float32)
        goal = world.goal_point()
    return SceneSnapshot(task, split, instance, seed, np.asarray(xyz), float(yaw), qpos, init_cam,
                         init_pts, init_lab, rl_cam, rl_pts, rl_lab, imagined, goal)
