"""`dex map-grasps`: round trip on captured scenes, values checked, and its errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from stages.core.artifacts import ArtifactWriter, read_artifact
from stages.core.errors import ConfigError
from stages.grasping.collision import HandModel
from stages.grasping.grasp_array import GraspSet, grasp_rotation, stack_grasps
from stages.grasping.hand_map import (
    PAPER_HAND_TYPES,
    HandTable,
    RejectReason,
    canonical_grasp_frames,
    hand_shape_poses,
)
from stages.map_grasps import MapGraspsConfig, run
from stages.sim.cameras import table_top_z
from stages.sim.layout import PointLabel

torch.set_num_threads(1)

SCENE_ARRAYS = ("points", "points_cam", "valid", "labels_gt", "camera_K", "camera_pose", "image_size",
                "instance", "seed", "object_xyz", "object_yaw")


def write_scenes(path: Path, task: str, snapshots) -> Path:
    """A dex.scenes artifact of ``capture_demo_scene`` snapshots, padded."""
    n = max(len(s.initial_points) for s in snapshots)
    k = len(snapshots)
    points, valid = np.zeros((k, n, 3), np.float32), np.zeros((k, n), bool)
    labels = np.full((k, n), -1, np.int8)
    points_cam = np.zeros((k, n, 3), np.float32)
    for i, s in enumerate(snapshots):
        m = len(s.initial_points)
        points[i, :m], labels[i, :m], valid[i, :m] = s.initial_points, s.initial_labels, True
        T = s.initial_camera.T_cam_robot
        points_cam[i, :m] = s.initial_points @ T[:3, :3].T + T[:3, 3]
    arrays = {
        "points": (points, ("scene", "point", "xyz")),
        "points_cam": (points_cam, ("scene", "point", "xyz")),
        "valid": (valid, ("scene", "point")),
        "labels_gt": (labels, ("scene", "point")),
        "camera_K": (np.stack([s.initial_camera.K for s in snapshots]), ("scene", "row", "col")),
        "camera_pose": (np.stack([s.initial_camera.T_robot_cam for s in snapshots]), ("scene", "row", "col")),
        "image_size": (np.array([[s.initial_camera.width, s.initial_camera.height] for s in snapshots],
                                np.int32), ("scene", "wh")),
        "instance": (np.array([s.instance for s in snapshots], np.int32), ("scene",)),
        "seed": (np.array([s.seed for s in snapshots], np.int32), ("scene",)),
        "object_xyz": (np.stack([s.object_xyz for s in snapshots]), ("scene", "xyz")),
        "object_yaw": (np.array([s.object_yaw_rad for s in snapshots]), ("scene",)),
    }
    with ArtifactWriter(path, schema="dex.scenes", stage="capture-scene") as w:
        for name in SCENE_ARRAYS:
            w.array(name, *arrays[name])
        w.meta.update({"task": task, "split": "train"})
    return path


def functional_part_grasps(points, labels, camera_position, n: int, seed: int = 0) -> GraspSet:
    """Two-finger grasps on the ground-truth functional part: from the camera side, closing across
    the part's longest local extent, as wide as the part there plus 1 cm."""
    part = points[labels == PointLabel.FUNCTIONAL_PART].astype(np.float64)
    rng = np.random.default_rng(seed)
    poses, widths = [], []
    for c in part[rng.choice(len(part), size=min(n, len(part)), replace=False)]:
        near = part[np.linalg.norm(part - c, axis=1) < 0.03]
        centre = near.mean(0)
        _, axes = np.linalg.eigh(np.cov((near - centre).T))
        approach = centre - camera_position
        rot = grasp_rotation(approach, np.cross(approach, axes[:, 2]))
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rot, centre
        poses.append(pose)
        widths.append(min(np.ptp((near - centre) @ rot[:, 1]) + 0.01, 0.1))
    return GraspSet.from_poses(np.array(poses), width_m=np.array(widths), score=np.linspace(1.0, 0.5, len(poses)))


def write_grasps(path: Path, grasp_sets) -> Path:
    grasps, count = stack_grasps(grasp_sets)
    with ArtifactWriter(path, schema="dex.grasps", stage="propose-grasps") as w:
        w.array("grasps", grasps, dims=("scene", "grasp", "field"))
        w.array("count", count, dims=("scene",))
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    from stages.sim.scene import capture_demo_scene

    root = tmp_path_factory.mktemp("map")
    snapshots = [capture_demo_scene("faucet", "train", i, 0) for i in (0, 1)]
    scene = write_scenes(root / "scene.zarr", "faucet", snapshots)
    sets = [functional_part_grasps(s.initial_points, s.initial_labels, s.initial_camera.T_robot_cam[:3, 3],
                                   n=30 - 10 * i, seed=i) for i, s in enumerate(snapshots)]
    grasps = write_grasps(root / "grasps.zarr", sets)
    return root, scene, grasps, sets


@pytest.fixture(scope="module")
def mapped(inputs):
    root, scene, grasps, _ = inputs
    return run(MapGraspsConfig(grasps, scene, root / "dexgrasps.zarr"))


def test_round_trip_values(inputs, mapped):
    _, scene_path, _, sets = inputs
    art = read_artifact(mapped, "dex.dexgrasps")
    count, chosen = art.load("count"), art.load("chosen")
    reason, hand_type, source = art.load("reject_reason"), art.load("hand_type"), art.load("source_grasp")
    palm_pose, distance = art.load("palm_pose"), art.load("camera_distance_m")
    camera_pose = read_artifact(scene_path).load("camera_pose")
    assert count.tolist() == [4 * len(g) for g in sets] and palm_pose.shape[1] == count.max()
    assert art.meta["table_top_z_m"] == table_top_z("faucet")
    assert art.meta["reject_reasons"]["1"] == "hand_collision"
    for i, k in enumerate(count):
        real = slice(0, k)
        assert hand_type[i, real].tolist() == [0, 1, 2, 3] * (k // 4)
        assert source[i, real].tolist() == np.repeat(np.arange(k // 4), 4).tolist()
        assert np.all((reason[i, real] >= 0) & (reason[i, real] < len(RejectReason)))
        assert np.all(reason[i, k:] == -1) and np.all(hand_type[i, k:] == -1) and np.isnan(palm_pose[i, k:]).all()
        rot = palm_pose[i, real, :3, :3]
        np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-6)
        np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-6)
        np.testing.assert_allclose(distance[i, real], np.linalg.norm(
            palm_pose[i, real, :3, 3] - camera_pose[i, :3, 3], axis=1), rtol=1e-5)
        kept = np.flatnonzero(reason[i, real] == RejectReason.NONE)
        if len(kept):
            assert chosen[i] == kept[np.argmin(distance[i, kept])]
        else:
            assert chosen[i] == -1
    assert (chosen >= 0).any()
    # palm_pose is the canonical grasp frame composed with the table entry of its width bin.
    table = HandTable.read()
    g = sets[0]
    frames = canonical_grasp_frames(g.rotation, g.translation)
    b = table.bin_of(g.width_m[0] + 0.01)
    np.testing.assert_allclose(palm_pose[0, :4], frames[0] @ table.palm_in_gripper[b, list(PAPER_HAND_TYPES)], atol=1e-5)


def penetration(points: np.ndarray, shapes, poses: np.ndarray, margin: float) -> float:
    """How deep the deepest point lies inside any shape grown by ``margin`` (negative: clear)."""
    deepest = -np.inf
    for shape, pose in zip(shapes, poses, strict=True):
        local = (points - pose[:3, 3]) @ pose[:3, :3]
        half = np.array(shape.half_extents)
        if shape.kind == "box":  # grown with sharp corners, as the fcl check grows it
            depth = (margin - (np.abs(local) - half)).min(axis=1)
        else:
            z = np.clip(local[:, 2], -half[2], half[2])
            depth = half[0] + margin - np.linalg.norm(local - np.outer(z, [0.0, 0.0, 1.0]), axis=1)
        deepest = max(deepest, float(depth.max(initial=-np.inf)))
    return deepest


def test_verdicts_match_an_exact_check_of_the_cloud(inputs, mapped):
    """Kept hands have no cloud point inside their shapes; collision rejects have one."""
    _, scene_path, _, _ = inputs
    art, scenes = read_artifact(mapped), read_artifact(scene_path)
    points, valid = scenes.load("points"), scenes.load("valid")
    reason, count = art.load("reject_reason"), art.load("count")
    palm_pose, hand_qpos = art.load("palm_pose"), art.load("hand_qpos")
    model = HandModel()
    checked = {RejectReason.NONE: 0, RejectReason.HAND_COLLISION: 0}
    for i, k in enumerate(count):
        cloud = points[i][valid[i]].astype(np.float64)
        shapes = hand_shape_poses(model, palm_pose[i, :k], hand_qpos[i, :k])
        for c in np.flatnonzero(np.isin(reason[i, :k], list(checked))):
            near = cloud[np.linalg.norm(cloud - palm_pose[i, c, :3, 3], axis=1) < 0.3]
            depth = penetration(near, model.shapes, shapes[c], margin=0.003)
            # The check keeps one point per 4 mm voxel and makes each a 1 mm triangle.
            if reason[i, c] == RejectReason.NONE:
                assert depth < 0.002
            else:
                assert depth > -0.002
            checked[RejectReason(reason[i, c])] += 1
    assert checked[RejectReason.NONE] > 0 and checked[RejectReason.HAND_COLLISION] > 0


def test_errors(inputs, tmp_path):
    root, scene, grasps, _ = inputs
    # A scene of no known task has no known table height: ask for --table-z.
    other = tmp_path / "other.zarr"
    art = read_artifact(scene)
    with ArtifactWriter(other, schema="dex.scenes", stage="capture-scene") as w:
        for name in SCENE_ARRAYS:
            w.array(name, art.load(name), dims=tuple(art[name].metadata.dimension_names))
        w.meta["task"] = "box-handle"
    with pytest.raises(ConfigError, match="--table-z"):
        run(MapGraspsConfig(grasps, other, tmp_path / "out.zarr"))
    run(MapGraspsConfig(grasps, other, tmp_path / "out.zarr", table_z_m=0.0))
    single = write_grasps(tmp_path / "one.zarr", [GraspSet.empty()])
    with pytest.raises(ConfigError, match="scenes"):
        run(MapGraspsConfig(single, scene, tmp_path / "out2.zarr"))
    with pytest.raises(ConfigError, match="--margin"):
        MapGraspsConfig(grasps, scene, tmp_path / "out3.zarr", margin_m=-1.0)


def test_cli(inputs, tmp_path):
    import typer
    from typer.testing import CliRunner

    from stages import map_grasps

    root, scene, grasps, _ = inputs
    app = typer.Typer()
    app.command("map-grasps")(map_grasps.cli)
    out = tmp_path / "cli.zarr"
    result = CliRunner().invoke(app, [str(grasps), "--scene", str(scene), "--out", str(out),
                                      "--margin", "0.004", "--pregrasp-backoff", "0.06"])
    assert result.exit_code == 0, result.output
    assert "map+collide" in result.output and "hand_collision" in result.output
    config = read_artifact(out, "dex.dexgrasps").header["config"]
    assert config["margin_m"] == 0.004 and config["pregrasp_backoff_m"] == 0.06
