"""Task-environment speed on one core: env steps per second and where the time goes.

    .venv/bin/python bench/envs.py [--tasks laptop faucet] [--episodes 3] [--random]
                                   [--solver-iterations 20]

For each task, full observations (608 points, state, goal) and the scripted controller in the
"grasp" init mode, so the hand is in contact with the object as in training: env.step calls
per second (the controller's own time and resets excluded), the same with resets included, and
the share of env.step time in physics (5 substeps), observation (cloud, resample, imagined
points, state), task bookkeeping (reading the state, contacts, success, reward) and control
(action checks, Jacobian, damped least squares, motor targets). ``--random`` replaces the
controller by uniform random actions from the fixed start. Goal: >= 300 steps/s.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import gymnasium
import numpy as np

import stages.sim.tasks  # noqa: F401  (registers the ids)
from stages.sim.layout import TASKS
from stages.sim.tasks import ENV_IDS
from stages.sim.tasks.scripted import ScriptedController, write_scripted_inits


class _Timer:
    """Wraps methods of one object to add their wall time to a shared table."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.active = False  # count only inside env.step, not in resets

    def wrap(self, obj: object, name: str, key: str) -> None:
        inner = getattr(obj, name)

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return inner(*args, **kwargs)
            finally:
                if self.active:
                    self.seconds[key] = self.seconds.get(key, 0.0) + time.perf_counter() - start

        setattr(obj, name, timed)


def bench_task(task: str, episodes: int, random_actions: bool, root: Path,
               solver_iterations: int) -> dict[str, float]:
    if random_actions:
        env = gymnasium.make(ENV_IDS[task], split="test", instances=tuple(range(episodes)),
                             solver_iterations=solver_iterations)
        placements = [(index, index) for index in range(episodes)]
    else:
        # Plan a few spare placements: a grasp is occasionally unreachable.
        instances = list(range(episodes + 3))
        inits = write_scripted_inits(task, "test", instances, [0], root / f"{task}.zarr")
        env = gymnasium.make(ENV_IDS[task], split="test", instances=tuple(instances),
                             init_mode="grasp", inits_path=inits,
                             solver_iterations=solver_iterations)
        table = env.unwrapped.inits
        placements = [(int(table.instance[r]), int(table.seed[r]))
                      for r in range(len(table.valid)) if table.valid[r]][:episodes]
    base = env.unwrapped
    controller = ScriptedController(env)
    rng = np.random.default_rng(0)
    timer = _Timer()
    # reset() rebuilds the simulation inside the same World object, so wrapping once holds.
    timer.wrap(base.world, "step", "physics")
    for name, key in (("_observe", "observation"), ("_read", "task"), ("_status", "task"),
                      ("_reward_terms", "task")):
        timer.wrap(base, name, key)
    for index, seed in placements:  # an instance's first reset samples its cloud: not timed
        env.reset(seed=seed, options={"instance": index, "placement_seed": seed})
    steps, step_s, reset_s = 0, 0.0, 0.0
    for index, seed in placements:
        start = time.perf_counter()
        obs, _ = env.reset(seed=seed, options={"instance": index, "placement_seed": seed})
        reset_s += time.perf_counter() - start
        controller.reset()
        truncated = False
        while not truncated:
            action = (rng.uniform(-1, 1, 22).astype(np.float32) if random_actions
                      else controller(obs))
            timer.active = True
            start = time.perf_counter()
            obs, _, _, truncated, _ = env.step(action)
            step_s += time.perf_counter() - start
            timer.active = False
            steps += 1
    env.close()
    shares = {key: value / step_s for key, value in timer.seconds.items()}
    shares["control"] = 1.0 - sum(shares.values())  # the rest of env.step
    return {"steps_per_s": steps / step_s, "with_resets": steps / (step_s + reset_s),
            "reset_ms": reset_s / len(placements) * 1e3, **shares}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--episodes", type=int, default=3, help="episodes (test instances) per task")
    ap.add_argument("--random", action="store_true", help="random actions instead of scripted")
    ap.add_argument("--solver-iterations", type=int, default=50,
                    help="pybullet solver iterations (EnvConfig.solver_iterations)")
    args = ap.parse_args()
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    import torch

    torch.set_num_threads(1)
    mode = "random actions, fixed start" if args.random else "scripted controller, grasp start"
    print(f"one core, full observations (608 points), {mode}, {args.episodes} x 250 steps per task")
    # Other processes on the machine slow every figure; the load says how busy it was.
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores, "
          f"{args.solver_iterations} solver iterations")
    print(f"{'task':8s} {'steps/s':>8s} {'+resets':>8s} {'reset ms':>9s} "
          f"{'physics':>8s} {'observ.':>8s} {'task':>6s} {'control':>8s}")
    with tempfile.TemporaryDirectory() as tmp:
        for task in args.tasks:
            r = bench_task(task, args.episodes, args.random, Path(tmp), args.solver_iterations)
            print(f"{task:8s} {r['steps_per_s']:8.0f} {r['with_resets']:8.0f} {r['reset_ms']:9.0f} "
                  f"{r['physics']:8.0%} {r['observation']:8.0%} {r['task']:6.0%} {r['control']:8.0%}")


if __name__ == "__main__":
    main()
