"""The PPO policy: SB3's ``MultiInputActorCriticPolicy`` on `PointCloudStateExtractor`.

DexArt's network: the smallpn point branch (per-point Linear(3, 64) -> GELU -> Linear(64, 256),
max-pooled) on the 512 observed + 96 imagined points, a state MLP (32 + 9 goal -> 64 -> 64), one
extractor shared by actor and critic, heads 64-64 ReLU. The weights travel as plain arrays
(`state_arrays` / `load_state_arrays`): a run artifact holds no pickle, and loading it runs no
code.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from stages.nets.extractors import PointCloudStateExtractor


def policy_kwargs(backbone: str | None, pick_bf16: bool, log_std_init: float,
                  gather_max: bool = True) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` of the paper's network (see the module docstring)."""
    extractor: dict[str, Any] = {"gather_max": gather_max, "pick_bf16": pick_bf16}
    if backbone is not None:
        extractor["backbone"] = str(backbone)
    return {
        "features_extractor_class": PointCloudStateExtractor,
        "features_extractor_kwargs": extractor,
        "share_features_extractor": True,
        "net_arch": {"pi": [64, 64], "vf": [64, 64]},
        "activation_fn": nn.ReLU,
        "log_std_init": log_std_init,
    }


def load_backbone(policy: Any, backbone: str | os.PathLike[str] | None) -> None:
    """Put a `dex pretrain` backbone into ``policy``'s point branch, after SB3 built it.

    SB3's ``ortho_init`` re-initialises every ``nn.Linear`` of the features extractor once the
    policy is built, so the weights the extractor loaded in its constructor are gone by then;
    they are loaded again here (in place: the optimizer's parameters stay the same tensors).
    """
    from stages.nets.extractors import load_point_backbone

    if backbone is not None:
        load_point_backbone(policy.features_extractor.point_net, backbone)


def inference_policy(observation_space: gym.spaces.Dict, action_space: gym.spaces.Box,
                     weights: dict[str, np.ndarray], pick_bf16: bool = False) -> Any:
    """A policy with ``weights`` loaded, for rollouts outside PPO (evaluation, episodes)."""
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    kwargs = policy_kwargs(None, pick_bf16, 0.0)
    with torch.random.fork_rng():  # its throwaway initial weights must not move torch's generator
        policy = MultiInputActorCriticPolicy(observation_space, action_space, lambda _: 0.0, **kwargs)
    load_state_arrays(policy, weights)
    policy.set_training_mode(False)
    return policy


def state_arrays(module: nn.Module) -> dict[str, np.ndarray]:
    """A module's state dict as float32/int numpy arrays (copies)."""
    return {k: v.detach().cpu().numpy().copy() for k, v in module.state_dict().items()}


def load_state_arrays(module: nn.Module, arrays: dict[str, np.ndarray]) -> None:
    module.load_state_dict({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in arrays.items()})


def optimizer_arrays(optimizer: torch.optim.Optimizer) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Adam's state as arrays ``{"<param>/<key>": array}`` and its scalars as JSON values."""
    state = optimizer.state_dict()
    arrays: dict[str, np.ndarray] = {}
    scalars: dict[str, Any] = {"param_groups": [{k: v for k, v in g.items()} for g in state["param_groups"]]}
    for index, values in state["state"].items():
        for key, value in values.items():
            if torch.is_tensor(value):
                arrays[f"{index}/{key}"] = value.detach().cpu().numpy().copy()
            else:
                scalars[f"{index}/{key}"] = value
    return arrays, scalars


def load_optimizer_arrays(optimizer: torch.optim.Optimizer, arrays: dict[str, np.ndarray],
                          scalars: dict[str, Any]) -> None:
    state: dict[int, dict[str, Any]] = {}
    for name, value in arrays.items():
        index, key = name.split("/", 1)
        # np.array, not np.ascontiguousarray: that makes Adam's 0-d step 1-d.
        state.setdefault(int(index), {})[key] = torch.from_numpy(np.array(value, order="C"))
    current = optimizer.state_dict()
    groups = scalars.get("param_groups", current["param_groups"])
    for group, cur in zip(groups, current["param_groups"], strict=True):
        group["params"] = cur["params"]
    optimizer.load_state_dict({"state": state, "param_groups": groups})
