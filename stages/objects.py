"""List the object instances of a task: their shape parameters, joints, goal points and placement.

Example:

    dex objects --task laptop
    dex objects --task faucet --split test --out data/faucet/objects.zarr
    dex objects --task toilet --objects ~/partnet/toilet        # PartNet-Mobility folders

Generates the procedural instances on first use (cached under $DEX_CACHE, default
~/.cache/dex) or reads a folder of PartNet-Mobility objects (--objects; docs/objects.md).
Prints a table of what was decided per object (for a folder: the functional part its labels
matched, the scale, up / front and whether a prepared URDF with convex pieces is used, the goal
point and the nominal placement), so a user can check before training; with --out also writes
a `dex.objects` catalogue (one row per instance: joint range, start and done states, goal point
in the functional link frame, nominal placement in the robot base frame; names and parameters
in its meta).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from stages.core.artifacts import ArtifactWriter
from stages.core.errors import OutputExistsError
from stages.sim.layout import TASKS, check_task
from stages.sim.objects import GENERATOR_VERSION, ObjectInstance, check_split, objects_identity


@dataclass
class ObjectsConfig:
    task: str  # one of laptop, faucet, bucket, toilet
    split: str = "train"  # train or test
    objects: Path | None = None  # a folder of PartNet-Mobility objects instead of generated ones
    out: Path | None = None  # write a dex.objects catalogue here
    overwrite: bool = False  # replace an existing catalogue

    def __post_init__(self) -> None:
        check_task(self.task)
        check_split(self.split)
        if self.out is not None and self.out.exists() and not self.overwrite:
            raise OutputExistsError(f"{self.out} exists; pass --overwrite to replace it")


def _table(task: str, split: str, instances: list[ObjectInstance]) -> Table:
    table = Table(title=f"{task} {split}: {len(instances)} instances")
    for column in ("#", "name", "functional part (joint)", "parameters", "joint range", "start→done",
                   "goal (link)", "nominal xyz (robot)"):
        table.add_column(column, overflow="fold")
    for inst in instances:
        params = "  ".join(f"{k}={v}" for k, v in inst.params.items())
        table.add_row(
            str(inst.index), inst.name, f"{inst.functional_link} ({inst.functional_joint})", params,
            f"{inst.joint_range[0]:.2f}…{inst.joint_range[1]:.2f}",
            f"{inst.start_q:.2f}→{inst.done_q:.2f}",
            " ".join(f"{v:+.3f}" for v in inst.goal_point_local),
            " ".join(f"{v:+.3f}" for v in inst.placement.nominal_xyz_robot),
        )
    return table


def write_catalogue(cfg: ObjectsConfig, instances: list[ObjectInstance]) -> Path:
    """Write the ``dex.objects`` artifact of ``instances`` to ``cfg.out``."""
    assert cfg.out is not None
    with ArtifactWriter(cfg.out, schema="dex.objects", stage="objects", config=asdict(cfg),
                        overwrite=cfg.overwrite) as w:
        w.array("index", np.array([i.index for i in instances], dtype=np.int32), dims=("instance",))
        w.array("joint_range", np.array([i.joint_range for i in instances]), dims=("instance", "bound"))
        w.array("start_q", np.array([i.start_q for i in instances]), dims=("instance",))
        w.array("done_q", np.array([i.done_q for i in instances]), dims=("instance",))
        w.array("goal_point_local", np.array([i.goal_point_local for i in instances]),
                dims=("instance", "xyz"))
        w.array("nominal_xyz_robot", np.array([i.placement.nominal_xyz_robot for i in instances]),
                dims=("instance", "xyz"))
        w.array("base_yaw_rad", np.array([i.placement.base_yaw_rad for i in instances]), dims=("instance",))
        w.array("fixed_base", np.array([i.fixed_base for i in instances]), dims=("instance",))
        w.array("joint_friction_nm", np.array([i.joint_friction_nm for i in instances]), dims=("instance",))
        w.array("scale", np.array([i.scale for i in instances]), dims=("instance",))
        w.meta.update({
            "task": cfg.task,
            "split": cfg.split,
            "source": instances[0].source,
            "objects": objects_identity(cfg.objects),
            "generator_version": GENERATOR_VERSION,
            "frames": {"goal_point_local": "functional link", "nominal_xyz_robot": "robot base"},
            "names": [i.name for i in instances],
            "functional_link": [i.functional_link for i in instances],
            "functional_joint": [i.functional_joint for i in instances],
            "progress_kind": [i.progress_kind for i in instances],
            "params": [i.params for i in instances],
        })
    return cfg.out


def run(cfg: ObjectsConfig, console: Console | None = None) -> Path:
    console = console or Console()
    from stages.sim.objects import list_instances

    instances = list_instances(cfg.task, cfg.split, objects_dir=cfg.objects)
    console.print(_table(cfg.task, cfg.split, instances))
    if cfg.out is None:
        where = cfg.objects if cfg.objects is not None else instances[0].folder.parent
        console.print(f"{len(instances)} {cfg.task} {cfg.split} instances in {where}")
        return where
    write_catalogue(cfg, instances)
    console.print(f"wrote {cfg.out}: {len(instances)} {cfg.task} {cfg.split} instances (dex.objects)")
    return cfg.out


def cli(
    task: Annotated[str, typer.Option(help=f"Task: {', '.join(TASKS)}.")],
    split: Annotated[str, typer.Option(help="train or test.")] = "train",
    objects: Annotated[Path | None, typer.Option(help="Folder of PartNet-Mobility objects.")] = None,
    out: Annotated[Path | None, typer.Option(help="Write a dex.objects catalogue (.zarr).")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace an existing catalogue.")] = False,
) -> None:
    run(ObjectsConfig(task=task, split=split, objects=objects, out=out, overwrite=overwrite))
