"""Train the functional-part segmentation net (PointNet1) on a `dex gen-data --kind seg` dataset.

Example:

    dex train-seg data/faucet/seg-train.zarr --val data/faucet/seg-test.zarr --out models/faucet-seg.zarr

A PointNet (GELU, cross entropy, as the paper; Adam, batch 32) classifies every point of an
initial-camera cloud as functional part or not; each epoch it sees a random 1024-point subset
of every training cloud, scaled and turned at random (the test instances differ in shape). After each epoch it reports the per-class IoU on
`--val`, a dataset drawn from the TEST instances, and keeps the epoch with the best
functional-part IoU; it stops early when that has not improved for `--patience` epochs (or
after `--time-limit-min`). A checkpoint beside the output (`.NAME.ckpt`) is written after every
epoch; `--resume` continues from it. Writes a `dex.model` artifact (weights, architecture,
per-epoch history, IoUs, training time) that `dex segment` reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from stages.core.errors import OutputExistsError, check_finite_fields

if TYPE_CHECKING:
    from stages.nets.training import TrainSettings


@dataclass
class TrainSegConfig:
    data: Path  # dex.seg_data training set
    val: Path  # dex.seg_data validation set, of the test split
    out: Path  # dex.model to write
    arch: str = "pointnet"  # architecture preset: pointnet or smallpn
    epochs: int = 100  # most epochs
    batch_size: int = 32  # clouds per step
    lr: float = 1e-3  # Adam learning rate
    lr_schedule: str = "constant"  # constant or cosine (over --epochs)
    patience: int = 10  # epochs without a better validation IoU before stopping
    train_points: int = 1024  # points per training cloud (random subset each epoch); 0: all
    augment_scale: float = 0.15  # per-axis scale factors in 1 +- this, per cloud and epoch
    augment_yaw_deg: float = 30.0  # turns about the vertical in +- this
    time_limit_min: float = 0.0  # stop after the epoch that passes this; 0: no limit
    threads: int = 2  # torch threads
    seed: int = 0  # weights and shuffling
    resume: bool = False  # continue from the checkpoint beside --out
    overwrite: bool = False  # replace an existing model

    def __post_init__(self) -> None:
        check_finite_fields(self)
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")
        self.settings()  # checks the numbers

    def settings(self) -> TrainSettings:
        from stages.nets.training import TrainSettings

        return TrainSettings(
            epochs=self.epochs, batch_size=self.batch_size, lr=self.lr, patience=self.patience,
            train_points=self.train_points, seed=self.seed, threads=self.threads,
            time_limit_s=self.time_limit_min * 60.0, augment_scale=self.augment_scale,
            augment_yaw_deg=self.augment_yaw_deg, lr_schedule=self.lr_schedule,
        )


def run(cfg: TrainSegConfig) -> Path:
    from stages.nets.training import train_on_datasets

    art, result = train_on_datasets("seg", cfg.data, cfg.val, cfg.out, cfg.arch, cfg.settings(),
                                    stage="train-seg", config=cfg, overwrite=cfg.overwrite,
                                    resume=cfg.resume)
    m, t = art.meta["metrics"], {**art.meta["training"], **art.header["provenance"]}
    typer.echo(
        f"wrote {cfg.out}: {art.meta['task']} PointNet1, functional-part IoU "
        f"{m['val_iou']['functional_part']:.4f} (non-functional {m['val_iou']['non_functional']:.4f}) "
        f"on {m['val_data']['samples']} {m['val_data']['split']} clouds at epoch {m['best_epoch']} "
        f"of {t['epochs_run']} ({t['stopped']}); {t['seconds']:.0f} s, {t['seconds_per_epoch']:.1f} s/epoch, "
        f"{t['threads']} threads"
    )
    return cfg.out


def cli(
    data: Annotated[Path, typer.Argument(help="dex.seg_data training set.")],
    val: Annotated[Path, typer.Option(help="dex.seg_data of the test split, for IoU and early stopping.")],
    out: Annotated[Path, typer.Option(help="dex.model artifact to write.")],
    arch: Annotated[str, typer.Option(help="Architecture preset: pointnet or smallpn.")] = "pointnet",
    epochs: Annotated[int, typer.Option(help="Most epochs.")] = 100,
    batch_size: Annotated[int, typer.Option(help="Clouds per step.")] = 32,
    lr: Annotated[float, typer.Option(help="Adam learning rate.")] = 1e-3,
    lr_schedule: Annotated[str, typer.Option(help="constant or cosine (over --epochs).")] = "constant",
    patience: Annotated[int, typer.Option(help="Epochs without improvement before stopping.")] = 10,
    train_points: Annotated[int, typer.Option(help="Points per training cloud (0: all).")] = 1024,
    augment_scale: Annotated[float, typer.Option(help="Scale augmentation: factors in 1 +- this.")] = 0.15,
    augment_yaw_deg: Annotated[float, typer.Option(help="Yaw augmentation: turns in +- this.")] = 30.0,
    time_limit_min: Annotated[float, typer.Option(help="Stop after this many minutes (0: none).")] = 0.0,
    threads: Annotated[int, typer.Option(help="Torch threads.")] = 2,
    seed: Annotated[int, typer.Option(help="Seed of weights and shuffling.")] = 0,
    resume: Annotated[bool, typer.Option("--resume", help="Continue from the checkpoint.")] = False,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing model.")] = False,
) -> None:
    run(TrainSegConfig(
        data=data, val=val, out=out, arch=arch, epochs=epochs,
        batch_size=batch_size, lr=lr, lr_schedule=lr_schedule, patience=patience,
        train_points=train_points, augment_scale=augment_scale, augment_yaw_deg=augment_yaw_deg,
        time_limit_min=time_limit_min, threads=threads, seed=seed, resume=resume,
        overwrite=overwrite,
    ))
