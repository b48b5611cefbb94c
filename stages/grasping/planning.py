"""Plan the grasp prior for many placements: the ``dex.inits`` artifact of `dex plan-inits`.

Placement ``k`` of a plan is instance ``instances[k % I]`` at placement seed
``first_seed + k // I`` (``I`` instances), captured by the initial camera exactly as
`dex capture-scene` captures it and planned by :class:`stages.grasping.prior.GraspPrior` with
scene index ``k``. So a placement depends on ``k`` alone: the rows are the same for any worker
count, and shards (``Shard(i, n).indices(N)``, as `dex gen-data` splits its samples) merge back
into the artifact one run writes.

Example::

    spec = PlanSpec("laptop", "train", n=40, instances=(0, 1, 2, 3))
    rows = plan_placements(spec, range(spec.n), workers=2)
    write_inits("inits.zarr", spec.identity(), rows.arrays, stage="plan-inits", config={},
                covered=(0, spec.n))
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from stages.core.artifacts import Artifact, read_artifact
from stages.core.errors import ConfigError
from stages.core.jsonable import to_jsonable
from stages.core.progress import progress
from stages.core.schemas import INITS
from stages.datasets.parallel import MAX_CHUNK, check_coverage, run_jobs
from stages.datasets.scenes import ModelSegmenter, OracleSegmenter
from stages.grasping.hand_map import HandType, RejectReason
from stages.grasping.prior import (
    STEPS,
    GraspPrior,
    PlannedGrasp,
    PriorSettings,
)
from stages.sim.layout import check_task
from stages.sim.objects import check_instances, instance_count, objects_identity
from stages.sim.tasks.inits import INIT_ARRAYS, write_inits_rows


@dataclass(frozen=True)
class PlanSpec:
    """Which placements a plan covers and how each is planned.

    Attributes:
        task, split: the objects.
        n: placements in the whole plan (all shards).
        instances: instance indices, cycled; empty: every instance of the split.
        first_seed: placement seed of the first round over the instances.
        big: place in the 16x workspace.
        model: a `dex train-seg` model; None: the ground-truth mask (oracle).
        prior: the steps' settings.
        objects: a folder of PartNet-Mobility objects; None: the generated families.
    """

    task: str
    split: str
    n: int
    instances: tuple[int, ...] = ()
    first_seed: int = 0
    big: bool = False
    model: Path | None = None
    prior: PriorSettings = field(default_factory=PriorSettings)
    objects: Path | None = None

    def __post_init__(self) -> None:
        check_task(self.task)
        check_instances(self.split, self.instances, self.objects)
        if self.n < 1:
            raise ConfigError(f"--n must be at least 1, got {self.n}")

    @property
    def instance_list(self) -> tuple[int, ...]:
        return self.instances or tuple(range(instance_count(self.split, self.objects)))

    def placement(self, k: int) -> tuple[int, int]:
        """(instance, placement seed) of placement ``k``."""
        inst = self.instance_list
        return inst[k % len(inst)], self.first_seed + k // len(inst)

    def identity(self) -> dict[str, Any]:
        """What two shards of one plan share (everything but the indices they cover). Files
        are named by content hash, so the record is the same in any checkout."""
        d = to_jsonable(self)
        d["model"] = None if self.model is None else read_artifact(self.model, "dex.model").header["content_hash"]
        d["prior"]["table_path"] = read_artifact(self.prior.table_path, "dex.hand_table").header["content_hash"]
        if d["prior"].get("contacts") is None:  # the proposer's default: as plans before it existed
            d["prior"].pop("contacts", None)
        d["objects"] = objects_identity(self.objects)
        return d


# ---- one worker ----------------------------------------------------------------------------

_STATE: dict[str, Any] = {}  # this process's view and prior, kept between jobs


def _prior_for(spec: PlanSpec) -> GraspPrior:
    key = ("prior", spec.task, spec.model, spec.prior)
    if _STATE.get("prior_key") != key:
        import torch

        torch.set_num_threads(1)
        segmenter = (OracleSegmenter() if spec.model is None
                     else ModelSegmenter(Path(spec.model), spec.task, spec.prior.seed))
        _STATE["prior"], _STATE["prior_key"] = GraspPrior(spec.task, spec.prior, segmenter), key
    return _STATE["prior"]


def _view_for(spec: PlanSpec, instance: int):
    from stages.datasets.views import SceneView

    key = (spec.task, spec.split, instance, spec.objects)
    view = _STATE.get("view")
    if view is None or view.key != key:
        close_worker()
        view = _STATE["view"] = SceneView(*key)
    return view


def close_worker() -> None:
    """Close this process's scene view."""
    view = _STATE.pop("view", None)
    if view is not None:
        view.close()


def plan_one(spec: PlanSpec, k: int) -> tuple[dict[str, Any], PlannedGrasp]:
    """Capture and plan placement ``k``: its row values and the plan."""
    from stages.datasets.scenes import capture_sim_scene

    instance, seed = spec.placement(k)
    view = _view_for(spec, instance)
    capture = capture_sim_scene(view, seed, big=spec.big)
    cam = capture.camera
    plan = _prior_for(spec).plan(capture.points, capture.labels, cam.T_robot_cam, cam.K,
                                 (cam.width, cam.height), index=k,
                                 goal_point=view.world.goal_point())
    row = {
        "placement": k, "instance": instance, "seed": seed, "object_xyz": capture.object_xyz,
        "object_yaw": capture.object_yaw, "palm_pose": plan.palm_pose,
        "grasp_qpos": plan.grasp_qpos, "pregrasp_qpos": plan.pregrasp_qpos,
        "mgp_qpos": plan.mgp_qpos, "mgpr_qpos": plan.mgpr_qpos, "hand_type": plan.hand_type,
        "valid": plan.valid,
    }
    return row, plan


def _plan_chunk(job: tuple[PlanSpec, list[int]]) -> list[tuple[dict[str, Any], PlannedGrasp]]:
    spec, indices = job
    return [plan_one(spec, k) for k in indices]


def _jobs(spec: PlanSpec, indices: Sequence[int], workers: int) -> list[tuple[PlanSpec, list[int]]]:
    """Chunks of placements of one instance (a worker builds a world per instance)."""
    by_instance: dict[int, list[int]] = {}
    for k in indices:
        by_instance.setdefault(spec.placement(k)[0], []).append(k)
    jobs = []
    for group in by_instance.values():
        size = max(1, min(MAX_CHUNK // 4, math.ceil(len(group) / workers)))
        jobs += [(spec, group[i : i + size]) for i in range(0, len(group), size)]
    return jobs


# ---- many placements -----------------------------------------------------------------------

@dataclass
class PlanRows:
    """Planned placements in index order: ``arrays`` (the artifact's rows) and the per-plan
    statistics that are not stored (timings vary run to run)."""

    arrays: dict[str, np.ndarray]
    reject_counts: np.ndarray  # (len(RejectReason),) over all placements
    arm_collisions: int  # reachable candidates passed over for the arm touching the scene, all placements
    grasp_counts: np.ndarray  # (n,) two-finger grasps proposed
    seconds: dict[str, np.ndarray]  # step -> (n,)


def plan_placements(spec: PlanSpec, indices: Sequence[int], workers: int = 1) -> PlanRows:
    """Plan placements ``indices`` of ``spec`` with ``workers`` processes (1: this one)."""
    if workers < 1:
        raise ConfigError(f"--workers must be at least 1, got {workers}")
    indices = list(indices)
    where = {k: i for i, k in enumerate(indices)}
    rows: list[dict[str, Any] | None] = [None] * len(indices)
    plans: list[PlannedGrasp | None] = [None] * len(indices)
    results = (item for chunk in run_jobs(_plan_chunk, _jobs(spec, indices, workers), workers,
                                          close=close_worker) for item in chunk)
    for row, plan in progress(results, total=len(indices), desc=f"plan-inits {spec.task}"):
        i = where[row["placement"]]
        rows[i], plans[i] = row, plan
    done = [r for r in rows if r is not None]
    arrays = {name: np.stack([np.asarray(r[name]) for r in done]) for name in INIT_ARRAYS}
    finished = [p for p in plans if p is not None]
    return PlanRows(
        arrays=arrays,
        reject_counts=np.sum([p.reject_counts for p in finished], axis=0).astype(np.int64),
        arm_collisions=int(sum(p.arm_collisions for p in finished)),
        grasp_counts=np.array([p.grasp_count for p in finished], np.int64),
        seconds={step: np.array([p.seconds[step] for p in finished]) for step in STEPS},
    )


def write_inits(out: str | os.PathLike[str], plan: dict[str, Any], arrays: dict[str, np.ndarray], *,
                stage: str, config: Any, covered: tuple[int, int], inputs: Sequence[Artifact] = (),
                reject_counts: np.ndarray | None = None, arm_collisions: int | None = None,
                overwrite: bool = False) -> Artifact:
    """Write planned rows as a ``dex.inits`` artifact.

    Args:
        plan: :meth:`PlanSpec.identity` of the plan.
        covered: the placement range ``[start, stop)`` the rows hold.
    """
    valid = np.asarray(arrays["valid"], bool)
    chosen_types = np.asarray(arrays["hand_type"])[valid].astype(np.intp)
    meta: dict[str, Any] = {
        "task": plan["task"], "split": plan["split"], "planner": "grasp-prior", "plan": plan,
        "objects": plan.get("objects"),
        "placement_range": list(covered), "n": plan["n"], "valid_count": int(valid.sum()),
        "hand_type_counts": np.bincount(chosen_types, minlength=len(HandType)).tolist(),
    }
    if reject_counts is not None:
        meta["reject_counts"] = {RejectReason(r).name.lower(): int(c) for r, c in enumerate(reject_counts)}
    if arm_collisions is not None:
        meta["arm_collisions"] = int(arm_collisions)
    return write_inits_rows(out, arrays, stage=stage, config=config, meta=meta, inputs=inputs,
                            overwrite=overwrite)


def merge_inits(shards: Sequence[str | os.PathLike[str]], out: str | os.PathLike[str], *,
                config: Any, overwrite: bool = False) -> Artifact:
    """Concatenate shards of one plan, in placement order, into the whole plan.

    Raises:
        ConfigError: the shards are of different plans, overlap, or leave placements out.
    """
    if not shards:
        raise ConfigError("--merge needs the shard artifacts to merge, e.g. shard*.zarr")
    arts = [read_artifact(s, INITS.name) for s in shards]
    for art in arts:
        if art.meta.get("planner") != "grasp-prior":
            raise ConfigError(f"{art.path} was not written by dex plan-inits; merge plan-inits shards")
    first = arts[0]
    for art in arts[1:]:
        if art.meta["plan"] != first.meta["plan"]:
            raise ConfigError(f"{art.path} is a shard of another plan than {first.path}; merge "
                              "shards of one plan (same task, split, n, seeds and settings)")
    n = int(first.meta["n"])
    order = check_coverage([(a.path, *a.meta["placement_range"]) for a in arts], n, "placements")
    ordered = [arts[i] for i in order]
    arrays = {name: np.concatenate([a.load(name) for a in ordered]) for name in INIT_ARRAYS}
    rejects = None
    if all("reject_counts" in a.meta for a in ordered):
        rejects = np.sum([list(a.meta["reject_counts"].values()) for a in ordered], axis=0)
    arm = None
    if all("arm_collisions" in a.meta for a in ordered):
        arm = sum(int(a.meta["arm_collisions"]) for a in ordered)
    return write_inits(out, first.meta["plan"], arrays, stage="plan-inits", config=config, covered=(0, n),
                       inputs=ordered, reject_counts=rejects, arm_collisions=arm, overwrite=overwrite)
