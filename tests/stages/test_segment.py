"""`dex segment`: the functional mask from a model or the ground truth, added atomically."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stages.capture_scene import CaptureSceneConfig
from stages.capture_scene import run as capture
from stages.core.errors import ConfigError, OutputExistsError
from stages.datasets.scenes import read_scenes
from stages.datasets.views import seg_input_mask
from stages.gen_data import GenDataConfig
from stages.gen_data import run as gen_data
from stages.pretrain import PretrainConfig
from stages.pretrain import run as pretrain
from stages.segment import SegmentConfig, run
from stages.sim.layout import PointLabel
from stages.train_seg import TrainSegConfig
from stages.train_seg import run as train_seg

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("segment")
    train = gen_data(GenDataConfig(out=root / "train.zarr", task="laptop", kind="seg", n=20, points=256))
    val = gen_data(GenDataConfig(out=root / "val.zarr", task="laptop", kind="seg", split="test", n=4,
                                 points=256))
    model = train_seg(TrainSegConfig(train, val, root / "seg.zarr", epochs=3, train_points=128,
                                     threads=1, lr=3e-3, batch_size=4))
    scenes = capture(CaptureSceneConfig("laptop", root / "scenes.zarr", split="test", instances=[1, 2]))
    return root, model, scenes


def test_segment_in_place_with_a_model(setup, tmp_path):
    root, model, scenes = setup
    before = read_scenes(scenes)
    hash_before = before.header["content_hash"]
    run(SegmentConfig(scenes, model=model))
    after = read_scenes(scenes)
    mask = after.load("functional_mask")
    valid, points = after.load("valid"), after.load("points")
    assert mask.shape == valid.shape and mask.dtype == bool
    assert not np.any(mask & ~valid)
    assert not any(np.any(mask[k] & ~seg_input_mask("laptop", points[k])) for k in range(len(mask)))
    assert mask.sum() > 0
    for name in before.array_names():
        np.testing.assert_array_equal(after.load(name), before.load(name))
    assert after.meta["task"] == "laptop" and after.meta["functional_mask"]["source"] == "model"
    assert after.header["stage"] == "segment" and after.header["content_hash"] != hash_before
    assert model_input(after) == str(model)
    assert after.header["config"]["scene_stage"] == "capture-scene"
    assert not list(root.glob(".*"))  # no temporary siblings left
    # A second run needs --overwrite, and gives the same mask (seeded sub-clouds).
    with pytest.raises(OutputExistsError, match="--overwrite"):
        run(SegmentConfig(scenes, model=model))
    run(SegmentConfig(scenes, model=model, overwrite=True))
    np.testing.assert_array_equal(read_scenes(scenes).load("functional_mask"), mask)


def model_input(art) -> str:
    (found,) = [i["path"] for i in art.header["inputs"] if i["schema"] == "dex.model"]
    return found


def test_oracle_mask_to_a_new_artifact(setup, tmp_path):
    _, _, scenes = setup
    out = run(SegmentConfig(scenes, oracle_seg=True, out=tmp_path / "oracle.zarr"))
    art = read_scenes(out)
    labels, valid = art.load("labels_gt"), art.load("valid")
    np.testing.assert_array_equal(art.load("functional_mask"), (labels == PointLabel.FUNCTIONAL_PART) & valid)
    assert art.meta["functional_mask"] == {"source": "oracle"}
    assert [i["schema"] for i in art.header["inputs"]] == ["dex.scenes"]


def test_errors(setup, tmp_path):
    root, model, scenes = setup
    with pytest.raises(ConfigError, match="either --model"):
        SegmentConfig(scenes)
    with pytest.raises(ConfigError, match="either --model"):
        SegmentConfig(scenes, model=model, oracle_seg=True)
    faucet = capture(CaptureSceneConfig("faucet", tmp_path / "faucet.zarr", instances=[0]))
    with pytest.raises(ConfigError, match="pass a faucet model"):
        run(SegmentConfig(faucet, model=model))
    pre = gen_data(GenDataConfig(out=tmp_path / "pre.zarr", task="laptop", kind="pretrain", n=2))
    backbone = pretrain(PretrainConfig(pre, pre, tmp_path / "backbone.zarr", epochs=1, threads=1))
    with pytest.raises(ConfigError, match="expected a 'seg' one"):
        run(SegmentConfig(scenes, model=backbone))
