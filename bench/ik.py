"""Arm IK on random reachable targets: success and worst error, full solver against the stage's default.

    .venv/bin/python bench/ik.py [--n 1000] [--seed 2024]

Targets: ``--n`` random arm configurations within the joint limits, through pybullet's forward
kinematics to the palm_center pose (not the solver's own model; the solver never sees the
configurations). Each is solved by `stages.grasping.ik.ArmIK` twice, in the same process: with
its full default (8 rounds of 8 seeds) and with `dex solve-ik`'s default (`SolveIKConfig`: 2
rounds of 8 seeds). Printed per solver: the share solved, the worst position and rotation error
of the solutions as pybullet's forward kinematics puts the palm (not the solver's own estimate),
and the seconds per target (one torch thread; other load on the machine slows it).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from stages.grasping.ik import ArmIK, rotation_errors
from stages.sim.bullet import p
from stages.sim.robots.kinematics import ARM_LOWER, ARM_UPPER
from stages.sim.robots.xarm_allegro import Robot
from stages.solve_ik import SolveIKConfig


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="random reachable targets")
    parser.add_argument("--seed", type=int, default=2024, help="seed of the target configurations")
    args = parser.parse_args()
    torch.set_num_threads(1)
    client = p.connect(p.DIRECT)
    robot = Robot.load(client, base_pos=(-0.5, 0.0, 0.3))
    rng = np.random.default_rng(args.seed)
    targets = robot.palm_poses(rng.uniform(ARM_LOWER, ARM_UPPER, size=(args.n, 6)))
    stage = SolveIKConfig.__dataclass_fields__
    solvers = {
        "full (8 x 8)": ArmIK(),
        f"dex solve-ik default ({stage['rounds'].default} x {stage['seeds_per_round'].default})":
            ArmIK(rounds=stage["rounds"].default, seeds_per_round=stage["seeds_per_round"].default),
    }
    print(f"{args.n} random reachable targets (seed {args.seed}), load average "
          f"{os.getloadavg()[0]:.1f}")
    print(f"{'solver':32s} {'solved':>14s} {'max pos mm':>11s} {'max rot deg':>12s} {'ms/target':>10s}")
    for name, ik in solvers.items():
        t0 = time.perf_counter()
        result = ik.solve(targets)
        seconds = time.perf_counter() - t0
        ok = result.success
        reached = robot.palm_poses(result.qpos[ok])
        pos = np.linalg.norm(reached[:, :3, 3] - targets[ok, :3, 3], axis=1)
        rot = np.degrees(rotation_errors(reached, targets[ok]))
        print(f"{name:32s} {int(ok.sum()):5d}/{args.n} {100 * ok.mean():5.1f}% "
              f"{1000 * pos.max():11.4f} {rot.max():12.5f} {1000 * seconds / args.n:10.2f}")
    p.disconnect(client)


if __name__ == "__main__":
    main()
