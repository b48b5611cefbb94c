"""PPO training with upstream stable-baselines3: rollouts in env workers, the update on both cores,
a learning curve on fixed test episodes, checkpoints and resume.

Thread placement (ppo-on-cpu.md): the rollout's policy inference runs on one torch thread while
the ``n_envs`` worker processes step the physics; during ``PPO.train()`` the envs wait and the
update takes ``update_threads`` (a callback switches at each rollout's start and end).

At every rollout start that reaches the next multiple of ``eval_every`` env steps (and at step
0), the current policy is evaluated deterministically on the fixed test episodes
(`stages.rl.evaluation`) and a curve point is appended; at every ``checkpoint_every`` a
checkpoint (a ``dex.run`` artifact with ``complete`` False) replaces the previous one. A resumed
run loads the checkpoint's weights, Adam state, reward normaliser and curve and continues its
step count, so the curve has neither a gap nor a duplicate point. SB3 starts the envs afresh on
resume (their episodes in flight are lost; the rollout buffer is empty at a checkpoint).
"""

from __future__ import annotations

import logging
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from stages.core.artifacts import Artifact
from stages.rl.config import RLSettings
from stages.rl.evaluation import Episode, Evaluator, PolicySpec
from stages.rl.runs import RunState, checkpoint_path, read_run, write_run

log = logging.getLogger(__name__)


@dataclass
class RunSpec:
    """One training run: what it trains on and how long."""

    task: str
    init_mode: str
    inits: Path | None  # train-split dex.inits (grasp-based modes)
    test_inits: Path | None  # test-split dex.inits: the curve's placements
    backbone: Path | None  # dex pretrain model: the point branch's initial weights
    steps: int
    seed: int
    settings: RLSettings
    eval_every: int
    eval_per_object: int
    eval_workers: int
    checkpoint_every: int
    tensorboard: Path | None = None
    progress_bar: bool = True
    max_wall_s: float = 0.0  # stop (checkpointed) after this much wall time; 0: none
    eval_split: str = "test"  # the curve's objects
    objects: Path | None = None  # a folder of PartNet-Mobility objects; None: the generated ones


def build_ppo(venv: Any, s: RLSettings, backbone: Path | None, seed: int,
              tensorboard: Path | None = None) -> Any:
    """Upstream SB3 PPO with the paper's network and the settings ``s``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import LinearSchedule

    from stages.rl.policy import load_backbone, policy_kwargs

    # SB3 calls a schedule with the share of the run's steps left (1 at the start, 0 at the end).
    learning_rate = s.lr if s.lr_schedule == "constant" else LinearSchedule(s.lr, 0.0, 1.0)
    model = PPO(
        "MultiInputPolicy", venv, learning_rate=learning_rate, n_steps=s.n_steps, batch_size=s.batch_size,
        n_epochs=s.n_epochs, gamma=s.gamma, gae_lambda=s.gae_lambda, clip_range=s.clip_range,
        ent_coef=s.ent_coef, vf_coef=s.vf_coef, max_grad_norm=s.max_grad_norm,
        policy_kwargs=policy_kwargs(backbone, s.pick_bf16, s.log_std_init, s.gather_max),
        tensorboard_log=None if tensorboard is None else str(tensorboard),
        seed=seed, device="cpu", verbose=0,
    )
    load_backbone(model.policy, backbone)  # SB3's orthogonal init overwrote it
    return model


def _run_callback(trainer: Trainer) -> Any:
    """SB3's callback for ``trainer`` (built here: SB3's import is heavy)."""
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    class RunCallback(BaseCallback):
        def _on_training_start(self) -> None:
            torch.set_num_threads(trainer.spec.settings.rollout_threads)

        def _on_rollout_start(self) -> None:
            torch.set_num_threads(1)
            trainer.at_rollout_start(self.model)
            torch.set_num_threads(trainer.spec.settings.rollout_threads)

        def _on_rollout_end(self) -> None:
            torch.set_num_threads(trainer.spec.settings.update_threads)

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", ()):
                if info.get("episode") is not None:
                    trainer.train_episodes.append((float(info.get("success_ever", 0.0)),
                                                   float(info.get("progress", 0.0))))
            return not trainer.stop

    return RunCallback()


def _terminate_workers(venv: Any) -> None:
    """Stop the env worker processes of ``venv`` (a SubprocVecEnv, maybe wrapped) at once.

    SB3's ``close`` after a failed ``step_wait`` waits for a reply from every worker, also from
    those whose reply was already read, and blocks forever; so the workers are terminated and
    the env marked closed.
    """
    inner = venv
    while hasattr(inner, "venv"):
        inner = inner.venv
    for process in getattr(inner, "processes", ()):
        if process.is_alive():
            process.terminate()
        process.join(timeout=5)
    for remote in getattr(inner, "remotes", ()):
        remote.close()
    inner.closed = True


class Trainer:
    """Runs one `RunSpec` to ``out``; see the module docstring."""

    def __init__(self, spec: RunSpec, out: Path, config: Any, inputs: list[Artifact],
                 episodes: list[Episode], resume: bool, overwrite: bool) -> None:
        self.spec, self.out, self.config, self.inputs = spec, out, config, inputs
        self.episodes = episodes
        self.overwrite = overwrite
        self.ckpt = checkpoint_path(out)
        self.train_episodes: list[tuple[float, float]] = []
        self.stop = False
        self.state = self._resumed() if resume else None
        self._wall0 = time.perf_counter()
        # Wall and evaluation seconds of earlier sessions of a resumed run, as its last write saw them.
        self._wall_before = 0.0
        self._eval_before = 0.0
        if self.state is not None:
            self._wall_before = float(self.state.provenance.get("wall_s", 0.0))
            self._eval_before = float(self.state.provenance.get("eval_s", 0.0))
            self._check_resumable(self.state)
        self._eval_s = 0.0  # evaluation seconds of this session
        # (steps, training seconds) where a resumed session started: its first rate's origin.
        self._resumed_at = (None if self.state is None else
                            (self.state.steps, self._wall_before - self._eval_before))

    # ---- resume ------------------------------------------------------------------------
    def _resumed(self) -> RunState | None:
        """The checkpoint or the finished output, whichever has more steps."""
        found = [read_run(path)[0] for path in (self.out, self.ckpt) if path.exists()]
        if not found:
            return None
        state = max(found, key=lambda st: st.steps)
        log.info("resuming %s at %d steps", self.out, state.steps)
        return state

    def _identity(self) -> dict[str, Any]:
        """What a run is: written into its meta, and what a resumed session must match."""
        spec = self.spec
        from stages.sim.objects import objects_identity

        return {"task": spec.task, "init_mode": spec.init_mode, "seed": spec.seed,
                "objects": objects_identity(spec.objects),
                "settings": spec.settings.to_dict(),
                "eval": {"split": spec.eval_split, "episodes_per_object": spec.eval_per_object,
                         "episodes": len(self.episodes), "every": spec.eval_every}}

    def _check_resumable(self, state: RunState) -> None:
        """Refuse to continue a run with other settings than it was trained with."""
        from stages.core.errors import ConfigError

        free = {"update_threads", "rollout_threads"}  # may change between sessions
        now = self._identity()
        was = {k: state.meta.get(k) for k in now}
        if was["objects"] is None:  # written before runs recorded their objects: generated ones
            from stages.sim.objects import objects_identity

            was["objects"] = objects_identity(None)
        if was["settings"]:  # a setting added after the run was stored reads as it trained
            was["settings"] = RLSettings.from_dict(was["settings"]).to_dict()
        for group in ("settings", "eval"):  # compare these field by field
            for k, v in now.pop(group).items():
                if k not in free:
                    now[f"{group}.{k}"] = v
                    was[f"{group}.{k}"] = (was[group] or {}).get(k)
            was.pop(group)
        differ = [k for k in now if now[k] != was[k]]
        if differ:
            raise ConfigError(f"--resume: {self.out} was trained with other {', '.join(differ)} "
                              f"({', '.join(f'{k}={was[k]!r}' for k in differ)}); "
                              "pass the run's own options, or start a new run")

    def session_s(self) -> float:
        return time.perf_counter() - self._wall0

    # ---- wall clock --------------------------------------------------------------------
    def wall_s(self) -> float:
        return self._wall_before + self.session_s()

    # ---- the run -----------------------------------------------------------------------
    def run(self) -> Artifact:
        import torch
        from stable_baselines3.common.utils import set_random_seed
        from stable_baselines3.common.vec_env import VecNormalize

        from stages.rl.envs import env_kwargs, vec_env
        from stages.rl.policy import load_optimizer_arrays, load_state_arrays

        spec, s = self.spec, self.spec.settings
        torch.set_num_threads(1)
        set_random_seed(spec.seed)
        kwargs = env_kwargs(spec.task, "train", spec.init_mode, spec.inits, s.env_options(),
                            s.workspace, spec.objects)
        # The curve's episodes are in the normal workspace, as its inits were planned (and as
        # dex evaluate's default), whatever the training placements.
        self.test_kwargs = env_kwargs(spec.task, spec.eval_split, spec.init_mode, spec.test_inits,
                                      s.env_options(), "normal", spec.objects)
        start_steps = 0 if self.state is None else self.state.steps
        venv = vec_env(spec.task, kwargs, s.n_envs, seed=spec.seed + 1000 * (start_steps // s.rollout))
        if s.norm_reward:
            venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=s.gamma)
        self.evaluator = Evaluator(spec.eval_workers)
        try:
            model = build_ppo(venv, s, None if self.state else spec.backbone, spec.seed,
                              spec.tensorboard)
            if self.state is not None:
                load_state_arrays(model.policy, self.state.policy)
                load_optimizer_arrays(model.policy.optimizer, self.state.optimizer,
                                      self.state.meta.get("optimizer", {}))
                model.num_timesteps = self.state.steps
                rms = self.state.meta.get("return_rms")
                if s.norm_reward and rms:
                    venv.ret_rms.mean = np.float64(rms["mean"])
                    venv.ret_rms.var = np.float64(rms["var"])
                    venv.ret_rms.count = float(rms["count"])
            else:
                self.state = RunState(meta={}, policy={})
            self.model, self.venv = model, venv
            remaining = spec.steps - model.num_timesteps
            if remaining <= 0 and self.state.meta.get("complete"):
                return read_run(self.out)[1] if self.out.exists() else read_run(self.ckpt)[1]
            if remaining > 0:
                model.learn(remaining, callback=_run_callback(self),
                            reset_num_timesteps=self.state.meta == {},
                            progress_bar=spec.progress_bar and sys.stderr.isatty(),
                            tb_log_name=f"{spec.task}-{spec.init_mode}-{spec.seed}")
            if self.stop:  # --max-minutes: the checkpoint at the last rollout start holds it all
                return read_run(self.ckpt)[1]
            if not self.state.curve or self.state.curve[-1]["step"] != model.num_timesteps:
                self._evaluate(model)
            complete = model.num_timesteps >= spec.steps
            art = self._write(model, self.out if complete else self.ckpt, complete=complete,
                              overwrite=True if not complete else (self.overwrite or self.out.exists()))
            if complete and self.ckpt.exists():
                import shutil

                shutil.rmtree(self.ckpt, ignore_errors=True)
            return art
        except (EOFError, BrokenPipeError, ConnectionResetError) as e:
            # An env worker process died (its own traceback is printed above this).
            _terminate_workers(venv)
            from stages.core.errors import SimulationError

            kept = (f"the checkpoint at {self.state.meta.get('steps', 0)} steps is kept: fix the "
                    "cause and rerun with --resume" if self.ckpt.exists() else
                    "no checkpoint was written yet: fix the cause and rerun")
            raise SimulationError(
                f"an env worker process died during training ({type(e).__name__}; its traceback is "
                f"above); {kept}") from e
        except BaseException:
            _terminate_workers(venv)
            raise
        finally:
            self.evaluator.close()
            venv.close()

    def at_rollout_start(self, model: Any) -> None:
        spec = self.spec
        steps = model.num_timesteps
        curve = self.state.curve
        last = curve[-1]["step"] if curve else None
        due_eval = last is None or steps >= (last // spec.eval_every + 1) * spec.eval_every
        if due_eval and steps != last:
            self._evaluate(model)
        if steps > 0 and steps % spec.checkpoint_every < spec.settings.rollout:
            if steps > self.state.meta.get("steps", 0):
                self._write(model, self.ckpt, complete=False, overwrite=True)
        if spec.max_wall_s and self.session_s() > spec.max_wall_s and steps < spec.steps:
            log.warning("stopping at %d steps: --max-minutes reached; continue with --resume", steps)
            if steps > self.state.meta.get("steps", 0) or not self.ckpt.exists():
                self._write(model, self.ckpt, complete=False, overwrite=True)
            self.stop = True

    def _evaluate(self, model: Any) -> None:
        from stages.rl.policy import state_arrays

        t0 = time.perf_counter()
        results = self.evaluator.run(PolicySpec(self.spec.task, self.test_kwargs,
                                                state_arrays(model.policy)), self.episodes,
                                     desc=f"test episodes at {model.num_timesteps} steps")
        self._eval_s += time.perf_counter() - t0
        finished = self.train_episodes
        self.train_episodes = []
        point = {"step": int(model.num_timesteps),
                 **{k: float(np.mean(results[k])) for k in ("success", "progress", "max_progress",
                                                            "return", "length", "grasped")},
                 "train_success": float(np.mean([e[0] for e in finished])) if finished else np.nan,
                 "train_progress": float(np.mean([e[1] for e in finished])) if finished else np.nan,
                 "train_episodes": float(len(finished))}
        wall = self.wall_s()
        timing = self.state.timing
        prev_step = self.state.curve[-1]["step"] if self.state.curve else point["step"]
        prev_train = (timing[-1]["wall_s"] - timing[-1]["eval_s"]) if timing else 0.0
        eval_total = self._eval_before + self._eval_s
        train_wall = wall - eval_total
        if self._resumed_at is not None:  # the first point of a resumed session: from its start
            prev_step, prev_train = self._resumed_at
            self._resumed_at = None
        rate = ((point["step"] - prev_step) / max(train_wall - prev_train, 1e-9)
                if point["step"] > prev_step else float("nan"))
        self.state.curve.append(point)
        timing.append({"wall_s": wall, "eval_s": eval_total, "steps_per_s": rate})
        log.info("%d steps: test success %.3f, progress %.3f", point["step"], point["success"],
                 point["progress"])
        self._echo(point, rate)

    def _echo(self, point: dict[str, float], rate: float) -> None:
        import typer

        train = ("" if np.isnan(point["train_success"]) else
                 f", training episodes {int(point['train_episodes'])}: success "
                 f"{point['train_success']:.2f}, progress {point['train_progress']:.2f}")
        typer.echo(f"{self.out.name} {point['step']:>8d} steps: {self.spec.eval_split} success {point['success']:.3f}, "
                   f"progress {point['progress']:.3f}, return {point['return']:.1f}{train}; "
                   f"{rate:.0f} env steps/s", err=True)

    def _write(self, model: Any, path: Path, complete: bool, overwrite: bool) -> Artifact:
        import stable_baselines3

        from stages.rl.policy import optimizer_arrays, state_arrays

        spec = self.spec
        opt_arrays, opt_scalars = optimizer_arrays(model.policy.optimizer)
        self.state.policy = state_arrays(model.policy)
        self.state.optimizer = opt_arrays
        rms = getattr(self.venv, "ret_rms", None)
        self.state.meta = {
            **self._identity(),
            "steps": int(model.num_timesteps), "target_steps": spec.steps, "complete": complete,
            "optimizer": opt_scalars,
            "return_rms": None if rms is None else {"mean": float(rms.mean), "var": float(rms.var),
                                                   "count": float(rms.count)},
            "observation": {k: list(v.shape) for k, v in model.observation_space.spaces.items()},
            "action_dim": int(model.action_space.shape[0]),
            "sb3_version": stable_baselines3.__version__,
        }
        provenance = {"host": platform.node(), "wall_s": self.wall_s(),
                      "eval_s": self._eval_before + self._eval_s,
                      "python": platform.python_version()}
        return write_run(path, self.state, config=self.config, inputs=self.inputs,
                         provenance=provenance, overwrite=overwrite)
