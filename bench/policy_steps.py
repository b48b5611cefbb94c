"""What a trained policy does, step by step, on a few of `dex evaluate`'s test episodes.

    .venv/bin/python bench/policy_steps.py RUN.zarr [--test-inits INITS.zarr] [--episodes 6]
                                           [--per-object 10] [--split test]

Takes `dex evaluate`'s episodes of the run's task (``--per-object`` per test object, its
default seed, the run's own test inits on the test split unless ``--test-inits``), every k-th
of them so that ``--episodes`` spread over the objects, and runs each with the deterministic
policy as `dex evaluate` does. Prints per episode: the planned grasp's hand type (MGP and
MGPR start from its palm position or pose with the hand open), the finger groups on the
functional part (mean over the steps, the most at any step, the share of steps with at least
the task's "grasped" count), the share of steps with the palm on it, the highest progress, the
share of steps past the progress that success needs, the share of those "grasped" (the
laptop's and toilet's rule is both at once) and the share with the finger groups alone, the
highest lift of the object's base (the bucket's success needs 0.25 m), the share of steps
"grasped", and whether it succeeded. It tells where a policy stops: never touching the part,
touching without holding, holding without moving it, moving it without holding it, or moving it
without lifting. No learning is involved and nothing is written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from stages.grasping.hand_map import HandType
from stages.rl.evaluation import env_and_policy, episodes_for, run_episode, run_policy_spec
from stages.rl.runs import read_run
from stages.sim.tasks.config import TASK_RULES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--test-inits", type=Path, default=None)
    ap.add_argument("--split", default="test")
    ap.add_argument("--episodes", type=int, default=6)
    ap.add_argument("--per-object", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(1)
    state, art = read_run(args.run)
    task, mode = state.meta["task"], state.meta["init_mode"]
    spec, inits = run_policy_spec(state, art, args.split, "normal", args.test_inits)
    episodes = episodes_for(task, args.split, mode, inits, args.per_object, 0, None)
    chosen = [e for e in episodes[:: max(1, len(episodes) // args.episodes)] if e.planned]
    env, policy = env_and_policy(spec)
    rules = TASK_RULES[task]
    need = rules.grasp.min_finger_groups
    past = rules.success_progress  # the progress success needs (None: the faucet's angle)
    print(f"{args.run}: {task} {mode}, {state.steps} steps; {len(chosen)} of {len(episodes)} "
          f"{args.split} episodes; 'grasped' needs {need} finger groups"
          + (" and the palm on the part" if rules.grasp.needs_palm else ""))
    print(f"{'object':>6s} {'start':>10s} {'groups mean':>11s} {'max':>4s} {f'>={need} %':>6s} "
          f"{'palm %':>6s} {'progress max':>12s} {'past %':>6s} {'held past %':>11s} "
          f"{f'>={need} past %':>11s} "
          f"{'lift max m':>10s} {'grasped %':>9s} {'success':>7s}")
    for ep in chosen:
        infos: list[dict] = []
        result = run_episode(env, policy, ep, frame=lambda _env, info, out=infos: out.append(info))
        steps = infos[1:]  # the reset's info is the start, not a step
        groups = np.array([s["finger_groups"] for s in steps], dtype=float)
        progress = np.array([float(s["progress"]) for s in steps])
        lift = max(float(s["lift_m"]) for s in steps)
        held = np.array([bool(s["grasped"]) for s in steps])
        palm = np.mean([bool(s["palm_contact"]) for s in steps])
        # Steps with the part past the progress success needs, and the share of those held.
        beyond = progress > past if past is not None else None
        past_pct = f"{100 * beyond.mean():6.0f}" if beyond is not None else f"{'-':>6s}"
        some = beyond is not None and beyond.any()
        held_past = f"{100 * held[beyond].mean():11.0f}" if some else f"{'-':>11s}"
        fingers_past = f"{100 * (groups[beyond] >= need).mean():11.0f}" if some else f"{'-':>11s}"
        start = HandType(ep.hand_type).name.lower() if ep.hand_type >= 0 else "-"
        print(f"{ep.instance:6d} {start:>10s} {groups.mean():11.2f} {int(groups.max()):4d} "
              f"{100 * np.mean(groups >= need):6.0f} {100 * palm:6.0f} {progress.max():12.2f} {past_pct} "
              f"{held_past} {fingers_past} {lift:10.3f} {100 * held.mean():9.0f} "
              f"{'yes' if result['success'] else 'no':>7s}")
    env.close()


if __name__ == "__main__":
    main()
