"""Can the planned grasp turn the part? A rigid turn about the part's joint from each planned start.

    .venv/bin/python bench/hinge_turn.py INITS.zarr [--n 10] [--speed 0.6] [--press-s 0.3] [--press-mps 0.4] [--part-axis]

The first ``--n`` valid placements of a `dex plan-inits` artifact (laptop, toilet or faucet: the
task is the artifact's) are started as
`dex train` starts them (the grasp executed, the hand action relative to it), with the palm
pressed out of its face for ``--press-s`` seconds at ``--press-mps`` before the first step
(`dex train --grasp-press-s`; 0: no press), and driven by a fixed action: the hand held at its
planned joints B, the palm turned rigidly about the functional part's joint axis (the lid's
hinge, the faucet handle's spindle) at ``--speed`` rad/s in the direction that makes progress.
By default the action is the explicit twist (angular velocity along the axis, linear velocity
omega x (palm - point on the axis)); with ``--part-axis`` the env's
``twist_origin="part_axis"`` makes the angular part alone turn the palm about the axis. Prints
how many episodes met the task's success rule (laptop: progress > 0.95 while grasped, the palm
on the lid included; faucet: the handle turned while grasped, the palm on it), their mean final
progress and the share of steps with the palm on the functional part. No learning is involved:
it tells whether a start and a turn about the joint can succeed at all.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch


class HingeTurn:
    """The fixed action: hold B, turn the palm about the joint axis (a `policy.predict` stand-in)."""

    def __init__(self, env, speed: float, part_axis: bool) -> None:
        self.env, self.speed, self.part_axis = env, speed, part_axis

    def predict(self, obs, deterministic: bool = True):
        from stages.sim.tasks.control import ACTION_DIM

        world = self.env.unwrapped.world
        point, axis = world.functional_axis()
        inst = world.instance
        omega = axis * np.sign(inst.done_q - inst.start_q) * self.speed
        action = np.zeros(ACTION_DIM, np.float32)
        action[3:6] = omega  # at max_angular_radps 1 rad/s per unit
        if not self.part_axis:
            action[:3] = np.cross(omega, world.hand_frames().palm_pos - point)
        return np.clip(action, -1.0, 1.0), None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inits", type=Path)
    parser.add_argument("--n", type=int, default=10, help="valid placements")
    parser.add_argument("--speed", type=float, default=0.6, help="turn about the joint axis (rad/s)")
    parser.add_argument("--press-s", type=float, default=0.3, help="palm press before step 1 (s)")
    parser.add_argument("--press-mps", type=float, default=0.4, help="the press's speed (m/s)")
    parser.add_argument("--part-axis", action="store_true", help="the env turns about the axis")
    args = parser.parse_args()
    torch.set_num_threads(1)

    from stages.core.artifacts import read_artifact
    from stages.rl.config import RLSettings
    from stages.rl.envs import env_kwargs, make_env
    from stages.rl.evaluation import Episode, run_episode

    art = read_artifact(args.inits, "dex.inits")
    task, split = art.meta["task"], art.meta["split"]
    rows = np.flatnonzero(art.load("valid"))[: args.n]
    instance, seed = art.load("instance"), art.load("seed")
    settings = RLSettings(grasp_press_s=args.press_s, grasp_press_mps=args.press_mps,
                          twist_origin="part_axis" if args.part_axis else "palm")
    env = make_env(task, env_kwargs(task, split, "grasp", args.inits, settings.env_options()))
    wins, progress, palm = 0.0, [], []
    try:
        for k in rows:
            touching: list[float] = []
            result = run_episode(env, HingeTurn(env, args.speed, args.part_axis),
                                 Episode(int(instance[k]), int(seed[k]), reset_seed=0),
                                 frame=lambda _env, info, touching=touching: touching.append(info["palm_contact"]))
            wins += result["success"]
            progress.append(result["progress"])
            palm.append(np.mean(touching))
    finally:
        env.close()
    print(f"{args.inits} ({task} {split}), press {args.press_s} s at {args.press_mps} m/s, turn "
          f"{args.speed} rad/s{' (part_axis)' if args.part_axis else ''}: {int(wins)}/{len(rows)} "
          f"turned to success; mean final progress {np.mean(progress):.2f}, palm on the part "
          f"{np.mean(palm):.2f} of steps", flush=True)


if __name__ == "__main__":
    main()
