"""Model artifacts (``dex.model``): a segmentation net's weights, architecture and training record.

Layout::

    weights/<parameter name>   one array per state-dict entry (``backbone.net.0.weight`` ...)
    history/train_loss         (epoch,) mean training loss
    history/val_iou            (epoch, class) validation IoU per class
    meta: kind ("seg" | "pretrain"), task, classes, arch (SegNetConfig), points_per_cloud,
          metrics (best epoch, per-class and mean IoU), training (epochs, seconds, threads, ...)

Example::

    write_model(out, net, kind="seg", task="faucet", classes=SEG_CLASSES, ...)
    net, art = read_model(out, kind="seg")
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

import numpy as np
import torch

from stages.core.artifacts import Artifact, ArtifactWriter, read_artifact
from stages.core.errors import ConfigError, CorruptArtifactError
from stages.nets.pointnet import PointNetSeg, SegNetConfig

MODEL_SCHEMA = "dex.model"
PRODUCER_OF_KIND = {"seg": "dex train-seg", "pretrain": "dex pretrain"}


def _param_dims(t: torch.Tensor) -> tuple[str, ...]:
    return {1: ("out",), 2: ("out", "in")}.get(t.ndim, tuple(f"d{k}" for k in range(t.ndim)))


def write_model(
    out: str | os.PathLike[str],
    net: PointNetSeg,
    *,
    kind: str,
    task: str,
    classes: Sequence[str],
    points_per_cloud: int,
    history: dict[str, np.ndarray],
    metrics: dict[str, Any],
    training: dict[str, Any],
    stage: str,
    provenance: dict[str, Any] | None = None,
    config: Any,
    inputs: Sequence[Artifact] = (),
    overwrite: bool = False,
) -> Artifact:
    """Write ``net`` and its training record as a ``dex.model`` artifact; return it read back."""
    state = net.state_dict()
    with ArtifactWriter(out, schema=MODEL_SCHEMA, stage=stage, config=config, inputs=inputs,
                        overwrite=overwrite) as w:
        # How long it took, on what: the unhashed header (the same weights, the same hash).
        w.provenance.update(provenance or {})
        w.provenance["epoch_seconds"] = [float(s) for s in history["epoch_seconds"]]
        for name, tensor in state.items():
            w.array(f"weights/{name}", tensor.detach().cpu().numpy(), dims=_param_dims(tensor))
        w.array("history/train_loss", np.asarray(history["train_loss"], dtype=np.float64), dims=("epoch",))
        w.array("history/val_iou", np.asarray(history["val_iou"], dtype=np.float64).reshape(-1, len(classes)),
                dims=("epoch", "class"))
        w.meta.update(
            kind=kind,
            task=task,
            classes=list(classes),
            arch=asdict(net.cfg),
            points_per_cloud=int(points_per_cloud),
            parameters=list(state),
            frame="robot base" + (", centred per cloud" if net.cfg.center else ""),
            metrics=metrics,
            training=training,
        )
    return read_model_artifact(out)


def read_model_artifact(path: str | os.PathLike[str], kind: str | None = None) -> Artifact:
    """Open a ``dex.model`` artifact; with ``kind``, refuse a model of the other kind."""
    art = read_artifact(path, MODEL_SCHEMA)
    if kind is not None and art.meta.get("kind") != kind:
        raise ConfigError(
            f"{path} is a {art.meta.get('kind')!r} model, expected a {kind!r} one; "
            f"train one with `{PRODUCER_OF_KIND.get(kind, 'dex train-seg')}`"
        )
    return art


def load_state(art: Artifact) -> dict[str, torch.Tensor]:
    """The state dict stored in a model artifact."""
    names = art.meta.get("parameters", [])
    missing = [n for n in names if f"weights/{n}" not in art]
    if missing:
        raise CorruptArtifactError(f"{art.path} lacks weights {missing[:3]}; re-create the model")
    return {n: torch.from_numpy(art.load(f"weights/{n}")) for n in names}


def read_model(path: str | os.PathLike[str], kind: str | None = None) -> tuple[PointNetSeg, Artifact]:
    """The net stored at ``path``, in eval mode, and its artifact."""
    art = read_model_artifact(path, kind)
    net = PointNetSeg(SegNetConfig.from_meta(art.meta["arch"]))
    net.load_state_dict(load_state(art))
    net.eval()
    return net, art

