"""PointNets: the functional-part segmentation net (PointNet1) and the smallpn point branch.

Both are built from :class:`PointMLP`, a per-point MLP applied as ``nn.Linear`` on (B, N, C)
tensors (ppo-on-cpu.md: faster on this CPU than ``Conv1d(k=1)`` and exact).

- :class:`SmallPointNet` is DexArt's "smallpn" point branch of the PPO feature extractor:
  per-point Linear(3, 64) -> GELU -> Linear(64, 256), max-pooled over the points to 256 values.
- :class:`PointNetSeg` is a PointNet segmentation net (Qi et al. 2017, without the T-Nets and
  batch norm, with GELU as the paper): a per-point backbone gives local features, a further
  per-point MLP and a max-pool give one global feature, and a per-point head classifies each
  point from its local feature and the global one. With the ``smallpn`` preset its backbone is
  exactly :class:`SmallPointNet`'s MLP, so its weights initialise the PPO extractor.

The head's first layer acts on the concatenation ``[local, global]``; it is computed as
``W_l local + W_g global``, the global half once per cloud instead of once per point (the same
function, a fraction of the multiplications).

Example::

    net = PointNetSeg(PRESETS["pointnet"].with_classes(2))
    logits = net(torch.randn(8, 2048, 3))                     # (8, 2048, 2)
    labels = predict_points(net, cloud, chunk=2048, rng=np.random.default_rng(0))
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from stages.core.errors import ConfigError, UnknownNameError


class PointMLP(nn.Module):
    """A per-point MLP: Linear layers over the last axis with GELU between them, none after.

    Args:
        dims: widths from input to output, e.g. ``(3, 64, 256)`` for smallpn.
    """

    def __init__(self, dims: Sequence[int]) -> None:
        super().__init__()
        if len(dims) < 2:
            raise ValueError(f"a PointMLP needs input and output widths, got {tuple(dims)}")
        self.dims = tuple(int(d) for d in dims)
        layers: list[nn.Module] = []
        for k, (a, b) in enumerate(zip(self.dims[:-1], self.dims[1:], strict=True)):
            if k:
                layers.append(nn.GELU())
            layers.append(nn.Linear(a, b))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)

    def hidden(self, x: torch.Tensor) -> torch.Tensor:
        """The input of the last Linear (after its GELU): ``self(x) == last(hidden(x))``."""
        return self.net[:-1](x)


# Samples per block of the max-pool without gradients and of the winner search: an (8, 608, 256)
# block (5 MB) stays in cache; blocks of 32 (20 MB) or the whole (500, 608, 256) minibatch
# (311 MB) do not (bench/pointnet.py).
PICK_BLOCK = 8
# Points per chunk of the winner search (see `_first_argmax`).
PICK_CHUNK = 32


def _last_dim_argmax(t: torch.Tensor) -> torch.Tensor:
    """``t.argmax(dim=1)`` of a small (B, M, C) tensor, taken along a contiguous last axis.

    torch's CPU argmax along a middle axis costs several times its argmax along the last one.
    """
    return t.transpose(1, 2).contiguous().argmax(dim=-1)


def _first_argmax(f: torch.Tensor) -> torch.Tensor:
    """``f.argmax(dim=1)`` (the first maximum) of (B, N, C) ``f`` with N a multiple of PICK_CHUNK.

    In two levels, without torch's slow index-tracking max over the whole block: the largest
    value of each chunk of ``PICK_CHUNK`` points (``amax``, no indices), the first chunk holding
    the maximum, then the first maximum within that chunk. The same index as ``argmax``.
    """
    b, n, c = f.shape
    chunks = f.view(b, n // PICK_CHUNK, PICK_CHUNK, c)
    chunk = _last_dim_argmax(chunks.amax(dim=2))  # (B, C)
    inner = torch.gather(chunks, 1, chunk.view(b, 1, 1, c).expand(b, 1, PICK_CHUNK, c))
    return chunk * PICK_CHUNK + _last_dim_argmax(inner.squeeze(1))


def _block_max(mlp: PointMLP, x: torch.Tensor, winners: bool) -> torch.Tensor:
    """Without gradients, ``PICK_BLOCK`` samples at a time: for (B, N, D) ``x``, the max-pooled
    features ``mlp(x).max(dim=1).values`` (B, C), or with ``winners`` each channel's winning
    point ``mlp(x).argmax(dim=1)`` (B, C).

    The last layer's bias is added after the max: one pass fewer over the (B, N, C) block and the
    same floats (rounding ``a + b`` is monotonic in ``a``, so ``max(a) + b`` rounds to the max of
    the sums, and the winning point is the same). For the winners, the cloud is padded to a
    multiple of ``PICK_CHUNK`` with copies of its first point, which tie with it and so never
    come first.
    """
    last: nn.Linear = mlp.net[-1]
    weight = last.weight.t()
    if winners and x.shape[1] % PICK_CHUNK:
        pad = PICK_CHUNK - x.shape[1] % PICK_CHUNK
        x = torch.cat([x, x[:, :1].expand(-1, pad, -1)], dim=1)
    out = []
    for block in x.split(PICK_BLOCK):
        f = torch.matmul(mlp.hidden(block), weight)
        out.append(_first_argmax(f) if winners else f.amax(dim=1))
    return torch.cat(out) if winners else torch.cat(out) + last.bias


def _at_winners(mlp: PointMLP, x: torch.Tensor, winner: torch.Tensor) -> torch.Tensor:
    """``mlp(x)[b, winner[b, c], c]`` (B, C) with gradients, the MLP run once per distinct winner.

    A cloud's C channels are won by far fewer points (about 40 of 608 for 256 channels): each
    cloud's distinct winners are gathered into (B, U, D), U the most any cloud has (shorter
    lists are padded with point 0, whose features nothing reads), the MLP runs on those, and
    each channel reads its own winner's feature.
    """
    ordered, order = winner.sort(dim=1)
    first = torch.ones_like(ordered, dtype=torch.bool)
    first[:, 1:] = ordered[:, 1:] != ordered[:, :-1]
    slot_ordered = first.cumsum(dim=1) - 1  # (B, C): each sorted winner's slot among the distinct
    n_slots = int(slot_ordered[:, -1].max()) + 1
    distinct = torch.zeros(winner.shape[0], n_slots, dtype=winner.dtype).scatter_(1, slot_ordered, ordered)
    slot = torch.empty_like(winner).scatter_(1, order, slot_ordered)  # (B, C): channel c's slot
    points = torch.gather(x, 1, distinct.unsqueeze(-1).expand(-1, -1, x.shape[-1]))  # (B, U, D)
    return torch.gather(mlp(points), 1, slot.unsqueeze(1)).squeeze(1)


def max_pooled(mlp: PointMLP, x: torch.Tensor, gather: bool = True,
               pick_bf16: bool = False) -> torch.Tensor:
    """``mlp(x).max(dim=1).values`` for (B, N, D) ``x``: (B, C).

    Without gradients, the max is taken ``PICK_BLOCK`` samples at a time (`_block_max`). With
    ``gather`` and gradients on, each channel's winning point is found that way, and the
    features are recomputed, with gradients, at the winners only (`_at_winners`): the same
    value and the same gradient (max-pooling routes it to the winner alone), without a
    (B, N, C) graph. ``pick_bf16`` finds the winners with bfloat16 matmuls (the value and
    gradient at the winners stay float32; where two points nearly tie, the runner-up may be
    taken; only faster on CPUs with native bfloat16, not on AVX2 ones).
    """
    if not torch.is_grad_enabled():
        return _block_max(mlp, x, winners=False)
    if not gather:  # the network as written: a (B, N, C) graph, then the max
        return mlp(x).max(dim=1).values
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=pick_bf16):
        winner = _block_max(mlp, x, winners=True)  # (B, C)
    return _at_winners(mlp, x, winner)


class SmallPointNet(nn.Module):
    """DexArt's smallpn point branch: a per-point MLP max-pooled over the points.

    Args:
        dims: per-point widths after xyz; ``(64, 256)`` is smallpn.
        gather_max: with gradients on, find each channel's winning point without gradients,
            then recompute the features at the winners only (ppo-on-cpu.md: the same value and
            gradient, 1.35x faster). Off, or without gradients, it max-pools the full (B, N, C).

    Input (B, N, 3) points, output (B, dims[-1]).
    """

    def __init__(self, dims: Sequence[int] = (64, 256), gather_max: bool = True,
                 pick_bf16: bool = False) -> None:
        super().__init__()
        self.mlp = PointMLP((3, *dims))
        self.gather_max = gather_max
        self.pick_bf16 = pick_bf16

    @property
    def out_dim(self) -> int:
        return self.mlp.dims[-1]

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return max_pooled(self.mlp, points, gather=self.gather_max, pick_bf16=self.pick_bf16)


@dataclass(frozen=True)
class SegNetConfig:
    """Architecture of a :class:`PointNetSeg`; stored in a model artifact's meta.

    Attributes:
        name: preset name, for reports.
        n_classes: output classes.
        backbone: per-point widths from xyz to the local feature; the point branch that
            pretraining transfers (``(64, 256)`` is smallpn).
        global_mlp: further per-point widths from the local feature before the max-pool;
            empty pools the local feature itself (smallpn).
        head: per-point hidden widths of the classifier.
        center: subtract each cloud's centroid first (segmentation of initial-camera clouds);
            off for smallpn, which sees robot-frame points as the PPO extractor does.
        input_scale: multiply the (centred) points by this first; objects span about 0.1 to
            0.5 m, and unit-sized inputs train much faster from the default initialisation.
            A linear factor, so :meth:`PointNetSeg.point_branch` folds it into the first
            layer's weights and the PPO extractor still sees metres.
    """

    name: str
    n_classes: int
    backbone: tuple[int, ...]
    global_mlp: tuple[int, ...]
    head: tuple[int, ...]
    center: bool
    input_scale: float = 1.0

    def __post_init__(self) -> None:
        for field in ("backbone", "global_mlp", "head"):
            object.__setattr__(self, field, tuple(int(d) for d in getattr(self, field)))
        if self.n_classes < 2 or not self.backbone or not self.head:
            raise ConfigError(f"architecture {self.name!r} needs >= 2 classes, a backbone and a head")

    def with_classes(self, n_classes: int) -> SegNetConfig:
        return replace(self, n_classes=n_classes)

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> SegNetConfig:
        return cls(**meta)


# `pointnet` is PointNet's segmentation layout narrowed for a shared 2-core CPU (PointNet: 64-64
# local, 64-128-1024 global, 512-256-128 head; this one trains about 8x faster per cloud);
# `smallpn` is DexArt's point branch with a segmentation head. Both see decimetres: the
# smallpn backbone's first layer takes the factor in when it moves into the PPO extractor.
PRESETS: dict[str, SegNetConfig] = {
    "pointnet": SegNetConfig("pointnet", 2, (32, 64), (128, 256), (128, 64), center=True,
                             input_scale=10.0),
    "smallpn": SegNetConfig("smallpn", 4, (64, 256), (), (256, 256, 128), center=False,
                            input_scale=10.0),
}


def preset(name: str, n_classes: int) -> SegNetConfig:
    """The architecture preset ``name`` with ``n_classes`` outputs."""
    if name not in PRESETS:
        raise UnknownNameError(f"unknown architecture {name!r}; expected one of {', '.join(PRESETS)}")
    return PRESETS[name].with_classes(n_classes)


class PointNetSeg(nn.Module):
    """Per-point classification of (B, N, 3) clouds into ``cfg.n_classes`` logits (B, N, C).

    Args:
        cfg: the architecture.
        gather_max: pool the global MLP by :func:`max_pooled`'s gather (same result, faster).
    """

    def __init__(self, cfg: SegNetConfig, gather_max: bool = True) -> None:
        super().__init__()
        self.cfg = cfg
        self.gather_max = gather_max
        local_dim = cfg.backbone[-1]
        self.backbone = PointMLP((3, *cfg.backbone))
        self.global_mlp = PointMLP((local_dim, *cfg.global_mlp)) if cfg.global_mlp else None
        global_dim = cfg.global_mlp[-1] if cfg.global_mlp else local_dim
        self.head_local = nn.Linear(local_dim, cfg.head[0])
        self.head_global = nn.Linear(global_dim, cfg.head[0], bias=False)
        self.head = PointMLP((*cfg.head, cfg.n_classes))

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        x = points - points.mean(dim=1, keepdim=True) if self.cfg.center else points
        if self.cfg.input_scale != 1.0:
            x = x * self.cfg.input_scale
        local = self.backbone(x)  # (B, N, L)
        if self.global_mlp is not None:
            global_feature = max_pooled(self.global_mlp, F.gelu(local), gather=self.gather_max)
        else:
            global_feature = local.max(dim=1).values  # (B, L)
        h = self.head_local(F.gelu(local)) + self.head_global(global_feature).unsqueeze(1)
        return self.head(F.gelu(h))

    def point_branch(self, gather_max: bool = True) -> SmallPointNet:
        """A :class:`SmallPointNet` with this net's backbone weights, on unscaled points.

        ``branch(x) == backbone(x * input_scale).max(1)``: the input scale goes into the first
        layer's weights. Only for uncentred nets (centring is not a per-point linear map).
        """
        branch = SmallPointNet(self.cfg.backbone, gather_max=gather_max)
        branch.mlp.load_state_dict(backbone_state(self.backbone.state_dict(), self.cfg))
        return branch


def backbone_state(state: dict[str, torch.Tensor], cfg: SegNetConfig) -> dict[str, torch.Tensor]:
    """A backbone state dict (``net.0.weight`` ...) for unscaled input: ``input_scale`` folded
    into the first layer."""
    if cfg.center:
        raise ConfigError(f"architecture {cfg.name!r} centres its clouds; its backbone does not "
                          "work on raw points (pretrain with --arch smallpn)")
    out = {k: v.clone() for k, v in state.items()}
    out["net.0.weight"] = out["net.0.weight"] * cfg.input_scale
    return out


@torch.no_grad()
def predict_points(
    net: PointNetSeg,
    points: np.ndarray,
    chunk: int,
    rng: np.random.Generator,
    batch_size: int = 16,
) -> np.ndarray:
    """Class of every point of one cloud of any size.

    The cloud is shuffled and cut into clouds of ``chunk`` points (the last one filled with
    random repeats), each a uniform random subset like a training sample, and classified.

    Args:
        net: the segmentation net.
        points: (M, 3) points in the frame the net was trained in.
        chunk: points per sub-cloud: the training samples' point count.
        rng: draws the shuffle and the fill.
        batch_size: sub-clouds per forward pass.

    Returns:
        (M,) int64 class indices.
    """
    points = np.asarray(points, dtype=np.float32).reshape(-1, 3)
    m = len(points)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    n_chunks = math.ceil(m / chunk)
    order = np.concatenate([rng.permutation(m), rng.choice(m, n_chunks * chunk - m)])
    clouds = torch.from_numpy(points[order].reshape(n_chunks, chunk, 3))
    was_training = net.training
    net.eval()
    pred = torch.cat([net(clouds[k : k + batch_size]).argmax(-1) for k in range(0, n_chunks, batch_size)])
    net.train(was_training)
    out = np.empty(m, dtype=np.int64)
    out[order[:m]] = pred.reshape(-1)[:m].numpy()
    return out
