"""`dex capture-scene`: the dex.scenes schema, frames, placement, padding, errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stages.capture_scene import CaptureSceneConfig, run
from stages.core.errors import ConfigError, OutputExistsError, UnknownNameError
from stages.datasets.scenes import SceneCapture, read_scenes, write_scenes
from stages.sim.cameras import object_crop_box
from stages.sim.layout import PointLabel
from stages.sim.objects import get_instance
from stages.sim.scene import placement_rng

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    out = tmp_path_factory.mktemp("capture") / "scene.zarr"
    run(CaptureSceneConfig("laptop", out, split="test", instances=[3, 5], seed=7, n=2))
    return read_scenes(out)


def test_scene_artifact(scenes):
    assert scenes.meta["task"] == "laptop" and scenes.meta["split"] == "test"
    assert scenes.load("instance").tolist() == [3, 3, 5, 5]
    assert scenes.load("seed").tolist() == [7, 8, 7, 8]
    valid = scenes.load("valid")
    points, labels = scenes.load("points"), scenes.load("labels_gt")
    assert points.shape[:2] == valid.shape == labels.shape
    assert valid.sum(1).max() == valid.shape[1]  # padded to the largest cloud
    assert np.all(points[~valid] == 0) and np.all(labels[~valid] == -1)
    for k in range(4):
        kept = set(np.unique(labels[k][valid[k]]))
        assert {PointLabel.BACKGROUND, PointLabel.OBJECT_BODY, PointLabel.FUNCTIONAL_PART} <= kept
        assert PointLabel.HAND not in kept  # the robot is retracted
    assert scenes.load("image_size").tolist() == [[320, 240]] * 4


def test_placement_and_frames(scenes):
    xyz, yaw = scenes.load("object_xyz"), scenes.load("object_yaw")
    inst = get_instance("laptop", "test", 5)
    want_xyz, want_yaw = inst.sample_placement(placement_rng("laptop", "test", 5, 8))
    np.testing.assert_allclose(xyz[3], want_xyz)
    assert yaw[3] == pytest.approx(want_yaw)
    T, K = scenes.load("camera_pose"), scenes.load("camera_K")
    pts, cam, valid = scenes.load("points"), scenes.load("points_cam"), scenes.load("valid")
    for k in range(4):
        p, c = pts[k][valid[k]], cam[k][valid[k]]
        np.testing.assert_allclose(c @ T[k][:3, :3].T + T[k][:3, 3], p, atol=1e-4)
        assert np.all(c[:, 2] > 0)
        uv = (c[:, :2] / c[:, 2:]) @ K[k][:2, :2].T + K[k][:2, 2]
        assert np.all((uv > -1) & (uv < [321, 241]))
        assert np.all(object_crop_box("laptop", xyz[k]).contains(p))


def test_same_seed_same_scene(tmp_path, scenes):
    out = run(CaptureSceneConfig("laptop", tmp_path / "again.zarr", split="test", instances=[5], seed=8))
    again = read_scenes(out)
    n = int(again.load("valid")[0].sum())
    np.testing.assert_array_equal(again.load("points")[0, :n], scenes.load("points")[3, :n])


def test_writer_takes_any_cloud_and_camera(tmp_path, scenes):
    from stages.sim.cameras import initial_camera

    cam = initial_camera("laptop")
    real = SceneCapture(np.random.default_rng(0).normal(0.5, 0.05, (10, 3)).astype(np.float32), None,
                        cam, 0, 0, np.array([0.5, 0.0, 0.0]), 0.0)
    art = write_scenes(tmp_path / "real.zarr", [real], task="laptop", split="test", stage="test",
                       config={}, source="depth")
    assert art.meta["source"] == "depth"
    assert np.all(art.load("labels_gt") == -1)
    np.testing.assert_allclose(art.load("camera_pose")[0], cam.T_robot_cam)


def test_errors(tmp_path):
    with pytest.raises(ConfigError, match="expected 0 to 11"):
        CaptureSceneConfig("laptop", tmp_path / "x.zarr", split="test", instances=[12])
    with pytest.raises(UnknownNameError, match="unknown task"):
        CaptureSceneConfig("lapt0p", tmp_path / "x.zarr")
    with pytest.raises(ConfigError, match="--n"):
        CaptureSceneConfig("laptop", tmp_path / "x.zarr", n=0)
    (tmp_path / "x.zarr").mkdir()
    with pytest.raises(OutputExistsError):
        CaptureSceneConfig("laptop", tmp_path / "x.zarr")
