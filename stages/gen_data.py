"""Generate a labelled point-cloud dataset: segmentation (PointNet1) or backbone pretraining.

Example:

    dex gen-data --task faucet --kind seg --split train --n 3000 --out data/faucet/seg-train.zarr
    dex gen-data --task faucet --kind seg --split test --n 480 --out data/faucet/seg-test.zarr
    dex gen-data --task faucet --kind pretrain --split train --n 6000 --workers 2 --out data/faucet/pretrain-train.zarr

    # one shard per machine, then merge (same content hash as one run)
    dex gen-data --task faucet --kind seg --n 3000 --shard 0/4 --out shard0.zarr
    dex gen-data --merge shard*.zarr --out data/faucet/seg-train.zarr

`--kind seg`: initial-camera clouds of randomly placed instances of the split, functional
joint uniform over its range, robot retracted; the points above the table, 2048 per cloud
(uniform random subset), labelled functional part (1) or not (0) -> `dex.seg_data`.
`--kind pretrain`: RL-camera observations (crop, 512 points, sensor noise) with the robot in
random poses around the object, labelled functional part, object body, arm, hand ->
`dex.pretrain_data`. Both keep every point's 5-class ground truth (`labels_gt`) and are in the
robot base frame.

Sample i depends on (task, kind, split, i, seed) only, so the dataset is the same for any
`--workers` and any sharding. Prints the counts and the class balance.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from stages.core.errors import ConfigError, OutputExistsError, check_finite_fields
from stages.sim.layout import TASKS

if TYPE_CHECKING:
    from stages.datasets.samples import DataSpec


@dataclass
class GenDataConfig:
    out: Path  # the dataset artifact to write
    task: str | None = None  # one of laptop, faucet, bucket, toilet (not with --merge)
    kind: str = "seg"  # seg or pretrain
    split: str = "train"  # which object instances: train or test
    n: int = 3000  # samples in the whole dataset (all shards)
    seed: int = 0  # root seed
    points: int = 0  # points per cloud; 0: 2048 for seg, 512 for pretrain
    big_fraction: float = -1.0  # share of placements in the 16x area; < 0: 0.2 seg, 0 pretrain
    workers: int = 1  # worker processes
    shard: str | None = None  # "i/n": write shard i of n
    merge: list[Path] = field(default_factory=list)  # shards to merge instead of generating
    overwrite: bool = False  # replace an existing output
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones

    def __post_init__(self) -> None:
        check_finite_fields(self)
        if self.merge:
            if self.task is not None or self.shard is not None or self.objects is not None:
                raise ConfigError("--merge takes the shard artifacts and --out only; leave out "
                                  "--task, --shard and --objects")
        elif self.task is None:
            raise ConfigError(f"pass --task (one of {', '.join(TASKS)}), or --merge SHARDS")
        else:
            self.spec()  # checks task, kind, split and sizes
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")

    def spec(self) -> DataSpec:
        from stages.datasets.samples import DataSpec

        assert self.task is not None
        return DataSpec(self.task, self.kind, self.split, self.n, self.seed, self.points,
                        self.big_fraction, None if self.objects is None else str(self.objects))


def run(cfg: GenDataConfig) -> Path:
    from stages.datasets.parallel import Shard, generate
    from stages.datasets.store import merge_datasets, summary, write_dataset

    if cfg.merge:
        art = merge_datasets(cfg.merge, cfg.out, config=cfg, overwrite=cfg.overwrite)
    else:
        spec = cfg.spec()
        shard = Shard.parse(cfg.shard) if cfg.shard else Shard(0, 1)
        indices = shard.indices(spec.n)
        arrays = generate(spec, indices, workers=cfg.workers)
        art = write_dataset(cfg.out, spec, arrays, stage="gen-data", config=cfg,
                            overwrite=cfg.overwrite)
    s = summary(art)
    balance = ", ".join(f"{c} {v:.1%}" for c, v in s["class_share"].items())
    start, stop = s["sample_range"]
    typer.echo(
        f"wrote {cfg.out}: {art.meta['task']} {art.meta['kind']} {art.meta['split']}, samples "
        f"{start}..{stop - 1} of {art.meta['n']} over {s['instances']} instances, {s['points']} "
        f"points each; class balance {balance}; clouds short of {s['points']} points: "
        f"{s['short_clouds']} (median {s['visible_points_median']:.0f} seen), empty: "
        f"{s['empty_clouds']}"
    )
    return cfg.out


def cli(
    out: Annotated[Path, typer.Option(help="Dataset artifact to write (.zarr).")],
    shards: Annotated[list[Path] | None, typer.Argument(help="With --merge: the shard artifacts.")] = None,
    task: Annotated[str | None, typer.Option(help=f"Task: {', '.join(TASKS)}.")] = None,
    kind: Annotated[str, typer.Option(help="Dataset kind: seg or pretrain.")] = "seg",
    split: Annotated[str, typer.Option(help="Object instances: train or test.")] = "train",
    objects: Annotated[Path | None, typer.Option(help="Folder of PartNet-Mobility objects (docs/objects.md) instead of the generated ones.")] = None,
    n: Annotated[int, typer.Option(help="Samples in the whole dataset.")] = 3000,
    seed: Annotated[int, typer.Option(help="Root seed.")] = 0,
    points: Annotated[int, typer.Option(help="Points per cloud (0: 2048 seg, 512 pretrain).")] = 0,
    big_fraction: Annotated[float, typer.Option(help="Share of placements in the 16x area (<0: kind default).")] = -1.0,
    workers: Annotated[int, typer.Option(help="Worker processes.")] = 1,
    shard: Annotated[str | None, typer.Option(help="Write shard i of n, as i/n.")] = None,
    merge: Annotated[bool, typer.Option("--merge", help="Merge the SHARDS into --out.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")] = False,
) -> None:
    from stages.datasets.parallel import merge_paths

    run(GenDataConfig(out=out, task=task, kind=kind, split=split, n=n, seed=seed, points=points,
                      big_fraction=big_fraction, workers=workers, shard=shard,
                      merge=merge_paths(shards, merge, "gen-data"), overwrite=overwrite,
                      objects=objects))
