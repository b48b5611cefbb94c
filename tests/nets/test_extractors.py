"""The PPO feature extractor: shapes, DexArt's layout, pretrained backbone loading, SB3 use."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from stages.core.errors import ConfigError
from stages.nets.artifact import read_model, write_model
from stages.nets.extractors import PointCloudStateExtractor, load_point_backbone
from stages.nets.pointnet import PointNetSeg, SmallPointNet, preset

torch.set_num_threads(1)

SPACE = gym.spaces.Dict({
    "points": gym.spaces.Box(-2.0, 2.0, (512, 3), np.float32),
    "imagined": gym.spaces.Box(-2.0, 2.0, (96, 3), np.float32),
    "state": gym.spaces.Box(-10.0, 10.0, (32,), np.float32),
    "goal": gym.spaces.Box(-10.0, 10.0, (7,), np.float32),
})


def _obs(batch: int = 2) -> dict[str, torch.Tensor]:
    sample = [SPACE.sample() for _ in range(batch)]
    return {k: torch.as_tensor(np.stack([s[k] for s in sample])) for k in SPACE.spaces}


def _model(tmp_path, arch: str = "smallpn", kind: str = "pretrain"):
    net = PointNetSeg(preset(arch, 4))
    history = {"train_loss": [1.0], "val_iou": [[0.5] * 4], "epoch_seconds": [1.0]}
    write_model(tmp_path / f"{arch}-{kind}.zarr", net, kind=kind, task="faucet",
                classes=("functional_part", "object_body", "arm", "hand"), points_per_cloud=512,
                history=history, metrics={}, training={}, stage="pretrain", config={})
    return net, tmp_path / f"{arch}-{kind}.zarr"


def test_features_are_smallpn_beside_the_state_mlp():
    ex = PointCloudStateExtractor(SPACE)
    assert ex.features_dim == 256 + 64
    assert ex.point_keys == ("points", "imagined") and ex.state_keys == ("state", "goal")
    assert ex.state_mlp[0].in_features == 39
    obs = _obs()
    out = ex(obs)
    assert out.shape == (2, 320)
    with torch.no_grad():
        cloud = torch.cat([obs["points"], obs["imagined"]], dim=1)
        torch.testing.assert_close(ex(obs)[:, :256], ex.point_net.mlp(cloud).max(1).values)
    only_points = PointCloudStateExtractor(gym.spaces.Dict({"points": SPACE["points"]}))
    assert only_points.features_dim == 256 and only_points(_obs()).shape == (2, 256)


def test_pretrained_backbone_loads_into_the_extractor(tmp_path):
    net, path = _model(tmp_path)
    ex = PointCloudStateExtractor(SPACE, backbone=path)
    obs = _obs()
    cloud = torch.cat([obs["points"], obs["imagined"]], dim=1)
    with torch.no_grad():
        # The model saw decimetres; the extractor sees metres (the scale is in its first layer).
        expected = net.backbone(cloud * net.cfg.input_scale).max(1).values
        torch.testing.assert_close(ex(obs)[:, :256], expected, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(ex.point_net(cloud), net.point_branch()(cloud))
    loaded, _ = read_model(path)
    for name, value in net.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[name], value)


def test_backbones_that_do_not_fit_are_refused(tmp_path):
    _, pointnet = _model(tmp_path, arch="pointnet")
    with pytest.raises(ConfigError, match="--arch smallpn"):
        load_point_backbone(SmallPointNet(), pointnet)
    _, seg = _model(tmp_path, kind="seg")
    with pytest.raises(ConfigError, match="expected a 'pretrain' one"):
        load_point_backbone(SmallPointNet(), seg)
    _, small = _model(tmp_path)
    with pytest.raises(ConfigError, match="widths"):
        load_point_backbone(SmallPointNet((64, 128)), small)
    with pytest.raises(ConfigError, match="none of the point keys"):
        PointCloudStateExtractor(gym.spaces.Dict({"state": SPACE["state"]}))


def test_sb3_policy_uses_it():
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    policy = MultiInputActorCriticPolicy(
        SPACE, gym.spaces.Box(-1.0, 1.0, (22,), np.float32), lambda _: 1e-4,
        features_extractor_class=PointCloudStateExtractor,
    )
    actions, values, _ = policy(_obs())
    assert actions.shape == (2, 22) and values.shape == (2, 1)
