"""PointNets: shapes, the exact gather max-pool, the split head, chunked inference."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.nn import functional as F

from stages.core.errors import ConfigError, UnknownNameError
from stages.nets.pointnet import (
    PRESETS,
    PointMLP,
    PointNetSeg,
    SegNetConfig,
    SmallPointNet,
    max_pooled,
    predict_points,
    preset,
)

torch.set_num_threads(1)


def test_smallpn_is_dexarts_point_branch():
    net = SmallPointNet()
    layers = list(net.mlp.net)
    assert [type(m) for m in layers] == [torch.nn.Linear, torch.nn.GELU, torch.nn.Linear]
    assert (layers[0].in_features, layers[0].out_features, layers[2].out_features) == (3, 64, 256)
    x = torch.randn(2, 50, 3)
    expected = layers[2](F.gelu(layers[0](x))).max(dim=1).values
    with torch.no_grad():
        torch.testing.assert_close(net(x), expected)
    assert net(x).shape == (2, 256)


@pytest.mark.parametrize("dims", [(3, 64, 256), (3, 16, 32, 8), (5, 7)])
def test_gather_max_pool_has_the_same_value_and_gradient(dims):
    torch.manual_seed(0)
    mlp = PointMLP(dims)
    x = torch.randn(3, 40, dims[0], requires_grad=True)
    w = torch.randn(3, dims[-1])
    grads = []
    for gather in (False, True):
        mlp.zero_grad()
        x.grad = None
        out = max_pooled(mlp, x, gather=gather)
        (out * w).sum().backward()
        grads.append((out.detach(), x.grad.clone(), [p.grad.clone() for p in mlp.parameters()]))
    (v0, gx0, gp0), (v1, gx1, gp1) = grads
    torch.testing.assert_close(v1, v0, atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(gx1, gx0, atol=1e-6, rtol=1e-6)
    for a, b in zip(gp1, gp0, strict=True):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("n_points", [1, 31, 32, 50, 608])
def test_winner_search_finds_argmax_first_maximum(n_points):
    """The two-level winner search picks torch's argmax (the first maximum), ties included."""
    from stages.nets.pointnet import _block_max

    torch.manual_seed(1)
    mlp = PointMLP((3, 16, 24))
    x = torch.randn(11, n_points, 3)
    x[:, n_points // 2] = x[:, 0]  # a tie between two points of each cloud
    with torch.no_grad():
        expected = mlp(x).argmax(dim=1)
        torch.testing.assert_close(_block_max(mlp, x, winners=True), expected, rtol=0, atol=0)
        torch.testing.assert_close(_block_max(mlp, x, winners=False), mlp(x).max(dim=1).values)


def test_split_head_is_the_concatenated_linear():
    net = PointNetSeg(preset("pointnet", 3))
    x = torch.randn(2, 30, 3)
    with torch.no_grad():
        centred = (x - x.mean(1, keepdim=True)) * net.cfg.input_scale
        local = net.backbone(centred)
        glob = net.global_mlp(F.gelu(local)).max(1).values
        cat = torch.cat([F.gelu(local), glob[:, None].expand(-1, 30, -1)], dim=-1)
        weight = torch.cat([net.head_local.weight, net.head_global.weight], dim=1)
        expected = net.head(F.gelu(cat @ weight.T + net.head_local.bias))
        torch.testing.assert_close(net(x), expected, atol=1e-5, rtol=1e-5)


def test_gather_does_not_change_the_segmentation_net():
    torch.manual_seed(0)
    net = PointNetSeg(preset("pointnet", 2))
    x = torch.randn(2, 64, 3)
    plain = PointNetSeg(net.cfg, gather_max=False)
    plain.load_state_dict(net.state_dict())
    torch.testing.assert_close(net(x), plain(x), atol=1e-5, rtol=1e-5)


def test_centring_makes_the_net_translation_invariant():
    net = PointNetSeg(preset("pointnet", 2))
    x = torch.randn(1, 100, 3) * 0.1
    with torch.no_grad():
        torch.testing.assert_close(net(x), net(x + torch.tensor([0.3, -0.2, 0.1])), atol=1e-4, rtol=1e-4)


def test_point_branch_is_the_backbone_on_unscaled_points():
    net = PointNetSeg(preset("smallpn", 4))
    assert net.cfg.input_scale != 1.0
    branch = net.point_branch()
    x = torch.randn(2, 77, 3)
    with torch.no_grad():
        torch.testing.assert_close(branch(x), net.backbone(x * net.cfg.input_scale).max(1).values,
                                   atol=1e-5, rtol=1e-5)
    with pytest.raises(ConfigError, match="centres"):
        PointNetSeg(preset("pointnet", 2)).point_branch()


def test_predict_points_labels_every_point_in_chunks():
    class XSign(torch.nn.Module):
        """Class 1 where x > 0; records the cloud sizes it is given."""

        cfg = SegNetConfig("toy", 2, (4,), (), (4,), center=False)
        sizes: list[tuple[int, ...]] = []

        def forward(self, pts):
            self.sizes.append(tuple(pts.shape))
            return torch.stack([-pts[..., 0], pts[..., 0]], dim=-1)

    pts = np.random.default_rng(0).normal(size=(1000, 3)).astype(np.float32)
    toy = XSign()
    pred = predict_points(toy, pts, chunk=128, rng=np.random.default_rng(1), batch_size=3)
    np.testing.assert_array_equal(pred, (pts[:, 0] > 0).astype(int))
    assert sum(s[0] for s in toy.sizes) == 8 and all(s[1] == 128 for s in toy.sizes)
    assert predict_points(toy, pts[:0], chunk=128, rng=np.random.default_rng(1)).shape == (0,)


def test_presets_and_config_errors():
    assert PRESETS["smallpn"].backbone == (64, 256) and not PRESETS["smallpn"].center
    cfg = preset("pointnet", 2)
    assert SegNetConfig.from_meta({**cfg.__dict__}) == cfg
    with pytest.raises(UnknownNameError, match="expected one of pointnet, smallpn"):
        preset("pointnet2", 2)
    with pytest.raises(ConfigError):
        SegNetConfig("bad", 1, (8,), (), (8,), center=False)
