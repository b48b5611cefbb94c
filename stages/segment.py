"""Segment the functional part of captured scenes: add `functional_mask` to a `dex.scenes` artifact.

Example:

    dex segment scene.zarr --model models/laptop-seg.zarr
    dex segment scene.zarr --oracle-seg --overwrite          # the ground-truth mask instead
    dex segment scene.zarr --model models/laptop-seg.zarr --out scene-seg.zarr

Runs the `dex train-seg` net on each scene's points above the table (the points it was trained
on; the others are never functional), in random sub-clouds of its training size, and stores the
mask of the points it calls functional as `functional_mask` (scene, point) bool. The artifact is
rewritten atomically (built beside it, then swapped in) with the model recorded as an input;
`--out` writes a new artifact instead. `--oracle-seg` stores the ground-truth mask
(`labels_gt == FUNCTIONAL_PART`). Prints the functional points found and, where the scenes have
ground truth, the IoU against it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import typer

from stages.core.errors import ConfigError, OutputExistsError


@dataclass
class SegmentConfig:
    scenes: Path  # the dex.scenes artifact
    model: Path | None = None  # a dex train-seg model
    oracle_seg: bool = False  # store the ground-truth mask instead of a model's
    out: Path | None = None  # write here instead of rewriting --scenes in place
    seed: int = 0  # seed of the sub-cloud draws
    overwrite: bool = False  # replace an existing mask (or --out artifact)

    def __post_init__(self) -> None:
        if (self.model is None) == (not self.oracle_seg):
            raise ConfigError("pass either --model MODEL.zarr or --oracle-seg")
        if self.out is not None and self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


def run(cfg: SegmentConfig) -> Path:
    import numpy as np

    from stages.datasets.scenes import ModelSegmenter, add_functional_mask, oracle_mask, read_scenes

    scene = read_scenes(cfg.scenes)
    task = scene.meta["task"]
    valid, labels_gt = scene.load("valid"), scene.load("labels_gt")
    points = scene.load("points")
    model_art = None
    if cfg.oracle_seg:
        if np.any((labels_gt < 0) & valid):
            raise ConfigError(f"{cfg.scenes} has points without ground truth; --oracle-seg needs "
                              "simulated scenes; pass --model instead")
        mask = oracle_mask(labels_gt, valid)
        mask_meta = {"source": "oracle"}
    else:
        assert cfg.model is not None
        segmenter = ModelSegmenter(cfg.model, task, cfg.seed)
        model_art = segmenter.artifact
        mask = np.stack([segmenter.mask(task, points[k], valid[k], k) for k in range(len(points))])
        mask_meta = {"source": "model", "model": str(cfg.model),
                     "model_content_hash": model_art.header["content_hash"], "seed": cfg.seed}
    config = {"segment": cfg, "scene_stage": scene.header.get("stage"),
              "scene_config": scene.header.get("config")}
    art = add_functional_mask(scene, mask, mask_meta=mask_meta, config=config, model=model_art,
                              out=cfg.out, overwrite=cfg.overwrite)
    found = mask.sum(axis=1)
    text = (f"wrote {art.path}: functional_mask ({mask_meta['source']}) on {len(mask)} {task} "
            f"scenes, {int(found.min())}..{int(found.max())} functional points each")
    known = valid & (labels_gt >= 0)
    if not cfg.oracle_seg and known.any():
        truth = oracle_mask(labels_gt, known)
        inter, union = (mask & truth & known).sum(), ((mask | truth) & known).sum()
        text += f"; IoU against the ground truth {inter / max(union, 1):.4f}"
    typer.echo(text)
    return Path(art.path)


def cli(
    scenes: Annotated[Path, typer.Argument(help="dex.scenes artifact (rewritten in place unless --out).")],
    model: Annotated[Path | None, typer.Option(help="dex.model from dex train-seg.")] = None,
    oracle_seg: Annotated[bool, typer.Option("--oracle-seg", help="Store the ground-truth mask.")] = False,
    out: Annotated[Path | None, typer.Option(help="Write a new artifact here instead.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the sub-cloud draws.")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing mask or --out.")] = False,
) -> None:
    run(SegmentConfig(scenes, model, oracle_seg, out, seed, overwrite))
