"""Train a PPO policy on a task from one init mode: phase two, a dex.run artifact with its learning curve.

Example:

    dex train --task laptop --init grasp --inits inits-train.zarr --test-inits inits-test.zarr --backbone backbone.zarr --steps 100000 --seed 0 --out runs/laptop-grasp-0.zarr
    dex train --task laptop --init fixed --test-inits inits-test.zarr --steps 100000 --out runs/laptop-fixed-0.zarr
    dex train ... --out runs/laptop-grasp-0.zarr --resume      # continue a killed run

Upstream stable-baselines3 PPO on the task env (`dex/<Task>-v0`): `--n-envs` worker processes
with one torch thread each; the policy is DexArt's network (smallpn point branch on the 512
observed + 96 imagined points, a state MLP on proprioception and the part's goal, 64-64 heads),
its point branch initialised from `--backbone` (a `dex pretrain` model). `--init`: fixed
(DexArt's start pose), grasp (the planned dexterous grasp of `--inits`, closed on the part), mgp
(its palm position only), mgpr (position and rotation). Every hyperparameter is a flag; their
defaults and the reasons are in `stages/rl/config.py`.

Every `--eval-every` env steps (and at 0) the deterministic policy runs the fixed TEST
episodes (`--eval-episodes` placements per test object from `--test-inits`, the same for every
init mode; `--eval-split train`: train objects from `--inits`, for choosing settings) and a curve point is printed and recorded: test success, progress, return, length,
the training episodes' success, env steps/s. Every `--checkpoint-every` steps a checkpoint
beside the output (`.NAME.ckpt`) is replaced; `--resume` continues a killed or stopped run
(or extends a finished one to a larger `--steps`) with its step count and curve. `--max-minutes`
stops cleanly at a checkpoint. `--tensorboard DIR` also logs SB3's scalars (the `tensorboard`
extra). Writes a `dex.run` artifact: weights and optimizer state as arrays (no pickle), the
settings, the inputs' hashes and the curve; wall times in its unhashed header.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import (
    ConfigError,
    InputNotFoundError,
    OutputExistsError,
    check_finite_fields,
    check_range,
)
from stages.rl.config import RLSettings, check_init_mode
from stages.sim.layout import TASKS


@dataclass
class TrainConfig:
    task: str  # laptop, faucet, bucket or toilet
    out: Path  # the dex.run artifact to write
    init: str = "grasp"  # fixed, grasp, mgp or mgpr
    inits: Path | None = None  # train-split dex.inits (grasp, mgp, mgpr)
    test_inits: Path | None = None  # test-split dex.inits: the curve's placements
    backbone: Path | None = None  # dex pretrain model for the point branch
    steps: int = 100_000  # env steps in all
    seed: int = 0
    eval_every: int = 10_000  # env steps between curve points
    eval_episodes: int = 2  # test episodes per test object at each curve point
    eval_workers: int = 2  # processes for the curve's episodes
    eval_split: str = "test"  # the curve's objects: test (reporting) or train (choosing settings)
    checkpoint_every: int = 10_000
    max_minutes: float = 0.0  # stop at a checkpoint after this long; 0: no limit
    tensorboard: Path | None = None
    resume: bool = False
    overwrite: bool = False
    settings: RLSettings = field(default_factory=RLSettings)
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones

    def __post_init__(self) -> None:
        check_finite_fields(self)
        from stages.sim.layout import check_task

        check_task(self.task)
        check_init_mode(self.init)
        for name, low in (("steps", 1), ("eval_every", 1), ("eval_episodes", 1),
                          ("eval_workers", 1), ("checkpoint_every", 1)):
            check_range(f"--{name.replace('_', '-')}", getattr(self, name), low=low)
        check_range("--max-minutes", self.max_minutes, low=0.0)
        check_range("--eval-workers", self.eval_workers, high=64)
        # SB3 seeds numpy's legacy generator with it; resumed sessions offset the env seeds.
        check_range("--seed", self.seed, low=0, high=2**31 - 1)
        if self.init != "fixed" and self.inits is None:
            raise ConfigError(f"--init {self.init} starts from planned grasps; pass --inits "
                              "INITS.zarr (dex plan-inits --split train)")
        if self.eval_split not in ("test", "train"):
            raise ConfigError(f"--eval-split must be test or train, got {self.eval_split!r}")
        if self.eval_split == "test" and self.init != "fixed" and self.test_inits is None:
            raise ConfigError(f"--init {self.init} is evaluated on planned test grasps; pass "
                              "--test-inits INITS.zarr (dex plan-inits --split test)")
        for name in ("inits", "test_inits", "backbone"):
            path = getattr(self, name)
            if path is not None and not Path(path).exists():
                raise InputNotFoundError(f"{path} does not exist; check --{name.replace('_', '-')}")
        if self.tensorboard is not None:
            try:
                import tensorboard  # noqa: F401
            except ImportError:
                raise ConfigError("--tensorboard needs the tensorboard extra: pip install -e "
                                  "'.[tensorboard]'") from None
        if self.out.exists() and not (self.overwrite or self.resume):
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it or "
                                    "--resume to extend it")
        from stages.rl.runs import checkpoint_path

        if checkpoint_path(self.out).exists() and not (self.overwrite or self.resume):
            raise OutputExistsError(f"{checkpoint_path(self.out)} holds an unfinished run; pass "
                                    "--resume to continue it or --overwrite to start afresh")


def run(cfg: TrainConfig) -> Path:
    from stages.core.artifacts import read_artifact
    from stages.rl.evaluation import episodes_for
    from stages.rl.runs import checkpoint_path
    from stages.rl.trainer import RunSpec, Trainer

    if cfg.resume and not (checkpoint_path(cfg.out).exists() or cfg.out.exists()):
        raise InputNotFoundError(f"--resume: neither {cfg.out} nor its checkpoint "
                                 f"{checkpoint_path(cfg.out)} exists; start without --resume")
    if cfg.overwrite and not cfg.resume and checkpoint_path(cfg.out).exists():
        import shutil

        shutil.rmtree(checkpoint_path(cfg.out))
    inputs = []
    if cfg.inits is not None and cfg.init != "fixed":
        inputs.append(read_artifact(cfg.inits, "dex.inits"))
    if cfg.test_inits is not None:
        inputs.append(read_artifact(cfg.test_inits, "dex.inits"))
    if cfg.backbone is not None:
        inputs.append(read_artifact(cfg.backbone, "dex.model"))
    curve_inits = cfg.test_inits if cfg.eval_split == "test" else cfg.inits
    episodes = episodes_for(cfg.task, cfg.eval_split, cfg.init, curve_inits, cfg.eval_episodes,
                            cfg.seed, cfg.objects)
    spec = RunSpec(cfg.task, cfg.init, cfg.inits, curve_inits, cfg.backbone, cfg.steps,
                   cfg.seed, cfg.settings, cfg.eval_every, cfg.eval_episodes, cfg.eval_workers,
                   cfg.checkpoint_every, cfg.tensorboard, max_wall_s=60.0 * cfg.max_minutes,
                   eval_split=cfg.eval_split, objects=cfg.objects)
    trainer = Trainer(spec, cfg.out, cfg, inputs, episodes, resume=cfg.resume,
                      overwrite=cfg.overwrite)
    art = trainer.run()
    m = art.meta
    last = trainer.state.curve[-1]
    rate = art.header["provenance"]["curve"]["steps_per_s"]
    where = cfg.out if m["complete"] else art.path
    typer.echo(f"wrote {where}: {m['task']} {m['init_mode']} seed {m['seed']}, {m['steps']} of "
               f"{m['target_steps']} env steps{'' if m['complete'] else ' (stopped; --resume continues)'}; "
               f"test success {last['success']:.3f} ({len(episodes)} episodes), progress "
               f"{last['progress']:.3f}; {art.header['provenance']['wall_s'] / 60:.1f} min, "
               f"median {_median(rate):.0f} env steps/s")
    return cfg.out


def _median(values: list[float]) -> float:
    import numpy as np

    finite = [float(v) for v in values if v is not None and np.isfinite(float(v))]
    return float(np.median(finite)) if finite else float("nan")


def cli(
    task: Annotated[str, typer.Option(help=f"Task: {', '.join(TASKS)}.")],
    out: Annotated[Path, typer.Option(help="dex.run artifact to write.")],
    init: Annotated[str, typer.Option(help="Init mode: fixed, grasp, mgp or mgpr.")] = "grasp",
    inits: Annotated[Path | None, typer.Option(help="dex.inits of the train split (grasp, mgp, mgpr).")] = None,
    test_inits: Annotated[Path | None, typer.Option(help="dex.inits of the test split: the curve's placements.")] = None,
    backbone: Annotated[Path | None, typer.Option(help="dex pretrain model for the point branch.")] = None,
    objects: Annotated[Path | None, typer.Option(help="Folder of PartNet-Mobility objects (docs/objects.md) instead of the generated ones.")] = None,
    steps: Annotated[int, typer.Option(help="Env steps in all.")] = 100_000,
    seed: Annotated[int, typer.Option(help="Seed of weights, envs and episodes.")] = 0,
    eval_every: Annotated[int, typer.Option(help="Env steps between curve points.")] = 10_000,
    eval_episodes: Annotated[int, typer.Option(help="Test episodes per test object per curve point.")] = 2,
    eval_workers: Annotated[int, typer.Option(help="Processes for the curve's episodes.")] = 2,
    eval_split: Annotated[str, typer.Option(help="The curve's objects: test, or train to choose settings.")] = "test",
    checkpoint_every: Annotated[int, typer.Option(help="Env steps between checkpoints.")] = 10_000,
    max_minutes: Annotated[float, typer.Option(help="Stop at a checkpoint after this long (0: none).")] = 0.0,
    tensorboard: Annotated[Path | None, typer.Option(help="TensorBoard log folder (extra 'tensorboard').")] = None,
    n_envs: Annotated[int, typer.Option(help="Env worker processes.")] = RLSettings.n_envs,
    n_steps: Annotated[int, typer.Option(help="Env steps per worker per rollout.")] = RLSettings.n_steps,
    batch_size: Annotated[int, typer.Option(help="Samples per minibatch.")] = RLSettings.batch_size,
    n_epochs: Annotated[int, typer.Option(help="Passes over each rollout.")] = RLSettings.n_epochs,
    lr: Annotated[float, typer.Option(help="Adam learning rate (at the start, with --lr-schedule linear).")] = RLSettings.lr,
    lr_schedule: Annotated[str, typer.Option(help="Learning rate: constant, or linear (annealed to 0 at --steps).")] = RLSettings.lr_schedule,
    gamma: Annotated[float, typer.Option(help="Discount.")] = RLSettings.gamma,
    gae_lambda: Annotated[float, typer.Option(help="GAE lambda.")] = RLSettings.gae_lambda,
    clip_range: Annotated[float, typer.Option(help="PPO ratio clip.")] = RLSettings.clip_range,
    ent_coef: Annotated[float, typer.Option(help="Entropy bonus weight.")] = RLSettings.ent_coef,
    vf_coef: Annotated[float, typer.Option(help="Value loss weight.")] = RLSettings.vf_coef,
    max_grad_norm: Annotated[float, typer.Option(help="Gradient norm clip.")] = RLSettings.max_grad_norm,
    log_std_init: Annotated[float, typer.Option(help="Initial log std of the actions (noise).")] = RLSettings.log_std_init,
    norm_reward: Annotated[bool, typer.Option(help="Scale rewards by the running return spread.")] = RLSettings.norm_reward,
    update_threads: Annotated[int, typer.Option(help="Torch threads during the PPO update.")] = RLSettings.update_threads,
    rollout_threads: Annotated[int, typer.Option(help="Torch threads of the rollout's inference.")] = RLSettings.rollout_threads,
    gather_max: Annotated[bool, typer.Option(help="Max-pool by gather (exact, faster).")] = RLSettings.gather_max,
    pick_bf16: Annotated[bool, typer.Option(help="Max-pool winners by a bfloat16 matmul (faster).")] = RLSettings.pick_bf16,
    hand_action: Annotated[str, typer.Option(help="Hand action: absolute (DexArt) or relative to the start.")] = RLSettings.hand_action,
    hand_action_scale: Annotated[float, typer.Option(help="Relative hand action's reach (of the half-range).")] = RLSettings.hand_action_scale,
    grasp_start: Annotated[str, typer.Option(help="Grasp start: execute (close on the part) or teleport.")] = RLSettings.grasp_start,
    grasp_press_s: Annotated[float, typer.Option(help="After the grasp closes, press the palm out of its face this long (s; 0: no press).")] = RLSettings.grasp_press_s,
    grasp_press_mps: Annotated[float, typer.Option(help="The press's palm speed (m/s).")] = RLSettings.grasp_press_mps,
    twist_origin: Annotated[str, typer.Option(help="The action's turns about: palm (DexArt) or part_axis (the functional joint's axis).")] = RLSettings.twist_origin,
    finger_target: Annotated[str, typer.Option(help="r_finger's target: goal_point or part_surface.")] = RLSettings.finger_target,
    grasp_bonus: Annotated[float, typer.Option(help="Reward per step while 'grasped' holds (0: the paper's).")] = RLSettings.grasp_bonus,
    grasp_bonus_scale: Annotated[str, typer.Option(help="Grasp bonus: flat, or progress (times the task's progress).")] = RLSettings.grasp_bonus_scale,
    palm_weight: Annotated[float, typer.Option(help="Weight of the palm's distance to the part in r_finger.")] = RLSettings.palm_weight,
    palm_lambda: Annotated[float, typer.Option(help="Ceiling of the palm's -distance in r_finger (m, <= 0).")] = RLSettings.palm_lambda,
    palm_bonus: Annotated[float, typer.Option(help="Reward per step with the palm on the part, times progress (laptop, faucet).")] = RLSettings.palm_bonus,
    progress_gate: Annotated[str, typer.Option(help="Progress pays: always (none), while fingers hold the part (fingers), or grasped.")] = RLSettings.progress_gate,
    progress_gate_floor: Annotated[float, typer.Option(help="Share of progress paid while --progress-gate's rule does not hold (0 to 1).")] = RLSettings.progress_gate_floor,
    palm_frame: Annotated[str, typer.Option(help="What r_palm holds the palm's turn to: task (the part; the bucket's base), part or base.")] = RLSettings.palm_frame,
    completion: Annotated[str, typer.Option(help="Completion bonus delta (H - t): per_step (each success step, the episode runs on) or terminal (once; the episode ends at success, as DexArt's laptop and faucet).")] = RLSettings.completion,
    completion_delta: Annotated[float, typer.Option(help="delta of the completion bonus (DexArt's laptop and faucet: 1.2, terminal).")] = RLSettings.completion_delta,
    horizon: Annotated[int, typer.Option(help="Env steps per episode.")] = RLSettings.horizon,
    solver_iterations: Annotated[int, typer.Option(help="pybullet solver iterations.")] = RLSettings.solver_iterations,
    workspace: Annotated[str, typer.Option(help="Placement area: normal or big (16x).")] = RLSettings.workspace,
    resume: Annotated[bool, typer.Option("--resume", help="Continue from the checkpoint (or extend --out).")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing run.")] = False,
) -> None:
    settings = RLSettings(
        n_envs=n_envs, n_steps=n_steps, batch_size=batch_size, n_epochs=n_epochs, lr=lr,
        lr_schedule=lr_schedule,
        gamma=gamma, gae_lambda=gae_lambda, clip_range=clip_range, ent_coef=ent_coef,
        vf_coef=vf_coef, max_grad_norm=max_grad_norm, log_std_init=log_std_init,
        norm_reward=norm_reward, update_threads=update_threads,
        rollout_threads=rollout_threads, gather_max=gather_max, pick_bf16=pick_bf16,
        hand_action=hand_action, hand_action_scale=hand_action_scale, grasp_start=grasp_start,
        grasp_press_s=grasp_press_s, grasp_press_mps=grasp_press_mps,
        twist_origin=twist_origin, finger_target=finger_target, grasp_bonus=grasp_bonus, grasp_bonus_scale=grasp_bonus_scale,
        palm_weight=palm_weight, palm_lambda=palm_lambda, palm_bonus=palm_bonus, progress_gate=progress_gate,
        progress_gate_floor=progress_gate_floor, palm_frame=palm_frame, completion=completion, completion_delta=completion_delta,
        horizon=horizon, solver_iterations=solver_iterations,
        workspace=workspace)
    run(TrainConfig(task=task, out=out, init=init, inits=inits, test_inits=test_inits,
                    backbone=backbone, steps=steps, seed=seed, eval_every=eval_every,
                    eval_episodes=eval_episodes, eval_workers=eval_workers, eval_split=eval_split,
                    checkpoint_every=checkpoint_every, max_minutes=max_minutes,
                    tensorboard=tensorboard, resume=resume, overwrite=overwrite, settings=settings,
                    objects=objects))
