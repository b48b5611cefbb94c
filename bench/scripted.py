"""Scripted controllers from a geometric grasp on every test instance: successes per task.

    .venv/bin/python bench/scripted.py [--tasks laptop faucet bucket toilet] [--seeds 0 1]

For each task, `stages.sim.tasks.scripted` plans a geometric grasp on each of the 12 test
instances at each placement seed and plays its scripted controller to the horizon in the task
env; an episode counts when the benchmark's success rule held at any step (``success_ever``).
Prints the successes per task and the failed (instance, seed) pairs with their final progress.
This is what tests/sim/test_scripted.py's slow test runs (it asserts >= 50 % per task).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import gymnasium
import torch

import stages.sim.tasks  # noqa: F401  (registers the ids)
from stages.sim.layout import TASKS
from stages.sim.objects import N_INSTANCES
from stages.sim.tasks import ENV_IDS
from stages.sim.tasks.scripted import run_scripted, write_scripted_inits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1])
    args = parser.parse_args()
    torch.set_num_threads(1)
    instances = list(range(N_INSTANCES["test"]))
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks:
            inits = write_scripted_inits(task, "test", instances, args.seeds, Path(tmp) / f"{task}.zarr")
            env = gymnasium.make(ENV_IDS[task], split="test", instances=tuple(instances),
                                 init_mode="grasp", inits_path=inits)
            try:
                results = run_scripted(env, [(i, s) for i in instances for s in args.seeds],
                                       stop_at_success=False)
            finally:
                env.close()
            wins = sum(bool(r["success_ever"]) for r in results)
            failed = [(r["instance"], r["seed"], round(float(r["progress"]), 2), "planned" if r["planned"] else "unplanned")
                      for r in results if not r["success_ever"]]
            print(f"{task:7s} {wins}/{len(results)} episodes succeed; failed (instance, seed, progress, "
                  f"planned): {failed}", flush=True)


if __name__ == "__main__":
    main()
