"""Does the planned bucket grasp hold the bail? A straight-up lift from each planned start, per hand type.

    .venv/bin/python bench/bucket_lift.py INITS.zarr [INITS.zarr ...] [--n 20] [--speed 0.15] [--after 15]

For each inits artifact (`dex plan-inits --task bucket`), the first ``--n`` valid placements are
started as `dex train` starts them (the grasp executed, the hand action relative to it) and
driven by a fixed action: the hand held at its planned joints B (hand action 0), the palm still
for ``--after`` steps, then moving straight up at ``--speed`` m/s, keeping its orientation, to the
horizon. Prints, per hand type, how many episodes met the bucket's success rule at some step
(bail raised > 0.7 and base lifted > 0.25 m) and their mean final progress. No learning is
involved: it tells whether a prior's grasp can carry the bucket at all.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch


class StraightLift:
    """The fixed action: hold B, then palm straight up (a `policy.predict` stand-in)."""

    def __init__(self, speed: float, after: int) -> None:
        self.speed, self.after, self.t = speed, after, 0

    def predict(self, obs, deterministic: bool = True):
        from stages.sim.tasks.control import ACTION_DIM

        action = np.zeros(ACTION_DIM, np.float32)
        if self.t >= self.after:
            action[2] = self.speed  # palm linear z, at max_linear_mps 1 m/s per unit
        self.t += 1
        return action, None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("inits", nargs="+", type=Path)
    parser.add_argument("--n", type=int, default=20, help="valid placements per artifact")
    parser.add_argument("--speed", type=float, default=0.15, help="palm speed up (m/s)")
    parser.add_argument("--after", type=int, default=15, help="steps held still first")
    args = parser.parse_args()
    torch.set_num_threads(1)

    from stages.core.artifacts import read_artifact
    from stages.grasping.hand_map import HAND_TYPE_NAMES
    from stages.rl.config import RLSettings
    from stages.rl.envs import env_kwargs, make_env
    from stages.rl.evaluation import Episode, run_episode

    for path in args.inits:
        art = read_artifact(path, "dex.inits")
        split = art.meta["split"]
        rows = np.flatnonzero(art.load("valid"))[: args.n]
        instance, seed, hand_type = (art.load(k) for k in ("instance", "seed", "hand_type"))
        env = make_env("bucket", env_kwargs("bucket", split, "grasp", path, RLSettings().env_options()))
        tally: dict[str, list[tuple[float, float]]] = defaultdict(list)
        try:
            for k in rows:
                episode = Episode(int(instance[k]), int(seed[k]), reset_seed=0)
                result = run_episode(env, StraightLift(args.speed, args.after), episode)
                tally[HAND_TYPE_NAMES[int(hand_type[k])]].append(
                    (result["success"], result["progress"]))
        finally:
            env.close()
        parts = [f"{name} {int(sum(s for s, _ in r))}/{len(r)} (final progress {np.mean([p for _, p in r]):.2f})"
                 for name, r in sorted(tally.items())]
        wins = sum(s for r in tally.values() for s, _ in r)
        print(f"{path} ({split}): {int(wins)}/{len(rows)} lifted to success; " + ", ".join(parts), flush=True)


if __name__ == "__main__":
    main()
