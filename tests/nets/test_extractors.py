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


def test_sb3_policy_uses_it(tmp_path):
    """In SB3's policy the extractor is the pretrained backbone, the action depends on the cloud
    but not on its point order, and the policy's loss trains the point branch."""
    from stable_baselines3.common.policies import MultiInputActorCriticPolicy

    from stages.rl.policy import load_backbone, policy_kwargs

    net, path = _model(tmp_path)
    policy = MultiInputActorCriticPolicy(
        SPACE, gym.spaces.Box(-1.0, 1.0, (22,), np.float32), lambda _: 1e-4,
        **policy_kwargs(str(path), pick_bf16=False, log_std_init=0.0))
    load_backbone(policy, path)  # SB3's orthogonal init re-initialised the extractor
    actions, values, _ = policy(_obs())
    assert actions.shape == (2, 22) and values.shape == (2, 1)
    # the policy's point features are the pretrained backbone's
    obs = _obs(1)
    with torch.no_grad():
        cloud = torch.cat([obs["points"], obs["imagined"]], dim=1)
        expected = net.backbone(cloud * net.cfg.input_scale).max(1).values
        torch.testing.assert_close(policy.features_extractor(obs)[:, :256], expected, atol=1e-5,
                                   rtol=1e-5)
    with torch.no_grad():
        mean = policy.get_distribution(obs).distribution.mean
        shuffled = {**obs, "points": obs["points"][:, torch.randperm(512)]}
        torch.testing.assert_close(policy.get_distribution(shuffled).distribution.mean, mean)
        moved = {**obs, "points": obs["points"] * 0.5}
        assert not torch.allclose(policy.get_distribution(moved).distribution.mean, mean)
    # a step on the policy's loss changes the point branch
    before = [p.detach().clone() for p in policy.features_extractor.point_net.parameters()]
    _, log_prob, _ = policy.evaluate_actions(obs, torch.zeros(1, 22))
    policy.optimizer.zero_grad()
    (-log_prob.mean()).backward()
    policy.optimizer.step()
    after = list(policy.features_extractor.point_net.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before, strict=True))


class _SpaceEnv(gym.Env):
    observation_space = SPACE
    action_space = gym.spaces.Box(-1.0, 1.0, (22,), np.float32)

    def reset(self, *, seed=None, options=None):
        return SPACE.sample(), {}

    def step(self, action):
        return SPACE.sample(), 0.0, False, False, {}


def test_dex_train_ppo_starts_from_the_pretrained_backbone(tmp_path):
    """`build_ppo` (what dex train runs): the point branch of the PPO policy is the backbone's,
    after SB3's orthogonal init (which would otherwise have replaced it)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from stages.rl.config import RLSettings
    from stages.rl.trainer import build_ppo

    net, path = _model(tmp_path)
    model = build_ppo(DummyVecEnv([_SpaceEnv]), RLSettings(n_envs=1), path, seed=0)
    obs = _obs(1)
    with torch.no_grad():
        cloud = torch.cat([obs["points"], obs["imagined"]], dim=1)
        expected = net.backbone(cloud * net.cfg.input_scale).max(1).values
        torch.testing.assert_close(model.policy.features_extractor(obs)[:, :256], expected,
                                   atol=1e-5, rtol=1e-5)
    scratch = build_ppo(DummyVecEnv([_SpaceEnv]), RLSettings(n_envs=1), None, seed=0)
    with torch.no_grad():
        assert not torch.allclose(scratch.policy.features_extractor(obs)[:, :256], expected)
