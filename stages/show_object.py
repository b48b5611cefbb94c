"""Draw one object instance with its functional part highlighted and its goal point.

Example:

    dex show-object --task laptop --instance 3 --out laptop3.png
    dex show-object --task faucet --instance 0 --split test --out faucet-test0.png
    dex show-object --task bucket --objects ~/partnet/bucket --instance 2 --out bucket2.png

Reads a generated instance (made and cached on first use) or one from a PartNet-Mobility
folder (--objects). Writes a PNG (1000 x 500 px at the default --dpi) with two views at the
start state: from the robot's side, and from the side with the done state ghosted. The
functional part is orange, the goal point (the red ball the fingers approach) red. An existing
PNG is kept unless --overwrite.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import ConfigError, OutputExistsError
from stages.sim.layout import TASKS, check_task
from stages.sim.objects import check_split


@dataclass
class ShowObjectConfig:
    task: str  # one of laptop, faucet, bucket, toilet
    out: Path  # the PNG to write
    instance: int = 0  # instance index within the split
    split: str = "train"  # train or test
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones
    dpi: int = 100  # image resolution: the figure is 10 x 5 inches
    overwrite: bool = False  # replace an existing PNG

    def __post_init__(self) -> None:
        check_task(self.task)
        check_split(self.split)
        if self.out.suffix.lower() != ".png":
            raise ConfigError(f"--out {self.out} must end in .png")
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


def run(cfg: ShowObjectConfig) -> Path:
    from stages.sim.objects import get_instance
    from stages.sim.objects.draw import draw_instance

    inst = get_instance(cfg.task, cfg.split, cfg.instance, objects_dir=cfg.objects)
    draw_instance(inst, cfg.out, dpi=cfg.dpi)
    typer.echo(f"wrote {cfg.out}: {inst.name}, functional part {inst.functional_link!r}, "
               f"goal point {inst.goal_point_local} in its frame")
    return cfg.out


def cli(
    task: Annotated[str, typer.Option(help=f"Task: {', '.join(TASKS)}.")],
    out: Annotated[Path, typer.Option(help="PNG to write.")],
    instance: Annotated[int, typer.Option(help="Instance index within the split.")] = 0,
    split: Annotated[str, typer.Option(help="train or test.")] = "train",
    objects: Annotated[Path | None, typer.Option(help="Folder of PartNet-Mobility objects.")] = None,
    dpi: Annotated[int, typer.Option(help="Resolution (the figure is 10 x 5 inches).")] = 100,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing PNG.")] = False,
) -> None:
    run(ShowObjectConfig(task=task, out=out, instance=instance, split=split, objects=objects,
                         dpi=dpi, overwrite=overwrite))
