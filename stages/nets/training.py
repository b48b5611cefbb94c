"""Train a per-point segmentation net on a dataset artifact, validated on held-out instances.

Used by ``dex train-seg`` (functional part vs the rest, PointNet1) and ``dex pretrain``
(functional part, object body, arm, hand; the PPO point branch). Adam, cross entropy (points of
no class are skipped), minibatches of whole clouds; after every epoch the per-class IoU on the
validation set, a checkpoint, and early stopping when the monitored IoU has not improved for
``patience`` epochs. The best epoch's weights are kept.

Every random draw is seeded: the initial weights by ``derive_seed(stage, seed)``, each epoch's
shuffle and point subsets by ``rng_for(stage, seed, epoch)``, so a run resumed from its
checkpoint continues exactly as the uninterrupted run would.

Example::

    result = fit(net, train, val, TrainSettings(epochs=100), monitor=mean_iou)
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from stages.core.artifacts import Artifact
from stages.core.errors import ConfigError
from stages.core.jsonable import canonical_json
from stages.core.progress import progress
from stages.core.seeding import derive_seed, rng_for
from stages.datasets.samples import CLASSES_OF_KIND
from stages.datasets.store import read_dataset, spec_of
from stages.datasets.views import IGNORE_LABEL
from stages.nets.artifact import write_model
from stages.nets.pointnet import PointNetSeg, preset

log = logging.getLogger(__name__)

EVAL_BATCH = 32
LR_SCHEDULES = ("constant", "cosine")


@dataclass(frozen=True)
class PointSet:
    """Clouds and per-point labels in memory: (S, P, 3) float32 and (S, P) int64."""

    points: torch.Tensor
    labels: torch.Tensor
    content_hash: str = ""  # of the artifact they came from, for checkpoint matching

    @classmethod
    def from_arrays(cls, points: np.ndarray, labels: np.ndarray, content_hash: str = "") -> PointSet:
        return cls(torch.from_numpy(np.ascontiguousarray(points, dtype=np.float32)),
                   torch.from_numpy(labels.astype(np.int64)), content_hash)

    def __len__(self) -> int:
        return len(self.points)


@dataclass(frozen=True)
class TrainSettings:
    """Optimisation settings (DexArt's pretraining: 100 epochs, lr 1e-3, batch 32)."""

    epochs: int = 100
    batch_size: int = 32
    lr: float = 1e-3
    patience: int = 10  # epochs without a better validation IoU before stopping
    train_points: int = 0  # points per training cloud, a random subset each epoch; 0: all
    seed: int = 0
    threads: int = 2  # torch threads; clamped to the machine's cores
    time_limit_s: float = 0.0  # stop after the epoch that passes this much time; 0: none
    # Augmentation of each training cloud about its centroid, drawn per cloud and epoch: a
    # scale factor uniform in 1 +- augment_scale per axis (instances differ in size and
    # proportions) and a turn about the vertical uniform in +- augment_yaw_deg.
    augment_scale: float = 0.0
    augment_yaw_deg: float = 0.0
    # Weigh each class's loss by 1 / sqrt(its share of the training points), normalised to a
    # mean of 1: small parts (a faucet handle is 4 % of an RL cloud) count for more.
    balance_classes: bool = False
    lr_schedule: str = "constant"  # or "cosine": lr * (1 + cos(pi * epoch / epochs)) / 2

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or self.patience < 1 or self.threads < 1:
            raise ConfigError("--epochs, --batch-size, --patience and --threads must be at least 1")
        if not self.lr > 0:
            raise ConfigError(f"--lr must be positive, got {self.lr}")
        if self.train_points < 0 or self.time_limit_s < 0:
            raise ConfigError("--train-points and --time-limit-min cannot be negative")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ConfigError(f"unknown --lr-schedule {self.lr_schedule!r}; expected one of "
                              f"{', '.join(LR_SCHEDULES)}")
        if not 0.0 <= self.augment_scale < 1.0 or not 0.0 <= self.augment_yaw_deg <= 180.0:
            raise ConfigError("--augment-scale must be in [0, 1) and --augment-yaw-deg in [0, 180]")


@dataclass
class TrainResult:
    """What :func:`fit` returns: the best weights and the record of the run."""

    state: dict[str, torch.Tensor]
    best_epoch: int  # 1-based
    best_iou: list[float]  # per class, at the best epoch
    history: dict[str, list[Any]] = field(default_factory=dict)
    seconds: float = 0.0
    stopped: str = ""  # "epochs", "patience" or "time limit"
    threads: int = 1

    @property
    def epochs_run(self) -> int:
        return len(self.history["train_loss"])


def confusion(pred: torch.Tensor, target: torch.Tensor, n_classes: int) -> np.ndarray:
    """(C, C) counts: row = true class, column = predicted; ``IGNORE_LABEL`` targets skipped."""
    keep = target != IGNORE_LABEL
    idx = target[keep] * n_classes + pred[keep]
    return torch.bincount(idx, minlength=n_classes * n_classes).reshape(n_classes, n_classes).numpy()


def iou_per_class(conf: np.ndarray) -> np.ndarray:
    """Intersection over union of each class from a confusion matrix; NaN where a class is absent."""
    tp = np.diag(conf).astype(np.float64)
    union = conf.sum(0) + conf.sum(1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, tp / union, np.nan)


def mean_iou(iou: np.ndarray) -> float:
    return float(np.nanmean(iou)) if np.any(np.isfinite(iou)) else 0.0


@torch.no_grad()
def evaluate(net: PointNetSeg, data: PointSet, batch_size: int = EVAL_BATCH) -> np.ndarray:
    """Per-class IoU of ``net`` on ``data``, pooled over every point of every cloud."""
    was_training = net.training
    net.eval()
    n = net.cfg.n_classes
    conf = np.zeros((n, n), dtype=np.int64)
    for k in range(0, len(data), batch_size):
        pred = net(data.points[k : k + batch_size]).argmax(-1)
        conf += confusion(pred.reshape(-1), data.labels[k : k + batch_size].reshape(-1), n)
    net.train(was_training)
    return iou_per_class(conf)


def class_weights(data: PointSet, n_classes: int) -> torch.Tensor:
    """Loss weights 1 / sqrt(share) per class, mean 1 over the classes present (absent: 0)."""
    labels = data.labels.reshape(-1)
    counts = torch.bincount(labels[labels != IGNORE_LABEL], minlength=n_classes)[:n_classes].double()
    share = counts / counts.sum()
    weight = torch.where(share > 0, share.clamp_min(1e-12).rsqrt(), torch.zeros_like(share))
    return (weight / weight[share > 0].mean()).float()


def set_threads(threads: int) -> int:
    """Use ``threads`` torch threads (at most the machine's cores); return the number set."""
    threads = max(1, min(threads, os.cpu_count() or 1))
    torch.set_num_threads(threads)
    return threads


def _fingerprint(net: PointNetSeg, train: PointSet, val: PointSet, settings: TrainSettings) -> str:
    """What a checkpoint must match to be resumed: architecture, data and the settings that
    shape the epochs already run (not patience, threads or the time limit)."""
    budget = ("patience", "threads", "time_limit_s")
    keep = {k: v for k, v in asdict(settings).items() if k not in budget}
    text = canonical_json([asdict(net.cfg), train.content_hash, val.content_hash, keep])
    return hashlib.sha256(text.encode()).hexdigest()


def _save_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)  # a crash mid-save leaves the previous checkpoint


def _augment(points: torch.Tensor, settings: TrainSettings, rng: np.random.Generator) -> torch.Tensor:
    """Scale and turn each (P, 3) cloud of a batch about its centroid (see TrainSettings)."""
    b = len(points)
    yaw = np.deg2rad(rng.uniform(-settings.augment_yaw_deg, settings.augment_yaw_deg, b))
    scale = rng.uniform(1.0 - settings.augment_scale, 1.0 + settings.augment_scale, (b, 3))
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.zeros((b, 3, 3))
    rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1], rot[:, 2, 2] = c, -s, s, c, 1.0
    transform = torch.from_numpy((scale[:, :, None] * rot).astype(np.float32))  # scale after turn
    centre = points.mean(dim=1, keepdim=True)
    return (points - centre) @ transform.transpose(1, 2) + centre


def epoch_lr(settings: TrainSettings, epoch: int) -> float:
    """The learning rate of 0-based ``epoch``."""
    if settings.lr_schedule == "cosine":
        return settings.lr * 0.5 * (1.0 + math.cos(math.pi * epoch / settings.epochs))
    return settings.lr


def minibatches(train: PointSet, settings: TrainSettings, epoch: int):
    """One epoch's minibatches: a seeded shuffle, and per cloud a seeded point subset and
    augmentation."""
    rng = rng_for("train", settings.seed, epoch)
    order = torch.from_numpy(rng.permutation(len(train)))
    p = train.points.shape[1]
    subset = settings.train_points if 0 < settings.train_points < p else 0
    for k in range(0, len(order), settings.batch_size):
        idx = order[k : k + settings.batch_size]
        points, labels = train.points[idx], train.labels[idx]
        if subset:
            pick = torch.from_numpy(np.argsort(rng.random((len(idx), p)), axis=1)[:, :subset])
            points = torch.gather(points, 1, pick.unsqueeze(-1).expand(-1, -1, 3))
            labels = torch.gather(labels, 1, pick)
        if settings.augment_scale or settings.augment_yaw_deg:
            points = _augment(points, settings, rng)
        yield points, labels


def fit(
    net: PointNetSeg,
    train: PointSet,
    val: PointSet,
    settings: TrainSettings,
    monitor: Callable[[np.ndarray], float] = mean_iou,
    checkpoint: Path | None = None,
    resume: bool = False,
    desc: str = "train",
) -> TrainResult:
    """Train ``net`` in place and return the best epoch's weights and the history.

    Args:
        net: a freshly built net (its initial weights are re-drawn from the seed).
        train: training clouds.
        val: validation clouds (held-out instances).
        settings: optimisation settings.
        monitor: the score of a per-class IoU vector that picks the best epoch.
        checkpoint: where to save the run's state after every epoch (deleted by the caller).
        resume: continue from ``checkpoint`` if it exists and is of this very run.
        desc: progress bar label.
    """
    threads = set_threads(settings.threads)
    torch.manual_seed(derive_seed("weights", settings.seed) % 2**63)
    for module in net.modules():
        if isinstance(module, torch.nn.Linear):
            module.reset_parameters()
    opt = torch.optim.Adam(net.parameters(), lr=settings.lr)
    weight = class_weights(train, net.cfg.n_classes) if settings.balance_classes else None
    history: dict[str, list[Any]] = {"train_loss": [], "val_iou": [], "epoch_seconds": []}
    best_state = {k: v.clone() for k, v in net.state_dict().items()}
    best_score, best_epoch, stale, start = -math.inf, 0, 0, 0
    fingerprint = _fingerprint(net, train, val, settings)
    if resume and checkpoint is not None and checkpoint.exists():
        saved = torch.load(checkpoint, weights_only=False)
        if saved.get("fingerprint") != fingerprint:
            raise ConfigError(f"checkpoint {checkpoint} is of another run (data, architecture or "
                              "settings differ); delete it or leave out --resume")
        net.load_state_dict(saved["model"])
        opt.load_state_dict(saved["optimizer"])
        history, best_state = saved["history"], saved["best_state"]
        best_score, best_epoch, stale, start = (saved["best_score"], saved["best_epoch"],
                                                saved["stale"], saved["epoch"])
        log.info("resumed %s at epoch %d", checkpoint, start)
    began = time.perf_counter() - sum(history["epoch_seconds"])
    stopped = "epochs"
    net.train()
    for epoch in progress(range(start, settings.epochs), total=settings.epochs - start, desc=desc):
        t0 = time.perf_counter()
        for group in opt.param_groups:
            group["lr"] = epoch_lr(settings, epoch)
        losses = []
        for points, labels in minibatches(train, settings, epoch):
            logits = net(points)
            loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), labels.reshape(-1),
                                   weight=weight, ignore_index=IGNORE_LABEL)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(loss.item())
        iou = evaluate(net, val)
        score = monitor(iou)
        history["train_loss"].append(float(np.mean(losses)))
        history["val_iou"].append(np.nan_to_num(iou, nan=0.0).tolist())
        history["epoch_seconds"].append(time.perf_counter() - t0)
        if score > best_score:
            best_score, best_epoch, stale = score, epoch + 1, 0
            best_state = {k: v.clone() for k, v in net.state_dict().items()}
        else:
            stale += 1
        log.info("epoch %d: loss %.4f, val IoU %s (score %.4f, best %.4f at %d), %.1f s",
                 epoch + 1, history["train_loss"][-1], np.round(iou, 4).tolist(), score, best_score,
                 best_epoch, history["epoch_seconds"][-1])
        if checkpoint is not None:
            _save_checkpoint(checkpoint, {
                "fingerprint": fingerprint, "epoch": epoch + 1, "model": net.state_dict(),
                "optimizer": opt.state_dict(), "history": history, "best_state": best_state,
                "best_score": best_score, "best_epoch": best_epoch, "stale": stale,
            })
        if stale >= settings.patience:
            stopped = "patience"
            break
        if settings.time_limit_s and time.perf_counter() - began > settings.time_limit_s:
            stopped = "time limit"
            break
    net.load_state_dict(best_state)
    best_iou = history["val_iou"][best_epoch - 1] if best_epoch else []
    return TrainResult(best_state, best_epoch, best_iou, history, time.perf_counter() - began,
                       stopped, threads)


# What picks the best epoch: the functional part's IoU for PointNet1 (what grasping uses), the
# mean over the four classes for the pretraining net.
MONITOR_OF_KIND: dict[str, str] = {"seg": "functional_part", "pretrain": "mean"}


def _monitor(kind: str, classes: tuple[str, ...]) -> Callable[[np.ndarray], float]:
    if MONITOR_OF_KIND[kind] == "mean":
        return mean_iou
    k = classes.index(MONITOR_OF_KIND[kind])
    return lambda iou: float(np.nan_to_num(iou[k]))


def point_subsets(points: np.ndarray, labels: np.ndarray, n: int, content_hash: str = "") -> PointSet:
    """Each (P, 3) cloud cut to a seeded random subset of ``n`` of its points (all if n >= P)."""
    if n >= points.shape[1]:
        return PointSet.from_arrays(points, labels, content_hash)
    rng = rng_for("validation subsets", n)
    pick = np.argsort(rng.random(labels.shape), axis=1)[:, :n]
    return PointSet.from_arrays(np.take_along_axis(points, pick[..., None], axis=1),
                                np.take_along_axis(labels, pick, axis=1), content_hash)


def _seen_clouds(art: Artifact, n: int, content_hash: str) -> PointSet:
    """A dataset's clouds cut to ``n`` points, less those of samples whose camera saw nothing
    (the sampler fills them with zeros; a toilet seen from behind can hide all but its tank)."""
    seen = art.load("visible_points") > 0
    if not seen.all():
        log.warning("%s: leaving out %d of %d samples whose camera saw nothing", art.path,
                    int((~seen).sum()), len(seen))
    return point_subsets(art.load("points")[seen], art.load("labels")[seen], n, content_hash)


def checkpoint_path(out: Path) -> Path:
    """The checkpoint a training run keeps beside its output until the output is written."""
    return out.with_name(f".{out.name}.ckpt")


def train_on_datasets(
    kind: str,
    data: Path,
    val: Path,
    out: Path,
    arch: str,
    settings: TrainSettings,
    *,
    stage: str,
    config: Any,
    overwrite: bool = False,
    resume: bool = False,
) -> tuple[Artifact, TrainResult]:
    """Train a ``kind`` net (``seg`` or ``pretrain``) on dataset artifacts and write it to ``out``.

    The validation clouds are cut to the training point count by a seeded random subset of
    each, as training clouds are and as :func:`pointnet.predict_points` cuts clouds at inference.
    Samples whose camera saw nothing are left out of both sets.

    Returns:
        The written ``dex.model`` artifact and the training result.
    """
    train_art, val_art = read_dataset(data, kind), read_dataset(val, kind)
    train_spec, val_spec = spec_of(train_art), spec_of(val_art)
    if train_spec.task != val_spec.task:
        raise ConfigError(f"{data} is {train_spec.task} data but {val} is {val_spec.task}; "
                          "validate on the same task")
    if val_spec.split == train_spec.split:
        log.warning("the validation set is of the %s split, like the training set: its IoU is not "
                    "on held-out instances (generate it with --split test)", val_spec.split)
    classes = CLASSES_OF_KIND[kind]
    net = PointNetSeg(preset(arch, len(classes)))
    points = settings.train_points or train_spec.points
    points = min(points, train_spec.points)
    train = _seen_clouds(train_art, train_spec.points, train_art.header["content_hash"])
    val_set = _seen_clouds(val_art, points, val_art.header["content_hash"])
    checkpoint = checkpoint_path(out)
    checkpoint.parent.mkdir(parents=True, exist_ok=True)
    result = fit(net, train, val_set, settings, monitor=_monitor(kind, classes), checkpoint=checkpoint,
                 resume=resume, desc=f"{stage} {train_spec.task}")
    iou = evaluate(net, val_set)
    metrics = {
        "best_epoch": result.best_epoch,
        "monitor": MONITOR_OF_KIND[kind],
        "val_iou": {c: None if np.isnan(v) else round(float(v), 5) for c, v in zip(classes, iou, strict=True)},
        "mean_iou": round(mean_iou(iou), 5),
        "val_data": {"split": val_spec.split, "samples": len(val_set)},
    }
    epochs = result.epochs_run
    training = {
        "epochs_run": epochs,
        "stopped": result.stopped,
        "train_samples": len(train),
        "settings": asdict(settings),
    }
    provenance = {
        "val_data": str(val),
        "seconds": round(result.seconds, 1),
        "seconds_per_epoch": round(result.seconds / max(epochs, 1), 2),
        "threads": result.threads,
        "torch_version": torch.__version__,
    }
    art = write_model(out, net, kind=kind, task=train_spec.task, classes=classes,
                      points_per_cloud=points, history=result.history, metrics=metrics,
                      training=training, provenance=provenance, stage=stage, config=config, inputs=[train_art, val_art],
                      overwrite=overwrite)
    checkpoint.unlink(missing_ok=True)
    return art, result
