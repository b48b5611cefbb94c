"""Render one episode of a trained policy as a GIF, with progress and success drawn on the frames.

Example:

    dex show-episode runs/laptop-grasp-0.zarr --instance 3 --seed 0 --out episode.gif
    dex show-episode runs/laptop-grasp-0.zarr --instance 3 --placement-seed 1 --every 2 --size 320 --out episode.gif

The run's deterministic policy in its own env settings on object `--instance` of `--split`
at placement seed `--placement-seed` (for the grasp-based modes, planned in `--test-inits`, or
on the test split in the normal workspace in the run's own `--test-inits`, as `dex evaluate`
takes them), the env's draws seeded by `--seed` as `dex evaluate` seeds them: the episode
`dex evaluate --seed S` scores for that placement. Every `--every`-th control step is
rendered by pybullet's TinyRenderer from a camera looking at the object, with the step, the
task progress, the finger groups on the part and success written on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import ConfigError, InputNotFoundError, OutputExistsError, check_range


@dataclass
class ShowEpisodeConfig:
    run: Path
    out: Path
    instance: int = 0
    placement_seed: int = 0
    seed: int = 0
    test_inits: Path | None = None
    split: str = "test"
    workspace: str = "normal"  # placement area, as dex evaluate --workspace
    every: int = 2  # render every n-th control step
    size: int = 240  # frame height in pixels (width 4/3 of it)
    fps: int = 12
    overwrite: bool = False
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones

    def __post_init__(self) -> None:
        from stages.sim.objects import check_split
        from stages.sim.tasks.config import WORKSPACES, check_choice

        check_split(self.split)
        check_choice("workspace", self.workspace, WORKSPACES)
        check_range("--seed", self.seed, low=0)
        check_range("--every", self.every, low=1, high=1000)
        check_range("--size", self.size, low=32, high=2048)
        check_range("--fps", self.fps, low=1, high=100)
        if not self.run.exists():
            raise InputNotFoundError(f"{self.run} does not exist; train one with `dex train`")
        if self.out.suffix.lower() != ".gif":
            raise ConfigError(f"--out {self.out} must end in .gif")
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


def render_frame(env, size: int):
    """An RGB image (H, W, 3) of the env's world from a camera looking at the object."""
    import numpy as np

    from stages.sim.bullet import p

    world = env.world
    pos, _ = world.object_pose()
    target = pos + world.base_pos + np.array([0.0, 0.0, 0.1])
    view = p.computeViewMatrixFromYawPitchRoll(target.tolist(), 1.1, 40.0, -28.0, 0.0, 2)
    width = int(round(size * 4 / 3))
    proj = p.computeProjectionMatrixFOV(55.0, width / size, 0.05, 5.0)
    _, _, rgb, _, _ = p.getCameraImage(width, size, view, proj, renderer=p.ER_TINY_RENDERER,
                                       physicsClientId=world.client)
    return np.asarray(rgb, dtype=np.uint8).reshape(size, width, 4)[:, :, :3]


def run(cfg: ShowEpisodeConfig) -> Path:
    from PIL import Image, ImageDraw

    from stages.core.files import write_file_atomically
    from stages.rl.envs import make_env
    from stages.rl.evaluation import Episode, _reset_seed, run_episode, run_policy_spec
    from stages.rl.policy import inference_policy
    from stages.rl.runs import read_run

    state, art = read_run(cfg.run)
    task, mode = state.meta["task"], state.meta["init_mode"]
    spec, _ = run_policy_spec(state, art, cfg.split, cfg.workspace, cfg.test_inits, cfg.objects)
    env = make_env(task, spec.env_kwargs)
    policy = inference_policy(env.observation_space, env.action_space, spec.weights)
    frames: list[Image.Image] = []

    def frame(env, info) -> None:
        if env.t % cfg.every and not (info.get("sim_unstable") or env.t >= env.cfg.horizon):
            return
        image = Image.fromarray(render_frame(env, cfg.size))
        draw = ImageDraw.Draw(image)
        text = (f"{task} {mode}  step {env.t:3d}/{env.cfg.horizon}\nprogress {info['progress']:.2f}  "
                f"fingers on part {info['finger_groups']}\n"
                f"{'SUCCESS' if info['success_ever'] else 'not yet'}")
        draw.rectangle((0, 0, image.width, 40), fill=(0, 0, 0))
        draw.multiline_text((4, 2), text, fill=(120, 255, 120) if info["success_ever"] else (255, 255, 255))
        frames.append(image)

    episode = Episode(cfg.instance, cfg.placement_seed, _reset_seed(cfg.seed, cfg.instance, cfg.placement_seed))
    try:
        result = run_episode(env, policy, episode, frame=frame)
    finally:
        env.close()
    write_file_atomically(cfg.out, lambda tmp: frames[0].save(
        tmp, save_all=True, append_images=frames[1:], duration=int(1000 / cfg.fps), loop=0))
    typer.echo(f"wrote {cfg.out}: {len(frames)} frames of {task} {mode} on {cfg.split} instance "
               f"{cfg.instance}, placement seed {cfg.placement_seed}: "
               f"{'success' if result['success'] else 'no success'}, final progress "
               f"{result['progress']:.2f}, return {result['return']:.1f}, {int(result['length'])} steps")
    return cfg.out


def cli(
    run_path: Annotated[Path, typer.Argument(metavar="RUN", help="dex.run artifact (dex train).")],
    out: Annotated[Path, typer.Option(help="GIF to write.")],
    instance: Annotated[int, typer.Option(help="Object instance of the split.")] = 0,
    placement_seed: Annotated[int, typer.Option(help="Placement seed of the object.")] = 0,
    seed: Annotated[int, typer.Option(help="Seed of the env's draws (as dex evaluate --seed).")] = 0,
    test_inits: Annotated[Path | None, typer.Option(help="dex.inits of the split (default: the run's).")] = None,
    split: Annotated[str, typer.Option(help="Object instances: test or train.")] = "test",
    objects: Annotated[Path | None, typer.Option(help="Folder of PartNet-Mobility objects (docs/objects.md) instead of the generated ones.")] = None,
    workspace: Annotated[str, typer.Option(help="Placement area: normal or big (16x).")] = "normal",
    every: Annotated[int, typer.Option(help="Render every n-th control step.")] = 2,
    size: Annotated[int, typer.Option(help="Frame height in pixels.")] = 240,
    fps: Annotated[int, typer.Option(help="GIF frames per second.")] = 12,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")] = False,
) -> None:
    run(ShowEpisodeConfig(run=run_path, out=out, instance=instance, placement_seed=placement_seed,
                          seed=seed, test_inits=test_inits, split=split, workspace=workspace,
                          every=every, size=size,
                          fps=fps, overwrite=overwrite, objects=objects))
