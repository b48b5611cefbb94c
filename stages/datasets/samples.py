"""One labelled point-cloud sample of the segmentation or the pretraining dataset.

Sample ``i`` of a dataset depends on ``(task, kind, split, i, seed)`` alone: its generator is
``rng_for(task, kind, split, i, seed)`` and its instance is ``i mod N_INSTANCES[split]``, and
every piece of scene state it uses is set from that generator, so it is the same whichever
worker or shard draws it and whatever that worker drew before.

- ``seg`` (PointNet1's data, the paper's §Point Cloud Segmentation): the object placed at random
  (a share of placements in the 16x "big" area), its functional joint uniform over its whole
  range (varying degrees of task completion), the robot retracted; the initial camera aimed at
  the object and jittered; of its cloud (:func:`views.initial_cloud`) the points the net sees
  (:func:`views.seg_input_mask`: above the table), resampled to ``points`` points uniformly at
  random (without repeats when there are enough). Labels: 1 for the functional part, 0 for
  everything else (object body, anything else above the table).
- ``pretrain`` (the feature extractor's data, §Feature Extractor Pre-training): the same object
  states, the robot posed by :func:`views.robot_pose_near` (mostly palm near the goal point),
  the jittered RL camera; DexArt's observation cloud (crop, 512 points, multiplicative noise).
  Labels: ``PRETRAIN_CLASSES`` (functional part, object body, arm, hand).

Both keep the ground-truth ``PointLabel`` of every point as ``labels_gt``.

Example::

    spec = DataSpec("faucet", "seg", "train", n=100)
    view = SceneView("faucet", "train", spec.instance_of(7))
    sample = make_sample(view, spec, 7)      # {"points": (2048, 3) float32, "labels": ...}
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from stages.core.errors import ConfigError, UnknownNameError
from stages.core.seeding import rng_for
from stages.datasets.views import (
    PRETRAIN_CLASSES,
    SEG_CLASSES,
    SceneView,
    aim_initial_camera,
    initial_cloud,
    pretrain_labels,
    robot_pose_near,
    seg_input_mask,
    seg_labels,
)
from stages.sim.cameras import crop_box, rl_camera
from stages.sim.layout import check_task
from stages.sim.objects import check_split, instance_count
from stages.sim.pointcloud import CLOUD_POINTS, sample_cloud
from stages.sim.robots.kinematics import JOINT_NAMES
from stages.sim.world import RETRACTED_QPOS

log = logging.getLogger(__name__)

KINDS: tuple[str, ...] = ("seg", "pretrain")
SCHEMA_OF_KIND: dict[str, str] = {"seg": "dex.seg_data", "pretrain": "dex.pretrain_data"}
CLASSES_OF_KIND: dict[str, tuple[str, ...]] = {"seg": SEG_CLASSES, "pretrain": PRETRAIN_CLASSES}
DEFAULT_POINTS: dict[str, int] = {"seg": 2048, "pretrain": CLOUD_POINTS}
# The initial camera follows the object, so the segmentation net meets the 16x "big" placements
# too; the RL camera is fixed and sees little of an object placed far out.
DEFAULT_BIG_FRACTION: dict[str, float] = {"seg": 0.2, "pretrain": 0.0}


@dataclass(frozen=True)
class Field:
    """One per-sample array of a dataset: axis names (after ``sample``), dtype and shape."""

    dims: tuple[str, ...]
    dtype: str
    shape: tuple[int, ...]


@dataclass(frozen=True)
class DataSpec:
    """What a dataset holds; everything a sample depends on.

    Attributes:
        task: one of ``layout.TASKS``.
        kind: ``seg`` or ``pretrain``.
        split: which object instances: train or test.
        n: samples in the whole dataset (all shards together).
        seed: root seed.
        points: points per cloud; 0 takes the kind's default (``DEFAULT_POINTS``).
        big_fraction: share of placements drawn from the 16x "big" area; negative takes the
            kind's default (``DEFAULT_BIG_FRACTION``).
        objects: a folder of PartNet-Mobility objects instead of the generated ones (its
            content hash, not its path, goes into the dataset's meta).
    """

    task: str
    kind: str
    split: str
    n: int
    seed: int = 0
    points: int = 0  # 0: the kind's default
    big_fraction: float = -1.0  # negative: the kind's default
    objects: str | None = None  # a folder of objects; None: the generated families

    def __post_init__(self) -> None:
        check_task(self.task)
        check_split(self.split)
        if self.objects is not None:
            object.__setattr__(self, "objects", str(self.objects))
        if self.kind not in KINDS:
            raise UnknownNameError(f"unknown kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        if self.n < 1:
            raise ConfigError(f"--n must be at least 1, got {self.n}")
        if self.points == 0:
            object.__setattr__(self, "points", DEFAULT_POINTS[self.kind])
        if self.big_fraction < 0.0:
            object.__setattr__(self, "big_fraction", DEFAULT_BIG_FRACTION[self.kind])
        if self.points < 1:
            raise ConfigError(f"--points must be positive, got {self.points}")
        if self.big_fraction > 1.0:
            raise ConfigError(f"--big-fraction must be in [0, 1], got {self.big_fraction}")

    @cached_property
    def n_instances(self) -> int:
        return instance_count(self.split, None if self.objects is None else Path(self.objects))

    def instance_of(self, i: int) -> int:
        """The instance sample ``i`` shows: round robin over the split."""
        return i % self.n_instances

    def sample_rng(self, i: int) -> np.random.Generator:
        """The generator of sample ``i``: ``derive_seed(task, kind, split, i, seed)``."""
        return rng_for(self.task, self.kind, self.split, i, self.seed)

    def fields(self) -> dict[str, Field]:
        """The per-sample arrays of this kind."""
        p = self.points
        fields = {
            "points": Field(("point", "xyz"), "float32", (p, 3)),  # robot base frame
            "labels": Field(("point",), "int8", (p,)),  # CLASSES_OF_KIND[kind]
            "labels_gt": Field(("point",), "int8", (p,)),  # PointLabel
            "instance": Field((), "int32", ()),
            "functional_q": Field((), "float64", ()),  # functional joint position (rad or m)
            "progress": Field((), "float64", ()),  # task progress of functional_q
            "object_xyz": Field(("xyz",), "float64", (3,)),  # robot base frame
            "object_yaw": Field((), "float64", ()),
            "camera_pose": Field(("row", "col"), "float64", (4, 4)),  # T_robot_cam
            "visible_points": Field((), "int32", ()),  # points the net could see, before resampling
        }
        if self.kind == "pretrain":
            fields["robot_qpos"] = Field(("joint",), "float64", (len(JOINT_NAMES),))
            fields["goal_point"] = Field(("xyz",), "float64", (3,))  # robot base frame
        return fields


def make_sample(view: SceneView, spec: DataSpec, i: int) -> dict[str, np.ndarray]:
    """Sample ``i`` of ``spec``, drawn in ``view`` (which must show ``spec.instance_of(i)``)."""
    if view.key[:3] != (spec.task, spec.split, spec.instance_of(i)):
        raise ValueError(f"sample {i} needs instance {spec.instance_of(i)}, the view shows {view.key}")
    rng = spec.sample_rng(i)
    inst = view.instance
    world = view.world
    assert world.robot is not None
    big = bool(rng.random() < spec.big_fraction)
    xyz, yaw = inst.sample_placement(rng, big=big)
    q = float(rng.uniform(*inst.joint_range))
    world.place_object(xyz, yaw)
    world.set_functional_q(q)
    out: dict[str, np.ndarray] = {}
    if spec.kind == "seg":
        world.robot.reset_joints(RETRACTED_QPOS)
        camera = aim_initial_camera(spec.task, xyz, rng)
        seen, seen_gt = initial_cloud(view, camera, xyz)
        above = seg_input_mask(spec.task, seen)
        seen, seen_gt = seen[above], seen_gt[above]
        visible = len(seen)
        points, labels_gt = sample_cloud(seen, seen_gt, rng, n=spec.points, noise_std=0.0)
        labels = seg_labels(labels_gt)
    else:
        goal = world.goal_point()
        qpos = robot_pose_near(view, goal, rng)
        world.robot.reset_joints(qpos)
        camera = rl_camera(spec.task).jittered(rng)
        seen, seen_gt = view.render_fast(camera)
        box = crop_box(spec.task)
        visible = int(box.contains(seen).sum())
        points, labels_gt = sample_cloud(seen, seen_gt, rng, box=box, n=spec.points)
        labels = pretrain_labels(labels_gt)
        out["robot_qpos"] = qpos
        out["goal_point"] = goal
    if visible == 0:  # the summary counts these; training leaves them out
        log.debug("%s sample %d: the camera sees nothing the net would", spec.kind, i)
    out.update(
        points=points,
        labels=labels,
        labels_gt=labels_gt,
        instance=np.int32(inst.index),
        functional_q=np.float64(q),
        progress=np.float64(inst.progress(q)),
        object_xyz=np.asarray(xyz, dtype=np.float64),
        object_yaw=np.float64(yaw),
        camera_pose=camera.T_robot_cam.copy(),
        visible_points=np.int32(visible),
    )
    return out
