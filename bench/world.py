"""Simulated-world speed, on one core: physics step, control step + RL cloud, fast vs rendered cloud.

    .venv/bin/python bench/world.py [--tasks laptop faucet] [--steps 500]

For each task: (1) the pybullet step with the 22 robot joints driven and the hand in contact with
the object; (2) one 50 Hz control step (5 substeps of 0.004 s) plus an RL-camera observation cloud
(fast renderer, crop, 512-point resample); (3) the fast cloud's time against TinyRenderer's on the
same scene, as a ratio measured in the same process. Goals: (2) <= 3 ms, (3) >= 5x.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from stages.sim.bullet import p
from stages.sim.cameras import crop_box, initial_camera, rl_camera
from stages.sim.layout import TASKS
from stages.sim.objects import get_instance
from stages.sim.pointcloud import sample_cloud
from stages.sim.robots.kinematics import PALM_CENTER_LINK, HandArmKinematics
from stages.sim.world import HOME_QPOS, World


def _press_hand_on_object(world: World) -> int:
    """Drive the open hand down onto the goal point until it touches the object; return contacts."""
    import torch
    from scipy.optimize import least_squares

    robot = world.robot
    robot.reset_joints(HOME_QPOS)
    kin = HandArmKinematics()
    goal = world.goal_point()
    q0 = robot.joint_positions()

    def residual(arm):
        q = torch.as_tensor(np.concatenate([arm, q0[6:]]))[None]
        pos = kin.frames(q, [PALM_CENTER_LINK])[PALM_CENTER_LINK][0, :3, 3].numpy()
        return pos - (goal + np.array([0.0, 0.0, -0.02]))  # 2 cm into the part: pressing on it

    arm = least_squares(residual, q0[:6], bounds=(robot.lower[:6], robot.upper[:6])).x
    robot.set_targets(np.concatenate([arm, q0[6:]]))
    world.step(400)
    return len(p.getContactPoints(robot.body_id, world.object_id, physicsClientId=world.client))


def bench_task(task: str, steps: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    inst = get_instance(task, "train", 0)
    with World(task, inst) as world:
        xyz, yaw = inst.sample_placement(rng)
        world.place_object(xyz, yaw)
        contacts = _press_hand_on_object(world)
        t = time.perf_counter()
        for _ in range(steps):
            world.step()
        physics_us = (time.perf_counter() - t) / steps * 1e6

        cam = rl_camera(task)
        box = crop_box(task)
        world.cloud(cam)  # build the sensor (one-off surface sampling) outside the timing
        n = steps // 5
        t = time.perf_counter()
        for _ in range(n):
            world.step(world.physics.substeps)
            pts, lab = world.cloud(cam)
            sample_cloud(pts, lab, rng, box=box)
        control_ms = (time.perf_counter() - t) / n * 1e3

        ratios = {}
        for name, c in (("rl", cam), ("initial", initial_camera(task, target=xyz))):
            reps = 50 if name == "rl" else 10
            t = time.perf_counter()
            for _ in range(reps):
                world.cloud(c, fast=True)
            fast = (time.perf_counter() - t) / reps
            t = time.perf_counter()
            for _ in range(reps):
                world.cloud(c, fast=False)
            rendered = (time.perf_counter() - t) / reps
            ratios[name] = (fast * 1e3, rendered * 1e3)
    return {"contacts": contacts, "physics_us": physics_us, "control_ms": control_ms, **{
        f"{k}_fast_ms": v[0] for k, v in ratios.items()}, **{f"{k}_tiny_ms": v[1] for k, v in ratios.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--steps", type=int, default=500)
    args = ap.parse_args()
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    import torch

    torch.set_num_threads(1)
    print(f"{'task':8s} {'contacts':>8s} {'physics µs':>11s} {'ctrl+cloud ms':>14s} "
          f"{'RL fast/tiny ms':>16s} {'ratio':>6s} {'init fast/tiny ms':>18s} {'ratio':>6s}")
    for task in args.tasks:
        r = bench_task(task, args.steps)
        print(f"{task:8s} {r['contacts']:8d} {r['physics_us']:11.0f} {r['control_ms']:14.2f} "
              f"{r['rl_fast_ms']:7.2f}/{r['rl_tiny_ms']:<8.2f} {r['rl_tiny_ms'] / r['rl_fast_ms']:6.1f} "
              f"{r['initial_fast_ms']:8.2f}/{r['initial_tiny_ms']:<9.2f} "
              f"{r['initial_tiny_ms'] / r['initial_fast_ms']:6.1f}")


if __name__ == "__main__":
    main()
