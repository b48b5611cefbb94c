"""Propose two-finger grasps on each scene's functional part (phase one, AnyGrasp's step).

Example:

    dex propose-grasps scene.zarr --out grasps.zarr
    dex propose-grasps scene.zarr --out grasps.zarr --proposer contact-graspnet --max-grasps 100

Reads a segmented `dex.scenes` artifact (`dex capture-scene`, then `dex segment`, which adds
`functional_mask`). For every scene, the chosen backend proposes grasps [R, t, w, score] on the
points of the functional part, checked against the whole cloud; they are sorted by score,
non-maximum suppressed (3 cm, 30 deg) and cut to --max-grasps. Backends: antipodal (default, a
geometric sampler), contact-graspnet (needs cgn-pytorch and
torch-geometric), anygrasp (needs the AnyGrasp SDK
and licence). Writes a `dex.grasps` artifact: `grasps` (scene, grasp, 17) in graspnetAPI's
layout, robot base frame, NaN-padded, and `count` (scene,). The same --seed gives the same grasps.
"""

from __future__ import annotations

import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from stages.core.artifacts import ArtifactWriter
from stages.core.errors import ConfigError, CorruptArtifactError, OutputExistsError
from stages.core.progress import progress
from stages.core.seeding import derive_seed
from stages.grasping.grasp_array import FIELD_NAMES, stack_grasps
from stages.grasping.proposers import (
    DEFAULT_CONTACTS,
    DEFAULT_PROPOSER,
    check_contacts,
    get_proposer,
    proposer_names,
    read_grasp_scenes,
)

log = logging.getLogger(__name__)


@dataclass
class ProposeGraspsConfig:
    scene: Path  # a segmented dex.scenes artifact
    out: Path  # the dex.grasps artifact to write
    proposer: str = DEFAULT_PROPOSER  # backend: antipodal, contact-graspnet or anygrasp
    max_grasps: int = 50  # most grasps kept per scene, after NMS
    contacts: int | None = None  # the antipodal proposer's first contacts (None: its default)
    seed: int = 0  # root seed; scene i uses a seed derived from (seed, i)
    overwrite: bool = False  # replace an existing output

    def __post_init__(self) -> None:
        check_contacts(self.proposer, self.contacts)
        if self.max_grasps < 1:
            raise ConfigError(f"--max-grasps must be at least 1, got {self.max_grasps}")
        if self.out.resolve() == self.scene.resolve():
            raise ConfigError("--out must differ from the scene artifact")
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


def run(cfg: ProposeGraspsConfig) -> Path:
    scene_art, scenes = read_grasp_scenes(cfg.scene)
    if not scenes:
        raise CorruptArtifactError(f"{cfg.scene} holds no scenes; re-create it with `dex capture-scene`")
    proposer = get_proposer(cfg.proposer, cfg.contacts)
    grasp_sets, seconds = [], []
    for i, scene in enumerate(progress(scenes, total=len(scenes), desc="propose-grasps")):
        start = time.perf_counter()
        grasp_sets.append(proposer.propose(scene, cfg.max_grasps, derive_seed(cfg.seed, i)))
        seconds.append(time.perf_counter() - start)
        log.info("scene %d: %d grasps in %.3f s", i, len(grasp_sets[-1]), seconds[-1])
    grasps, count = stack_grasps(grasp_sets)
    with ArtifactWriter(cfg.out, schema="dex.grasps", stage="propose-grasps", config=asdict(cfg),
                        inputs=[scene_art], overwrite=cfg.overwrite) as w:
        w.array("grasps", grasps, dims=("scene", "grasp", "field"))
        w.array("count", count, dims=("scene",))
        w.meta.update({
            "proposer": cfg.proposer,
            "seed": cfg.seed,
            "max_grasps": cfg.max_grasps,
            **({"contacts": cfg.contacts} if cfg.contacts is not None else {}),
            "frame": "robot base",
            "fields": list(FIELD_NAMES),
            "padding": "rows at and past count are NaN",
            **({"task": scene_art.meta["task"]} if "task" in scene_art.meta else {}),
        })
    typer.echo(
        f"wrote {cfg.out}: {int(count.sum())} grasps on {len(scenes)} scenes "
        f"({int(count.min())}-{int(count.max())} per scene, "
        f"{int((count == 0).sum())} without any), {cfg.proposer}, "
        f"{np.median(seconds):.2f} s per scene (median)"
    )
    return cfg.out


def cli(
    scene: Annotated[Path, typer.Argument(help="Segmented dex.scenes artifact.")],
    out: Annotated[Path, typer.Option(help="dex.grasps artifact to write.")],
    proposer: Annotated[str, typer.Option(help=f"Backend: {', '.join(proposer_names())}.")] = DEFAULT_PROPOSER,
    max_grasps: Annotated[int, typer.Option(help="Most grasps kept per scene.")] = 50,
    contacts: Annotated[int | None, typer.Option(help=f"First contacts the antipodal proposer samples on the functional part (default {DEFAULT_CONTACTS}; ours).")] = None,
    seed: Annotated[int, typer.Option(help="Root seed.")] = 0,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing output.")] = False,
) -> None:
    run(ProposeGraspsConfig(scene=scene, out=out, proposer=proposer, max_grasps=max_grasps,
                            contacts=contacts, seed=seed, overwrite=overwrite))
