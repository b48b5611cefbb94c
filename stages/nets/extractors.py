"""The PPO feature extractor: DexArt's smallpn point branch beside a state MLP.

For a Dict observation ``{points (N, 3), state (S,), goal (G,)}`` (optionally ``imagined``
(96, 3) hand points, appended to the cloud as DexArt does), the features are::

    smallpn(points ++ imagined)   per-point Linear(3, 64) -> GELU -> Linear(64, 256), max-pool -> 256
    state_mlp(state ++ goal)      Linear(S + G, 64) -> ReLU -> Linear(64, 64)                     -> 64

concatenated (320 values). The point branch is :class:`stages.nets.pointnet.SmallPointNet`, the
very module a ``dex pretrain`` model's backbone is, so its weights load as they are
(:func:`load_point_backbone`, or ``backbone=PATH``).

Example::

    policy_kwargs = dict(
        features_extractor_class=PointCloudStateExtractor,
        features_extractor_kwargs=dict(backbone="models/faucet-backbone.zarr"),
    )
    model = PPO("MultiInputPolicy", env, policy_kwargs=policy_kwargs)
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import gymnasium as gym
import torch
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from stages.core.errors import ConfigError
from stages.nets.artifact import load_state, read_model_artifact
from stages.nets.pointnet import SegNetConfig, SmallPointNet, backbone_state

POINT_KEYS: tuple[str, ...] = ("points", "imagined")
STATE_KEYS: tuple[str, ...] = ("state", "goal")
BACKBONE_PREFIX = "backbone."


def load_point_backbone(branch: SmallPointNet, path: str | os.PathLike[str]) -> None:
    """Load a ``dex pretrain`` model's backbone weights into ``branch``.

    The model's input scale is folded into the first layer, so ``branch`` takes robot-frame
    metres and gives what the pretrained backbone gave on its scaled input.

    Raises:
        ConfigError: the model's backbone has other widths than ``branch``, or centres clouds.
    """
    art = read_model_artifact(path, kind="pretrain")
    cfg = SegNetConfig.from_meta(art.meta["arch"])
    want = branch.mlp.dims[1:]
    if cfg.backbone != want:
        raise ConfigError(f"{path} has a point backbone of widths {cfg.backbone}; the extractor's "
                          f"is {want}; pretrain with the extractor's architecture (--arch smallpn)")
    state = {k[len(BACKBONE_PREFIX):]: v for k, v in load_state(art).items()
             if k.startswith(BACKBONE_PREFIX)}
    branch.mlp.load_state_dict(backbone_state(state, cfg))


class PointCloudStateExtractor(BaseFeaturesExtractor):
    """SB3 features extractor for ``{points, [imagined], state, [goal]}`` observations.

    Args:
        observation_space: a ``gymnasium.spaces.Dict`` with at least ``points`` (N, 3).
        point_dims: widths of the per-point MLP after xyz (``(64, 256)`` is smallpn).
        state_dims: widths of the state MLP.
        point_keys: observation keys whose (K, 3) points are concatenated into one cloud.
        state_keys: observation keys flattened and concatenated into the state MLP's input.
        backbone: a ``dex pretrain`` model whose point backbone initialises the point branch.
        gather_max: see :class:`SmallPointNet` (exact; faster training).
        pick_bf16: see :class:`SmallPointNet` (winners by a bfloat16 matmul; faster still).
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        point_dims: Sequence[int] = (64, 256),
        state_dims: Sequence[int] = (64, 64),
        point_keys: Sequence[str] = POINT_KEYS,
        state_keys: Sequence[str] = STATE_KEYS,
        backbone: str | os.PathLike[str] | None = None,
        gather_max: bool = True,
        pick_bf16: bool = False,
    ) -> None:
        spaces = observation_space.spaces
        self.point_keys = tuple(k for k in point_keys if k in spaces)
        self.state_keys = tuple(k for k in state_keys if k in spaces)
        if not self.point_keys:
            raise ConfigError(f"the observation has none of the point keys {list(point_keys)}; "
                              f"it has {list(spaces)}")
        for k in self.point_keys:
            if spaces[k].shape[-1] != 3:
                raise ConfigError(f"observation {k!r} must be (N, 3) points, got {spaces[k].shape}")
        state_in = sum(math.prod(spaces[k].shape) for k in self.state_keys)
        state_out = state_dims[-1] if self.state_keys else 0
        super().__init__(observation_space, features_dim=point_dims[-1] + state_out)
        self.point_net = SmallPointNet(point_dims, gather_max=gather_max, pick_bf16=pick_bf16)
        self.state_mlp: nn.Module | None = None
        if self.state_keys:
            layers: list[nn.Module] = []
            for k, (a, b) in enumerate(zip((state_in, *state_dims[:-1]), state_dims, strict=True)):
                if k:
                    layers.append(nn.ReLU())
                layers.append(nn.Linear(a, b))
            self.state_mlp = nn.Sequential(*layers)
        if backbone is not None:
            load_point_backbone(self.point_net, backbone)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        points = torch.cat([observations[k] for k in self.point_keys], dim=1)
        features = self.point_net(points)
        if self.state_mlp is None:
            return features
        state = torch.cat([observations[k].flatten(1) for k in self.state_keys], dim=1)
        return torch.cat([features, self.state_mlp(state)], dim=1)
