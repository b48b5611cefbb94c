"""End-to-end PPO training speed on this machine: our configuration against plain SB3 PPO.

    .venv/bin/python bench/train.py [--task laptop] [--rollouts 3] [--inits INITS.zarr] [--also n_envs=2,n_steps=1000 ...]

Both run upstream stable-baselines3 PPO on the same task env (grasp start from planned inits,
planned here with the ground-truth mask when --inits is not given) with the paper's network
and PPO settings (smallpn on 608 points, state MLP, 64-64 heads, 2000-sample rollouts,
batch 500, 10 epochs), in the same process, one after the other:

- baseline: plain SB3 as a new user runs it: 2 SubprocVecEnv workers x 1000 steps, torch on 2
  threads throughout, the point MLP as ``nn.Linear`` on (B, N, 3) then max.
- ours (`dex train`'s defaults): 4 workers x 500 steps, one torch thread in the rollout and 2
  in the update, the max-pool by gather (winners found without gradients, 32 samples at a time,
  float32: exact).

``--also KEY=VALUE[,KEY=VALUE]`` adds a variant of ours with `RLSettings` fields changed (e.g.
``n_envs=2,n_steps=1000``),
measured after the other two. Prints, for each, env steps/s over the timed rollouts+updates (the first rollout and update,
which include start-up, are not timed), the seconds per rollout and per update, and the ratio;
then how each rollout splits: waiting for the env workers (SubprocVecEnv's step_wait), the
policy's inference in the main process, and the rest (SB3's bookkeeping and the pipe writes that
hand the workers their actions).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch


def _measure(task: str, inits: Path, settings, rollouts: int) -> dict[str, float]:
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from stages.rl.envs import env_kwargs, vec_env
    from stages.rl.trainer import build_ppo

    marks: list[tuple[str, float]] = []
    # Inside each rollout: seconds waiting for the env workers (SubprocVecEnv.step_wait) and in
    # the main process's policy forward; per rollout, from the counters at its start and end.
    spent = {"workers": 0.0, "policy": 0.0}
    split: list[dict[str, float]] = []

    def timed(fn, key):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - start
        return wrapper

    class Clock(BaseCallback):
        def _on_rollout_start(self) -> None:
            torch.set_num_threads(settings.rollout_threads)
            marks.append(("rollout", time.perf_counter()))
            self.at_start = dict(spent)

        def _on_rollout_end(self) -> None:
            torch.set_num_threads(settings.update_threads)
            marks.append(("update", time.perf_counter()))
            split.append({k: spent[k] - self.at_start[k] for k in spent})

        def _on_step(self) -> bool:
            return True

    kwargs = env_kwargs(task, "train", "grasp", inits, settings.env_options())
    venv = VecNormalize(vec_env(task, kwargs, settings.n_envs, seed=0), norm_obs=False,
                        norm_reward=True, gamma=settings.gamma)
    try:
        torch.set_num_threads(settings.rollout_threads)
        model = build_ppo(venv, settings, None, seed=0)
        venv.venv.step_wait = timed(venv.venv.step_wait, "workers")
        model.policy.forward = timed(model.policy.forward, "policy")
        model.learn((rollouts + 1) * settings.rollout, callback=Clock())
        end = time.perf_counter()
    finally:
        venv.close()
    times = [t for _, t in marks] + [end]
    # marks: rollout0, update0, rollout1, update1, ...; skip the first pair (start-up).
    rollout_s = [times[i + 1] - times[i] for i in range(2, len(marks), 2)]
    update_s = [times[i + 1] - times[i] for i in range(3, len(marks) + 1, 2)]
    total = times[-1] - times[2]
    return {"steps_per_s": rollouts * settings.rollout / total,
            "rollout_s": float(np.mean(rollout_s)), "update_s": float(np.mean(update_s)),
            "workers_s": float(np.mean([x["workers"] for x in split[1:]])),
            "policy_s": float(np.mean([x["policy"] for x in split[1:]]))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="laptop")
    parser.add_argument("--rollouts", type=int, default=3, help="timed rollouts+updates per config")
    parser.add_argument("--inits", type=Path, default=None)
    parser.add_argument("--also", action="append", default=[], metavar="KEY=VALUE",
                        help="also measure ours with this RLSettings field changed (repeatable)")
    args = parser.parse_args()

    from stages.rl.config import RLSettings

    inits = args.inits
    tmp = tempfile.TemporaryDirectory()
    if inits is None:
        from stages.plan_inits import PlanInitsConfig
        from stages.plan_inits import run as plan

        inits = Path(tmp.name) / "inits.zarr"
        plan(PlanInitsConfig(out=inits, task=args.task, n=20, oracle_seg=True))
    ours = RLSettings()
    # The paper's network and PPO settings as plain SB3 runs them (the env options are ours).
    baseline = replace(ours, n_envs=2, n_steps=1000, batch_size=500, n_epochs=10, update_threads=2,
                       rollout_threads=2, gather_max=False, pick_bf16=False)
    configs = [("baseline", baseline), ("ours", ours)]
    for change in args.also:  # "key=value[,key=value...]"
        fields = {}
        for pair in change.split(","):
            key, _, value = pair.partition("=")
            if key not in RLSettings.__dataclass_fields__ or not value:
                parser.error(f"--also {change!r}: expected KEY=VALUE[,KEY=VALUE] with KEY an "
                             "RLSettings field")
            kind = type(getattr(ours, key))
            fields[key] = value.lower() in ("1", "true", "yes") if kind is bool else kind(value)
        configs.append((f"ours, {change}", replace(ours, **fields)))
    rows = {}
    for name, settings in configs:
        rows[name] = _measure(args.task, inits, settings, args.rollouts)
        r = rows[name]
        ratio = "" if name == "baseline" else \
            f"  {r['steps_per_s'] / rows['baseline']['steps_per_s']:.2f}x baseline"
        print(f"{name:9s} {r['steps_per_s']:6.1f} env steps/s  (rollout of {settings.rollout} "
              f"steps {r['rollout_s']:.1f} s, update {r['update_s']:.1f} s){ratio}", flush=True)
        print(f"{'':9s} rollout: {r['workers_s']:.1f} s waiting for the env workers, "
              f"{r['policy_s']:.1f} s policy inference, "
              f"{r['rollout_s'] - r['workers_s'] - r['policy_s']:.1f} s else", flush=True)
    print(f"ours / baseline: {rows['ours']['steps_per_s'] / rows['baseline']['steps_per_s']:.2f}x "
          f"end to end ({args.task}, {args.rollouts} timed rollouts each, same process)")


if __name__ == "__main__":
    main()
