"""`dex train-seg`: a tiny run learns, writes a dex.model that reads back; errors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stages.core.errors import ConfigError, OutputExistsError, SchemaMismatchError, UnknownNameError
from stages.datasets.store import read_dataset
from stages.gen_data import GenDataConfig
from stages.gen_data import run as gen_data
from stages.nets.artifact import read_model
from stages.nets.pointnet import PointNetSeg
from stages.nets.training import checkpoint_path, evaluate, point_subsets
from stages.train_seg import TrainSegConfig, run

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("seg")
    train = gen_data(GenDataConfig(out=root / "train.zarr", task="laptop", kind="seg", n=40, points=256))
    val = gen_data(GenDataConfig(out=root / "val.zarr", task="laptop", kind="seg", split="test", n=12,
                                 points=256))
    pre = gen_data(GenDataConfig(out=root / "pre.zarr", task="laptop", kind="pretrain", n=2))
    return root, train, val, pre


def test_train_seg_round_trip(data, tmp_path):
    _, train, val, _ = data
    out = run(TrainSegConfig(train, val, tmp_path / "m.zarr", epochs=6, train_points=128, threads=1,
                             lr=3e-3, batch_size=8))
    net, art = read_model(out, kind="seg")
    assert art.meta["task"] == "laptop" and art.meta["classes"] == ["non_functional", "functional_part"]
    assert art.meta["points_per_cloud"] == 128
    assert [i["path"] for i in art.header["inputs"]] == [str(train), str(val)]
    hist = art.load("history/val_iou")
    assert hist.shape == (art.meta["training"]["epochs_run"], 2)
    assert art.load("history/train_loss")[-1] < art.load("history/train_loss")[0]
    # The stored IoU is the reloaded net's, and it beats an untrained net's.
    v = read_dataset(val)
    val_set = point_subsets(v.load("points"), v.load("labels"), 128)
    iou = evaluate(net, val_set)
    assert iou[1] == pytest.approx(art.meta["metrics"]["val_iou"]["functional_part"], abs=1e-4)
    torch.manual_seed(0)
    untrained = np.nan_to_num(evaluate(PointNetSeg(net.cfg), val_set))
    assert iou[1] > 0.6 and iou[1] > untrained[1] + 0.1
    assert not checkpoint_path(out).exists()


def test_errors(data, tmp_path):
    _, train, val, pre = data
    with pytest.raises(SchemaMismatchError, match="dex.pretrain_data"):
        run(TrainSegConfig(pre, val, tmp_path / "a.zarr", epochs=1, threads=1))
    with pytest.raises(UnknownNameError, match="architecture"):
        run(TrainSegConfig(train, val, tmp_path / "b.zarr", arch="pointnet++", epochs=1, threads=1))
    other = gen_data(GenDataConfig(out=tmp_path / "faucet.zarr", task="faucet", kind="seg", split="test",
                                   n=2, points=64))
    with pytest.raises(ConfigError, match="same task"):
        run(TrainSegConfig(train, other, tmp_path / "c.zarr", epochs=1, threads=1))
    with pytest.raises(ConfigError, match="--epochs"):
        TrainSegConfig(train, val, tmp_path / "d.zarr", epochs=0)
    (tmp_path / "e.zarr").mkdir()
    with pytest.raises(OutputExistsError):
        TrainSegConfig(train, val, tmp_path / "e.zarr")
