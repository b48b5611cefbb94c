"""Map two-finger grasps to dexterous Allegro grasps, drop the colliding ones, choose one per scene.

Example:

    dex map-grasps grasps.zarr --scene scene.zarr --out dexgrasps.zarr
    dex map-grasps grasps.zarr --scene scene.zarr --out dexgrasps.zarr --table data/hand_table.zarr

Reads a `dex.grasps` artifact (`dex propose-grasps`) and the `dex.scenes` artifact it was proposed
on. Each two-finger grasp [R, t, w] becomes dexterous grasps G = [R, t, B], one per hand type of
`--hand-types` (the paper's four by default: power wrap, pinch, tripod, hook; front_pinch and back_hook are ours):
palm_pose = grasp pose @ palm_in_gripper and B = hand_qpos of the table's bin nearest w +
`--width-clearance`. Each one's pre-grasp is the hand shaped for a part `--pregrasp-opening` wider,
backed off `--pregrasp-backoff` along the approach. Then, per candidate, the first failing check
gives its `reject_reason`: 4 no fitted hand shape for the width, 3 palm out of the arm's reach, 2
hand below the table top, 1 hand touches the scene's whole initial cloud (python-fcl, with
`--margin`), 5 the pre-grasp does; 0 kept. The kept candidate whose palm is closest to the initial
camera is `chosen` (-1 if none).

Writes a `dex.dexgrasps` artifact: per scene and candidate (padded to T hand types x the most
grasps of any scene; padding rows have hand_type, source_grasp and reject_reason -1 and NaN poses),
`palm_pose` (the palm_center frame, robot base frame), `hand_qpos`, `hand_type`,
`source_grasp`, `reject_reason`, `camera_distance_m`, `count`, `chosen`, and the pre-grasp's
`pregrasp_palm_pose` and `pregrasp_hand_qpos`. Prints the reject counts and the time per scene.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import numpy as np
import typer

from stages.core.errors import ConfigError, OutputExistsError, check_finite_fields
from stages.grasping.hand_map import DEFAULT_HAND_TYPES, DEFAULT_TABLE_PATH

if TYPE_CHECKING:
    from stages.grasping.prior import MapSettings


@dataclass
class MapGraspsConfig:
    grasps: Path  # the dex.grasps artifact
    scene: Path  # the dex.scenes artifact the grasps were proposed on
    out: Path  # the dex.dexgrasps artifact to write
    table: Path = DEFAULT_TABLE_PATH  # the dex.hand_table artifact
    margin_m: float = 0.003  # safety margin around every hand collision shape
    voxel_m: float = 0.004  # the cloud's voxel size for the collision check
    width_clearance_m: float = 0.01  # added to the grasp width: fingertips start off the part
    pregrasp_opening_m: float = 0.03  # the pre-grasp hand is shaped for a part this much wider
    pregrasp_backoff_m: float = 0.05  # the pre-grasp palm stands this far back along the approach
    table_clearance_m: float = 0.005  # the hand keeps this far above the table top
    table_z_m: float | None = None  # table top height, robot base frame; None: from the task
    hand_types: str = DEFAULT_HAND_TYPES  # each two-finger grasp's hand types (the paper's four)
    overwrite: bool = False  # replace an existing artifact

    def __post_init__(self) -> None:
        check_finite_fields(self)
        for name in ("margin_m", "voxel_m", "width_clearance_m", "pregrasp_opening_m",
                     "pregrasp_backoff_m", "table_clearance_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"--{name[:-2].replace('_', '-')} must be >= 0, got {getattr(self, name)}")
        self.settings()  # checks the hand types
        if self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")

    def settings(self) -> MapSettings:
        from stages.grasping.hand_map import SelectionConfig, split_hand_types
        from stages.grasping.prior import MapSettings

        return MapSettings(self.width_clearance_m, self.pregrasp_opening_m, self.pregrasp_backoff_m,
                           SelectionConfig(self.margin_m, self.voxel_m, self.table_clearance_m),
                           split_hand_types(self.hand_types))


def _table_top_z(cfg: MapGraspsConfig, task: str | None) -> float:
    from stages.sim.cameras import table_top_z
    from stages.sim.layout import TASKS

    if cfg.table_z_m is not None:
        return cfg.table_z_m
    if task not in TASKS:
        raise ConfigError(f"{cfg.scene} is of task {task!r}, whose table height is unknown; "
                          f"pass --table-z (one of the tasks {', '.join(TASKS)} sets it)")
    return table_top_z(task)


def run(cfg: MapGraspsConfig) -> Path:
    import torch

    from stages.core.artifacts import ArtifactWriter, read_artifact
    from stages.grasping.collision import HandModel
    from stages.grasping.grasp_array import read_grasps
    from stages.grasping.hand_map import HandTable, HandType, RejectReason
    from stages.grasping.prior import map_scene

    torch.set_num_threads(1)  # small batched FK: threads cost more than they give
    scenes = read_artifact(cfg.scene, "dex.scenes")
    grasps_art = read_artifact(cfg.grasps, "dex.grasps")
    grasp_sets = read_grasps(cfg.grasps)
    points, valid, camera_pose = scenes.load("points"), scenes.load("valid"), scenes.load("camera_pose")
    if len(grasp_sets) != len(points):
        raise ConfigError(f"{cfg.grasps} has {len(grasp_sets)} scenes but {cfg.scene} has "
                          f"{len(points)}; pass the scene artifact the grasps were proposed on")
    table_z = _table_top_z(cfg, scenes.meta.get("task"))
    table = HandTable.read(cfg.table)
    model = HandModel()
    settings = cfg.settings()
    n_types = len(settings.hand_types)
    n_scenes = len(points)
    width = n_types * max(1, max(len(g) for g in grasp_sets))
    palm_pose = np.full((n_scenes, width, 4, 4), np.nan)
    pregrasp_palm_pose = np.full((n_scenes, width, 4, 4), np.nan)
    hand_qpos = np.full((n_scenes, width, 16), np.nan, np.float32)
    pregrasp_hand_qpos = np.full((n_scenes, width, 16), np.nan, np.float32)
    hand_type = np.full((n_scenes, width), -1, np.int8)
    source_grasp = np.full((n_scenes, width), -1, np.int32)
    reject_reason = np.full((n_scenes, width), -1, np.int8)
    camera_distance = np.full((n_scenes, width), np.nan, np.float32)
    count = np.zeros(n_scenes, np.int32)
    chosen = np.full(n_scenes, -1, np.int32)
    seconds = np.zeros(n_scenes)
    for i, grasps in enumerate(grasp_sets):
        start = time.perf_counter()
        candidates, verdict = map_scene(grasps, points[i][valid[i]], camera_pose[i, :3, 3],
                                        table_z, table, model, settings)
        seconds[i] = time.perf_counter() - start
        k = len(candidates)
        count[i], chosen[i] = k, verdict.chosen
        palm_pose[i, :k], hand_qpos[i, :k] = candidates.palm_pose, candidates.hand_qpos
        pregrasp_palm_pose[i, :k] = candidates.pregrasp_palm_pose
        pregrasp_hand_qpos[i, :k] = candidates.pregrasp_hand_qpos
        hand_type[i, :k], source_grasp[i, :k] = candidates.hand_type, candidates.source_grasp
        reject_reason[i, :k], camera_distance[i, :k] = verdict.reject_reason, verdict.camera_distance_m

    with ArtifactWriter(cfg.out, schema="dex.dexgrasps", stage="map-grasps", config=cfg,
                        inputs=[grasps_art, scenes, read_artifact(cfg.table, "dex.hand_table")],
                        overwrite=cfg.overwrite) as w:
        sc = ("scene", "candidate")
        w.array("palm_pose", palm_pose, dims=(*sc, "row", "col"))
        w.array("hand_qpos", hand_qpos, dims=(*sc, "joint"))
        w.array("hand_type", hand_type, dims=sc)
        w.array("source_grasp", source_grasp, dims=sc)
        w.array("reject_reason", reject_reason, dims=sc)
        w.array("camera_distance_m", camera_distance, dims=sc)
        w.array("count", count, dims=("scene",))
        w.array("chosen", chosen, dims=("scene",))
        w.array("pregrasp_palm_pose", pregrasp_palm_pose, dims=(*sc, "row", "col"))
        w.array("pregrasp_hand_qpos", pregrasp_hand_qpos, dims=(*sc, "joint"))
        w.meta.update({
            "task": scenes.meta.get("task"),
            "split": scenes.meta.get("split"),
            "palm_frame": "palm_center",
            "hand_types": [t.name.lower() for t in HandType],
            "reject_reasons": {int(r): r.name.lower() for r in RejectReason},
            "table_top_z_m": table_z,
        })
        w.provenance["seconds_per_scene"] = seconds.tolist()

    real = reject_reason[reject_reason >= 0]
    tally = np.bincount(real, minlength=len(RejectReason))
    typer.echo(
        f"wrote {cfg.out}: {n_scenes} scenes, {int(count.sum())} dexterous grasps from "
        f"{sum(len(g) for g in grasp_sets)} two-finger grasps; chosen in "
        f"{int((chosen >= 0).sum())}/{n_scenes} scenes; rejected: "
        + ", ".join(f"{r.name.lower()} {int(tally[r])}" for r in RejectReason if r != RejectReason.NONE)
        + f"; map+collide {np.median(seconds):.3f} s per scene (median, max {seconds.max():.3f} s)"
    )
    return cfg.out


def cli(
    grasps: Annotated[Path, typer.Argument(help="dex.grasps artifact (dex propose-grasps).")],
    scene: Annotated[Path, typer.Option(help="dex.scenes artifact the grasps were proposed on.")],
    out: Annotated[Path, typer.Option(help="dex.dexgrasps artifact to write.")],
    table: Annotated[Path, typer.Option(help="dex.hand_table artifact.")] = DEFAULT_TABLE_PATH,
    margin: Annotated[float, typer.Option(help="Safety margin around the hand, metres.")] = 0.003,
    voxel: Annotated[float, typer.Option(help="Cloud voxel size for the check, metres.")] = 0.004,
    width_clearance: Annotated[float, typer.Option(help="Added to each grasp width, metres.")] = 0.01,
    pregrasp_opening: Annotated[float, typer.Option(help="Pre-grasp hand opened by, metres.")] = 0.03,
    pregrasp_backoff: Annotated[float, typer.Option(help="Pre-grasp backed off by, metres.")] = 0.05,
    table_clearance: Annotated[float, typer.Option(help="Hand above table top by, metres.")] = 0.005,
    table_z: Annotated[float | None, typer.Option(help="Table top z (default: from the task).")] = None,
    hand_types: Annotated[str, typer.Option(help="Comma-separated hand types each grasp maps to: the paper's four (default), or with front_pinch or back_hook (ours).")] = DEFAULT_HAND_TYPES,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing artifact.")] = False,
) -> None:
    run(MapGraspsConfig(grasps, scene, out, table, margin, voxel, width_clearance, pregrasp_opening,
                        pregrasp_backoff, table_clearance, table_z, hand_types, overwrite))
