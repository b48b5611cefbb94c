"""Task envs for PPO: one env per worker process, one torch/BLAS thread each.

`make_env` builds the registered ``dex/<Task>-v0`` env with a run's options; `vec_env` starts
``n`` of them in spawned worker processes (SB3's ``SubprocVecEnv``), each wrapped in SB3's
``Monitor`` so that finished episodes report their return, length, success and progress.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym

# What every finished training episode reports (Monitor's info keywords, read at the last step).
EPISODE_KEYS: tuple[str, ...] = ("success_ever", "progress", "grasped", "palm_contact", "sim_unstable")


def env_kwargs(task: str, split: str, init_mode: str, inits: Path | None, options: dict[str, Any],
               workspace: str = "normal", objects_dir: Path | None = None) -> dict[str, Any]:
    """Keyword arguments of ``gymnasium.make`` for one of a run's envs."""
    kwargs = {"split": split, "init_mode": init_mode, "workspace": workspace, **options}
    if objects_dir is not None:
        kwargs["objects_dir"] = str(objects_dir)
    if init_mode != "fixed":
        kwargs["inits_path"] = inits
    return kwargs


def make_env(task: str, kwargs: dict[str, Any]) -> gym.Env:
    """The task's env with ``kwargs`` (see `env_kwargs`), unwrapped of gymnasium's checkers."""
    import stages.sim.tasks  # noqa: F401  (registers the ids)
    from stages.sim.tasks import ENV_IDS

    return gym.make(ENV_IDS[task], disable_env_checker=True, **kwargs).unwrapped


def _monitored(task: str, kwargs: dict[str, Any]) -> Callable[[], gym.Env]:
    def build() -> gym.Env:
        import torch
        from stable_baselines3.common.monitor import Monitor

        torch.set_num_threads(1)
        return Monitor(make_env(task, kwargs), info_keywords=EPISODE_KEYS)

    return build


def vec_env(task: str, kwargs: dict[str, Any], n: int, seed: int) -> Any:
    """``n`` monitored envs in spawned worker processes (one thread each), seeded ``seed + i``."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from stages.datasets.parallel import worker_env

    with worker_env():
        venv = SubprocVecEnv([_monitored(task, kwargs) for _ in range(n)], start_method="spawn")
    venv.seed(seed)
    return venv
