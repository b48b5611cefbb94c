"""Training loop: IoU, learning on an easy set, early stopping, exact resume from a checkpoint."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from stages.core.errors import ConfigError
from stages.nets.pointnet import PointNetSeg, SegNetConfig
from stages.nets.training import (
    PointSet,
    TrainSettings,
    class_weights,
    confusion,
    epoch_lr,
    evaluate,
    fit,
    iou_per_class,
    mean_iou,
)

torch.set_num_threads(1)

TINY = SegNetConfig("tiny", 2, (16, 16), (32,), (16,), center=True, input_scale=10.0)


def easy_set(n: int, seed: int) -> PointSet:
    """Clouds of two blobs; the upper blob is class 1 (like a lid above a base)."""
    rng = np.random.default_rng(seed)
    pts = rng.normal(0.0, 0.03, size=(n, 64, 3)).astype(np.float32)
    labels = (rng.random((n, 64)) < 0.3).astype(np.int64)
    pts[..., 2] += 0.15 * labels + rng.uniform(-0.1, 0.1, size=(n, 1))
    pts[..., :2] += rng.uniform(-0.2, 0.2, size=(n, 1, 2))
    return PointSet.from_arrays(pts, labels, content_hash=f"easy-{n}-{seed}")


def test_iou_from_confusion():
    pred = torch.tensor([0, 0, 1, 1, 1, 0])
    target = torch.tensor([0, 1, 1, 1, -1, 0])
    conf = confusion(pred, target, 2)
    assert conf.tolist() == [[2, 0], [1, 2]]
    np.testing.assert_allclose(iou_per_class(conf), [2 / 3, 2 / 3])
    iou = iou_per_class(np.array([[3, 0, 0], [0, 0, 0], [1, 0, 2]]))
    assert np.isnan(iou[1]) and mean_iou(iou) == pytest.approx((0.75 + 2 / 3) / 2)


def test_training_learns_the_easy_set():
    train, val = easy_set(48, 0), easy_set(16, 1)
    net = PointNetSeg(TINY)
    torch.manual_seed(123)
    before = evaluate(PointNetSeg(TINY), val)
    result = fit(net, train, val, TrainSettings(epochs=12, batch_size=8, lr=3e-3, threads=1, patience=12))
    after = evaluate(net, val)
    assert after[1] > 0.9 and after[1] > np.nan_to_num(before[1]) + 0.3
    assert result.best_epoch >= 1 and result.epochs_run == 12
    assert result.history["train_loss"][-1] < result.history["train_loss"][0]
    np.testing.assert_allclose(after, result.best_iou, atol=1e-9)  # the best epoch's weights


def test_early_stop_and_time_limit():
    train, val = easy_set(8, 0), easy_set(4, 1)
    lazy = fit(PointNetSeg(TINY), train, val, TrainSettings(epochs=50, lr=1e-9, patience=2, threads=1),
               monitor=lambda iou: 0.0)
    assert lazy.stopped == "patience" and lazy.epochs_run == 3 and lazy.best_epoch == 1
    timed = fit(PointNetSeg(TINY), train, val, TrainSettings(epochs=50, threads=1, time_limit_s=1e-6))
    assert timed.stopped == "time limit" and timed.epochs_run == 1


def test_resume_continues_exactly(tmp_path):
    train, val = easy_set(16, 0), easy_set(4, 1)
    settings = TrainSettings(epochs=4, batch_size=4, train_points=32, threads=1, patience=9,
                             lr_schedule="cosine", augment_scale=0.1, augment_yaw_deg=20.0)
    whole = fit(PointNetSeg(TINY), train, val, settings)
    ckpt = tmp_path / "run.ckpt"
    cut = fit(PointNetSeg(TINY), train, val, replace(settings, time_limit_s=1e-6), checkpoint=ckpt)
    assert cut.epochs_run == 1 and ckpt.exists()
    with pytest.raises(ConfigError, match="another run"):
        fit(PointNetSeg(TINY), train, easy_set(4, 2), settings, checkpoint=ckpt, resume=True)
    with pytest.raises(ConfigError, match="another run"):
        fit(PointNetSeg(TINY), train, val, replace(settings, epochs=5), checkpoint=ckpt, resume=True)
    resumed = fit(PointNetSeg(TINY), train, val, settings, checkpoint=ckpt, resume=True)
    assert resumed.epochs_run == 4
    np.testing.assert_allclose(resumed.history["train_loss"], whole.history["train_loss"], rtol=1e-6)
    for k, v in whole.state.items():
        torch.testing.assert_close(resumed.state[k], v)


def test_schedule_and_class_weights():
    cosine = TrainSettings(epochs=4, lr=1.0, lr_schedule="cosine")
    assert [epoch_lr(cosine, e) for e in range(4)] == pytest.approx([1.0, 0.8536, 0.5, 0.1464], abs=1e-4)
    assert epoch_lr(TrainSettings(lr=0.1), 7) == 0.1
    data = PointSet.from_arrays(np.zeros((1, 5, 3)), np.array([[0, 0, 0, 1, -1]]))
    w = class_weights(data, 3)
    assert w[2] == 0 and w[1] / w[0] == pytest.approx(np.sqrt(3)) and w[:2].mean() == pytest.approx(1.0)


def test_settings_errors():
    with pytest.raises(ConfigError, match="--epochs"):
        TrainSettings(epochs=0)
    with pytest.raises(ConfigError, match="--lr"):
        TrainSettings(lr=0.0)
    with pytest.raises(ConfigError, match="expected one of constant, cosine"):
        TrainSettings(lr_schedule="step")
