"""``dex.scenes`` artifacts: initial-camera captures of placed objects, and their functional mask.

A :class:`SceneCapture` is a labelled cloud and the camera that saw it, whatever produced it:
:func:`capture_sim_scene` renders one in simulation (object placed by ``placement_rng(task,
split, instance, seed)``, functional part at its start state, robot retracted, the initial
camera aimed at the object and jittered); a real depth image can be turned into one the same way
(``labels=None``). :func:`write_scenes` stores any list of them, padded to the largest cloud.

:func:`functional_mask` runs a segmentation net on a scene's points above the table
(:func:`views.seg_input_mask`) and :func:`add_functional_mask` rewrites the artifact with the
mask added, atomically.

Example::

    captures = capture_sim_scenes("laptop", "test", instances=[3], seeds=[0, 1])
    write_scenes("scene.zarr", captures, task="laptop", split="test", stage="capture-scene",
                 config={})
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stages.core.artifacts import Artifact, ArtifactWriter, read_artifact
from stages.core.errors import ConfigError, OutputExistsError
from stages.core.progress import progress
from stages.core.seeding import rng_for
from stages.datasets.views import SceneView, aim_initial_camera, initial_cloud, seg_input_mask
from stages.nets.pointnet import PointNetSeg, predict_points
from stages.sim.cameras import Camera
from stages.sim.layout import PointLabel
from stages.sim.scene import placement_rng
from stages.sim.world import RETRACTED_QPOS

log = logging.getLogger(__name__)

SCENES_SCHEMA = "dex.scenes"
UNKNOWN_LABEL = -1  # labels_gt of a capture without ground truth (a real depth image)


@dataclass(frozen=True)
class SceneCapture:
    """One initial-camera view of a placed object.

    Attributes:
        points: (M, 3) the cloud in the robot base frame.
        labels: (M,) PointLabel of each point, or None where there is no ground truth.
        camera: the camera that saw it (pose in the robot base frame, intrinsics).
        instance: object instance index within the split.
        seed: placement seed.
        object_xyz: object origin, robot base frame.
        object_yaw: object yaw, rad.
    """

    points: NDArray[np.float32]
    labels: NDArray[np.int8] | None
    camera: Camera
    instance: int
    seed: int
    object_xyz: NDArray[np.float64]
    object_yaw: float


def capture_sim_scene(view: SceneView, seed: int, big: bool = False) -> SceneCapture:
    """Place the view's instance for placement seed ``seed`` and capture the initial view.

    The draws follow ``stages.sim.scene.capture_demo_scene``: the placement, then the camera
    jitter, from ``placement_rng(task, split, instance, seed)``.
    """
    inst, world = view.instance, view.world
    assert world.robot is not None
    rng = placement_rng(view.task, view.split, view.index, seed)
    xyz, yaw = inst.sample_placement(rng, big=big)
    world.place_object(xyz, yaw)
    world.set_functional_q(inst.start_q)
    world.robot.reset_joints(RETRACTED_QPOS)
    camera = aim_initial_camera(view.task, xyz, rng)
    points, labels = initial_cloud(view, camera, xyz)
    return SceneCapture(points, labels, camera, view.index, seed, np.asarray(xyz, float), float(yaw))


def capture_sim_scenes(
    task: str, split: str, instances: Sequence[int], seeds: Sequence[int], big: bool = False,
    objects_dir: Path | None = None,
) -> list[SceneCapture]:
    """Every (instance, seed) capture, instance-major, one world per instance (of the objects
    in ``objects_dir`` when given)."""
    captures = []
    jobs = [(i, s) for i in instances for s in seeds]
    view: SceneView | None = None
    try:
        for instance, seed in progress(jobs, total=len(jobs), desc=f"capture {task}"):
            if view is None or view.index != instance:
                if view is not None:
                    view.close()
                view = SceneView(task, split, instance, objects_dir)
            captures.append(capture_sim_scene(view, seed, big=big))
    finally:
        if view is not None:
            view.close()
    return captures


def write_scenes(
    out: str | os.PathLike[str],
    captures: Sequence[SceneCapture],
    *,
    task: str,
    split: str,
    stage: str,
    config: Any,
    source: str = "sim",
    inputs: Sequence[Artifact] = (),
    overwrite: bool = False,
    meta: dict[str, Any] | None = None,
) -> Artifact:
    """Write captures as one ``dex.scenes`` artifact, clouds padded to the largest one."""
    if not captures:
        raise ConfigError("no scenes to write; pass at least one instance and one placement")
    n, width = len(captures), max(len(c.points) for c in captures)
    points = np.zeros((n, width, 3), np.float32)
    points_cam = np.zeros((n, width, 3), np.float32)
    valid = np.zeros((n, width), bool)
    labels = np.full((n, width), UNKNOWN_LABEL, np.int8)
    for k, c in enumerate(captures):
        m = len(c.points)
        points[k, :m] = c.points
        T = c.camera.T_cam_robot
        points_cam[k, :m] = c.points @ T[:3, :3].T + T[:3, 3]
        valid[k, :m] = True
        labels[k, :m] = UNKNOWN_LABEL if c.labels is None else c.labels
    with ArtifactWriter(out, schema=SCENES_SCHEMA, stage=stage, config=config, inputs=inputs,
                        overwrite=overwrite) as w:
        w.array("points", points, dims=("scene", "point", "xyz"))
        w.array("points_cam", points_cam, dims=("scene", "point", "xyz"))
        w.array("valid", valid, dims=("scene", "point"))
        w.array("labels_gt", labels, dims=("scene", "point"))
        w.array("camera_K", np.stack([c.camera.K for c in captures]), dims=("scene", "row", "col"))
        w.array("camera_pose", np.stack([c.camera.T_robot_cam for c in captures]),
                dims=("scene", "row", "col"))
        w.array("image_size", np.array([[c.camera.width, c.camera.height] for c in captures], np.int32),
                dims=("scene", "wh"))
        w.array("instance", np.array([c.instance for c in captures], np.int32), dims=("scene",))
        w.array("seed", np.array([c.seed for c in captures], np.int32), dims=("scene",))
        w.array("object_xyz", np.stack([c.object_xyz for c in captures]).astype(np.float64),
                dims=("scene", "xyz"))
        w.array("object_yaw", np.array([c.object_yaw for c in captures], np.float64), dims=("scene",))
        w.meta.update(
            task=task,
            split=split,
            source=source,
            frames={"points": "robot base", "points_cam": "camera optical (OpenCV)",
                    "camera_pose": "T_robot_cam", "object_xyz": "robot base"},
            labels_gt="PointLabel; -1 where unknown or padding",
            **(meta or {}),
        )
    return read_artifact(out, SCENES_SCHEMA)


def read_scenes(path: str | os.PathLike[str]) -> Artifact:
    """Open a ``dex.scenes`` artifact."""
    return read_artifact(path, SCENES_SCHEMA)


def functional_mask(
    net: PointNetSeg, task: str, points: ArrayLike, valid: ArrayLike, chunk: int, rng: np.random.Generator
) -> NDArray[np.bool_]:
    """The functional-part mask of one padded scene cloud: the net's verdict on the points it
    sees (valid, above the table), False elsewhere."""
    points = np.asarray(points, dtype=np.float32)
    seen = np.asarray(valid, dtype=bool) & seg_input_mask(task, points)
    mask = np.zeros(len(points), dtype=bool)
    mask[seen] = predict_points(net, points[seen], chunk, rng) == 1
    return mask


def oracle_mask(labels_gt: ArrayLike, valid: ArrayLike) -> NDArray[np.bool_]:
    """The ground-truth functional-part mask."""
    return (np.asarray(labels_gt) == PointLabel.FUNCTIONAL_PART) & np.asarray(valid, dtype=bool)


def add_functional_mask(
    scene: Artifact,
    mask: NDArray[np.bool_],
    *,
    mask_meta: dict[str, Any],
    config: Any,
    model: Artifact | None = None,
    out: str | os.PathLike[str] | None = None,
    overwrite: bool = False,
) -> Artifact:
    """Write ``scene`` with ``functional_mask`` (scene, point) added, in place or to ``out``.

    In place, the artifact is rebuilt under a temporary sibling and swapped in (the old one
    survives a crash); its inputs keep the scene's own and gain the model. Replacing a mask
    the scene already has in place, or an existing ``out``, needs ``overwrite``.
    """
    in_place = out is None
    if in_place and "functional_mask" in scene and not overwrite:
        raise OutputExistsError(f"{scene.path} already has a functional_mask; pass --overwrite to "
                                "replace it")
    if mask.shape != scene["valid"].shape:
        raise ValueError(f"mask {mask.shape} does not match the scene's points {scene['valid'].shape}")
    arrays = {name: (scene.load(name), tuple(arr.metadata.dimension_names or ()))
              for name, arr in scene.arrays() if name != "functional_mask"}
    target = scene.path if in_place else out
    inputs = [model] if model is not None else []
    with ArtifactWriter(target, schema=SCENES_SCHEMA, stage="segment", config=config,
                        inputs=inputs if in_place else [scene, *inputs],
                        overwrite=in_place or overwrite) as w:
        if in_place:
            w.inputs = [*scene.header.get("inputs", []), *w.inputs]
        for name, (data, dims) in arrays.items():
            w.array(name, data, dims=dims)
        w.array("functional_mask", mask, dims=("scene", "point"))
        w.meta.update(scene.meta)
        w.meta["functional_mask"] = mask_meta
    return read_scenes(target)


# ---- segmenters: what `dex segment` and the grasp prior (stages.grasping.prior) run -------

Segmenter = Callable[[str, NDArray[np.float32], NDArray[np.int8] | None, int], NDArray[np.bool_]]


class OracleSegmenter:
    """The ground-truth functional part (`dex segment --oracle-seg`)."""

    def __call__(self, task: str, points: NDArray[np.float32], labels: NDArray[np.int8] | None,
                 index: int) -> NDArray[np.bool_]:
        if labels is None:
            raise ConfigError("the oracle segmenter needs ground-truth labels (simulated "
                              "captures); pass a segmentation model instead")
        return oracle_mask(labels, np.ones(len(points), bool))


class ModelSegmenter:
    """A `dex train-seg` net (`dex segment --model`): scene ``index``'s sub-clouds are drawn
    from ``rng_for("segment", seed, index)``, so the stage and the chain give the same mask."""

    def __init__(self, model_path: str | os.PathLike[str], task: str, seed: int = 0) -> None:
        from stages.nets.artifact import read_model

        self.net, self.artifact = read_model(model_path, kind="seg")
        if self.artifact.meta["task"] != task:
            raise ConfigError(f"{model_path} segments {self.artifact.meta['task']} objects, not "
                              f"{task} ones; pass a {task} model")
        self.chunk = int(self.artifact.meta["points_per_cloud"])
        self.seed = seed

    def mask(self, task: str, points: NDArray[np.float32], valid: NDArray[np.bool_],
             index: int) -> NDArray[np.bool_]:
        """The functional-part mask of a padded cloud (False off ``valid``)."""
        return functional_mask(self.net, task, points, valid, self.chunk,
                               rng_for("segment", self.seed, index))

    def __call__(self, task: str, points: NDArray[np.float32], labels: NDArray[np.int8] | None,
                 index: int) -> NDArray[np.bool_]:
        return self.mask(task, points, np.ones(len(points), bool), index)
