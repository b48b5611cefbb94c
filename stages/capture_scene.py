"""Capture initial-camera scenes of placed objects (phase one's input) as a `dex.scenes` artifact.

Example:

    dex capture-scene --task laptop --split test --instance 3 --seed 0 --out scene.zarr
    dex capture-scene --task laptop --split test --instance 3 --instance 5 --n 4 --out scenes.zarr

For each instance (`--instance`, repeatable; default every instance of the split) and each of
`--n` placement seeds `--seed`, `--seed + 1`, ...: the object is placed as
`placement_rng(task, split, instance, seed)` places it (the task environments re-place it the
same way), its functional part at the start state, the robot retracted; the initial camera
(320x240) aims at it with DexArt's pose jitter and its cloud is cut to the box around the
object, table rim included. Stores per scene the points in the robot base and camera frames
(padded; `valid` marks real points), the ground-truth labels, the camera's K, pose and image
size, and the placement. `dex segment` adds the functional-part mask.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import ConfigError, OutputExistsError
from stages.sim.layout import TASKS, check_task
from stages.sim.objects import N_INSTANCES, check_split


@dataclass
class CaptureSceneConfig:
    task: str  # one of laptop, faucet, bucket, toilet
    out: Path  # the dex.scenes artifact to write
    split: str = "test"  # train or test
    instances: list[int] = field(default_factory=list)  # instance indices; empty: all of the split
    seed: int = 0  # first placement seed
    n: int = 1  # placements per instance: seeds seed .. seed + n - 1
    big: bool = False  # place in the 16x "big" workspace
    overwrite: bool = False  # replace an existing artifact

    def __post_init__(self) -> None:
        check_task(self.task)
        check_split(self.split)
        if self.n < 1:
            raise ConfigError(f"--n must be at least 1, got {self.n}")
        count = N_INSTANCES[self.split]
        bad = [i for i in self.instances if not 0 <= i < count]
        if bad:
            raise ConfigError(f"instance {bad[0]} is out of range for the {self.split} split; "
                              f"expected 0 to {count - 1}")
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")

    def instance_list(self) -> list[int]:
        return list(self.instances) or list(range(N_INSTANCES[self.split]))


def run(cfg: CaptureSceneConfig) -> Path:
    from stages.datasets.scenes import capture_sim_scenes, write_scenes

    seeds = list(range(cfg.seed, cfg.seed + cfg.n))
    captures = capture_sim_scenes(cfg.task, cfg.split, cfg.instance_list(), seeds, big=cfg.big)
    art = write_scenes(cfg.out, captures, task=cfg.task, split=cfg.split, stage="capture-scene",
                       config=cfg, overwrite=cfg.overwrite, meta={"big": cfg.big})
    valid = art.load("valid").sum(axis=1)
    typer.echo(
        f"wrote {cfg.out}: {len(captures)} {cfg.task} {cfg.split} scenes "
        f"({len(cfg.instance_list())} instances x {cfg.n} placements), "
        f"{int(valid.min())}..{int(valid.max())} points each"
    )
    return cfg.out


def cli(
    task: Annotated[str, typer.Option(help=f"Task: {', '.join(TASKS)}.")],
    out: Annotated[Path, typer.Option(help="dex.scenes artifact to write.")],
    split: Annotated[str, typer.Option(help="train or test.")] = "test",
    instance: Annotated[list[int] | None, typer.Option(help="Instance index (repeatable; default: all).")] = None,
    seed: Annotated[int, typer.Option(help="First placement seed.")] = 0,
    n: Annotated[int, typer.Option(help="Placements per instance (seeds seed..seed+n-1).")] = 1,
    big: Annotated[bool, typer.Option("--big", help="16x placement area.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing artifact.")] = False,
) -> None:
    run(CaptureSceneConfig(task, out, split, list(instance or []), seed, n, big, overwrite))
