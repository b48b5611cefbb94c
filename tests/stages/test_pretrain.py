"""`dex pretrain`: a tiny 4-class run whose backbone loads into the PPO extractor."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from stages.core.errors import ConfigError, SchemaMismatchError
from stages.datasets.store import read_dataset
from stages.gen_data import GenDataConfig
from stages.gen_data import run as gen_data
from stages.nets.artifact import read_model
from stages.nets.extractors import PointCloudStateExtractor
from stages.nets.pointnet import PointNetSeg
from stages.nets.training import PointSet, evaluate, mean_iou
from stages.pretrain import PretrainConfig, run

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("pretrain")
    train = gen_data(GenDataConfig(out=root / "train.zarr", task="laptop", kind="pretrain", n=40))
    val = gen_data(GenDataConfig(out=root / "val.zarr", task="laptop", kind="pretrain", split="test", n=12))
    return train, val


def test_pretrain_learns_and_loads_into_the_extractor(data, tmp_path):
    train, val = data
    out = run(PretrainConfig(train, val, tmp_path / "backbone.zarr", epochs=8, threads=1, lr=3e-3,
                             batch_size=8))
    net, art = read_model(out, kind="pretrain")
    assert art.meta["arch"]["name"] == "smallpn" and art.meta["arch"]["backbone"] == [64, 256]
    assert art.meta["classes"] == ["functional_part", "object_body", "arm", "hand"]
    v = read_dataset(val)
    val_set = PointSet.from_arrays(v.load("points"), v.load("labels"))
    torch.manual_seed(0)
    untrained = mean_iou(evaluate(PointNetSeg(net.cfg), val_set))
    trained = mean_iou(evaluate(net, val_set))
    assert trained == pytest.approx(art.meta["metrics"]["mean_iou"], abs=1e-4)
    assert trained > untrained + 0.15

    space = gym.spaces.Dict({
        "points": gym.spaces.Box(-2.0, 2.0, (512, 3), np.float32),
        "state": gym.spaces.Box(-10.0, 10.0, (32,), np.float32),
    })
    ex = PointCloudStateExtractor(space, backbone=out)
    clouds = torch.from_numpy(v.load("points")[:4])
    obs = {"points": clouds, "state": torch.zeros(4, 32)}
    with torch.no_grad():
        expected = net.backbone(clouds * net.cfg.input_scale).max(dim=1).values
        torch.testing.assert_close(ex(obs)[:, :256], expected, atol=1e-5, rtol=1e-5)
        fresh = PointCloudStateExtractor(space)(obs)[:, :256]
    assert not torch.allclose(fresh, ex(obs)[:, :256])


def test_errors(data, tmp_path):
    train, val = data
    seg = gen_data(GenDataConfig(out=tmp_path / "seg.zarr", task="laptop", kind="seg", n=2, points=64))
    with pytest.raises(SchemaMismatchError, match="dex gen-data --kind pretrain"):
        run(PretrainConfig(seg, val, tmp_path / "a.zarr", epochs=1, threads=1))
    with pytest.raises(ConfigError, match="--lr"):
        PretrainConfig(train, val, tmp_path / "b.zarr", lr=-1.0)
