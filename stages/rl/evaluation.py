"""Deterministic evaluation of a policy on fixed episodes, in parallel, the same for any worker count.

An episode is ``(instance, placement seed, reset seed)``: the object and its placement, and the
seed of the env's own draws (the RL camera's jitter, the cloud's subsampling and noise). The
policy acts deterministically (the Gaussian's mean), the env rebuilds its simulation at every
reset, and each worker runs torch on one thread, so an episode's outcome depends on the episode
and the weights alone: the same numbers for 1 or N workers and on every run.

The episodes of a split (`episodes_for`): for each instance, the first ``per_object`` placements
of the inits artifact planned for that split (in placement order), so every init mode, the
fixed start included, is evaluated on the same placements. A placement where the grasp prior
found no grasp (``valid`` False), or where MGP's start is out of the arm's reach, is a failure
of the mode that cannot start there, counted, not skipped.
Without an inits artifact (fixed start only) the placements are seeds 0, 1, ... per instance.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from stages.core.errors import ConfigError
from stages.core.seeding import derive_seed

if TYPE_CHECKING:
    from stages.core.artifacts import Artifact
    from stages.rl.runs import RunState

# Per episode, what an evaluation records (arrays of a dex.eval artifact and of a run's curve).
RESULT_KEYS: tuple[str, ...] = ("success", "progress", "max_progress", "return", "length",
                                "grasped", "sim_unstable")


@dataclass(frozen=True)
class Episode:
    instance: int
    placement_seed: int
    reset_seed: int
    planned: bool = True  # the grasp prior found a grasp for this placement (grasp-based modes)
    hand_type: int = -1  # the planned grasp's HandType (grasp-based modes); -1: none


def episodes_for(task: str, split: str, init_mode: str, inits: Path | None, per_object: int,
                 seed: int, objects_dir: Path | None = None) -> list[Episode]:
    """The fixed evaluation episodes of a split (see the module docstring), of the objects in
    ``objects_dir`` (None: the generated families)."""
    from stages.sim.objects import instance_count

    if per_object < 1:
        raise ConfigError(f"episodes per object must be >= 1, got {per_object}")
    chosen = list(range(instance_count(split, objects_dir)))
    grasp_based = init_mode != "fixed"
    episodes: list[Episode] = []
    if inits is None:
        if grasp_based:
            raise ConfigError(f"init mode {init_mode!r} is evaluated from planned grasps; pass the "
                              f"{split} inits (dex plan-inits --split {split})")
        for i in chosen:
            for s in range(per_object):
                episodes.append(Episode(i, s, _reset_seed(seed, i, s)))
        return episodes
    from stages.sim.tasks.inits import InitialGrasps

    grasps = InitialGrasps.read(inits, task, split, objects_dir)
    # A placement counts as planned where this mode can start from it (MGP's start can be out
    # of reach where the grasp is not).
    startable = grasps.startable(init_mode) if grasp_based else np.ones(len(grasps.valid), bool)
    for i in chosen:
        rows = np.flatnonzero(grasps.instance == i)
        rows = rows[np.argsort(grasps.seed[rows], kind="stable")]
        if len(rows) < per_object:
            raise ConfigError(f"{inits} has {len(rows)} placements of {split} instance {i}; "
                              f"{per_object} episodes per object need {per_object}: plan more with "
                              f"`dex plan-inits --split {split} --n {per_object * len(chosen)}` or "
                              "ask for fewer episodes")
        for r in rows[:per_object]:
            s = int(grasps.seed[r])
            planned = bool(startable[r])
            hand_type = int(grasps.hand_type[r]) if grasp_based and startable[r] else -1
            episodes.append(Episode(i, s, _reset_seed(seed, i, s), planned, hand_type))
    return episodes


def _reset_seed(seed: int, instance: int, placement_seed: int) -> int:
    return derive_seed("evaluate", seed, instance, placement_seed) % (2**31)


@dataclass(frozen=True)
class PolicySpec:
    """What a worker needs to act: the env's options and the policy's weights."""

    task: str
    env_kwargs: dict[str, Any]
    weights: dict[str, np.ndarray]


def run_policy_spec(run: RunState, run_art: Artifact, split: str, workspace: str, inits: Path | None,
                    objects_dir: Path | None = None) -> tuple[PolicySpec, Path | None]:
    """A run's policy in its own env settings (hand action, grasp start, reward, horizon) on
    ``split`` in ``workspace``, and the inits its episodes start from.

    ``run`` and ``run_art`` are what `stages.rl.runs.read_run` returns. The inits are ``inits``,
    or else the run's own ``--test-inits`` where they fit: they were planned for its curve, on the
    test objects in the normal workspace. A grasp-based run with no inits is a ConfigError.
    """
    from stages.rl.config import RLSettings
    from stages.rl.envs import env_kwargs
    from stages.rl.runs import run_test_inits

    task, mode = run.meta["task"], run.meta["init_mode"]
    if inits is None and split == "test" and workspace == "normal":
        inits = run_test_inits(run_art)
        recorded = run_art.header.get("config", {}).get("test_inits")
        if inits is None and recorded:
            # A fixed start's episodes are those inits' placements too: the seed-numbered
            # placements instead would be other episodes than the run's curve.
            raise ConfigError(f"{run_art.path} was trained with --test-inits {recorded}, and no "
                              "dex.inits with its content hash is there or near the run; pass "
                              "--test-inits INITS.zarr")
    if mode != "fixed" and inits is None:
        raise ConfigError(f"{run_art.path} starts from planned grasps; pass --test-inits "
                          f"INITS.zarr of the {split} split ({workspace} workspace)")
    options = RLSettings.from_dict(run.meta["settings"]).env_options()
    kwargs = env_kwargs(task, split, mode, inits, options, workspace, objects_dir)
    return PolicySpec(task, kwargs, run.policy), inits


_CACHE: dict[str, Any] = {}


def env_and_policy(spec: PolicySpec) -> tuple[Any, Any]:
    """The env and inference policy of ``spec``, kept per process and reused while the env's
    options stay the same (the weights are loaded every call)."""
    from stages.core.jsonable import canonical_json, to_jsonable
    from stages.rl.envs import make_env
    from stages.rl.policy import inference_policy, load_state_arrays

    key = spec.task + canonical_json(to_jsonable(spec.env_kwargs))
    if _CACHE.get("key") != key:
        if "env" in _CACHE:
            _CACHE["env"].close()
        env = make_env(spec.task, spec.env_kwargs)
        _CACHE.update(key=key, env=env,
                      policy=inference_policy(env.observation_space, env.action_space, spec.weights))
    load_state_arrays(_CACHE["policy"], spec.weights)
    return _CACHE["env"], _CACHE["policy"]


def run_episode(env: Any, policy: Any, episode: Episode, frame: Any = None) -> dict[str, float]:
    """One deterministic episode; ``frame(env, info)`` is called after the reset and each step."""
    import torch

    obs, info = env.reset(seed=episode.reset_seed,
                          options={"instance": episode.instance, "placement_seed": episode.placement_seed})
    if frame is not None:
        frame(env, info)
    total, steps, grasped, max_progress = 0.0, 0, False, float(info["progress"])
    done = False
    while not done:
        with torch.no_grad():
            action, _ = policy.predict(obs, deterministic=True)
        obs, reward, terminated, truncated, info = env.step(action)
        total += float(reward)
        steps += 1
        grasped = grasped or bool(info["grasped"])
        max_progress = max(max_progress, float(info["progress"]))
        done = terminated or truncated
        if frame is not None:
            frame(env, info)
    return {"success": float(info["success_ever"]), "progress": float(info["progress"]),
            "max_progress": max_progress, "return": total, "length": float(steps),
            "grasped": float(grasped), "sim_unstable": float(info["sim_unstable"])}


def _run_chunk(job: tuple[PolicySpec, list[tuple[int, Episode]]]) -> list[tuple[int, dict[str, float]]]:
    import torch

    spec, chunk = job
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env, policy = env_and_policy(spec)
        return [(k, run_episode(env, policy, ep) if ep.planned else dict.fromkeys(RESULT_KEYS, 0.0)) for k, ep in chunk]
    finally:
        torch.set_num_threads(threads)


class Evaluator:
    """Runs episodes with a policy's weights in ``workers`` processes (kept between calls)."""

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {workers}")
        self.workers = workers
        self._pool: Any = None

    def run(self, spec: PolicySpec, episodes: Sequence[Episode],
            desc: str = "") -> dict[str, np.ndarray]:
        """Per-episode results as arrays (`RESULT_KEYS`), in the order of ``episodes``."""
        from stages.core.progress import progress

        indexed = list(enumerate(episodes))
        n_chunks = max(1, min(len(indexed), self.workers * 4))
        chunks = [indexed[k::n_chunks] for k in range(n_chunks)]
        jobs = [(spec, c) for c in chunks if c]
        results: dict[int, dict[str, float]] = {}
        if self.workers == 1:
            done = map(_run_chunk, jobs)
        else:
            if self._pool is None:
                from stages.datasets.parallel import worker_env

                with worker_env():
                    self._pool = multiprocessing.get_context("spawn").Pool(self.workers)
            done = self._pool.imap_unordered(_run_chunk, jobs)
        for part in progress(done, total=len(jobs), desc=desc or "episodes"):
            results.update(part)
        return {key: np.array([results[k][key] for k in range(len(indexed))], dtype=np.float64)
                for key in RESULT_KEYS}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None
        if "env" in _CACHE:
            _CACHE.pop("env").close()
            _CACHE.clear()

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
