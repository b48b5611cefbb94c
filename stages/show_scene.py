"""Draw a placed scene: the robot, the object, and both cameras' labelled clouds.

Example:

    dex show-scene --task laptop --instance 3 --seed 0 --out laptop3-scene.png

Builds the world of one task and instance, places the object as placement seed ``--seed``
places it, puts the robot in its home pose, and draws three panels: the initial camera's cloud
(the grasp-proposal view), the RL camera's 512-point observation with the 96 imagined hand
points, and a top view of both. Points are coloured by their ground-truth label. Writes a PNG.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import OutputExistsError
from stages.sim.layout import TASKS, check_task


@dataclass
class ShowSceneConfig:
    task: str  # one of laptop, faucet, bucket, toilet
    out: Path  # the PNG to write
    instance: int = 0  # instance index within the split
    split: str = "train"  # train or test
    seed: int = 0  # placement seed
    big: bool = False  # place in the 16x "big" workspace
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones
    overwrite: bool = False  # replace an existing PNG

    def __post_init__(self) -> None:
        check_task(self.task)
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


def run(cfg: ShowSceneConfig) -> Path:
    from stages.sim.plots import draw_scene
    from stages.sim.scene import capture_demo_scene

    scene = capture_demo_scene(cfg.task, cfg.split, cfg.instance, cfg.seed, big=cfg.big,
                               objects_dir=cfg.objects)
    draw_scene(scene, cfg.out)
    typer.echo(
        f"wrote {cfg.out}: {cfg.task} {cfg.split} #{cfg.instance}, seed {cfg.seed}; "
        f"initial cloud {len(scene.initial_points)} points, RL cloud {len(scene.rl_points)} points"
    )
    return cfg.out


def cli(
    task: Annotated[str, typer.Option(help=f"Task: {', '.join(TASKS)}.")],
    out: Annotated[Path, typer.Option(help="PNG to write.")],
    instance: Annotated[int, typer.Option(help="Instance index within the split.")] = 0,
    split: Annotated[str, typer.Option(help="train or test.")] = "train",
    seed: Annotated[int, typer.Option(help="Placement seed.")] = 0,
    big: Annotated[bool, typer.Option("--big", help="16x placement area.")] = False,
    objects: Annotated[
        Path | None, typer.Option(help="Folder of PartNet-Mobility objects (docs/objects.md).")
    ] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing PNG.")] = False,
) -> None:
    run(ShowSceneConfig(task, out, instance, split, seed, big, objects, overwrite))
