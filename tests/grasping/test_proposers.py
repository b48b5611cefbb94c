"""The proposer registry and backends: antipodal on real and synthetic scenes, the optional ones."""

from __future__ import annotations

import sys
import types
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial import cKDTree

from stages.core.errors import ConfigError, DexError, UnknownNameError
from stages.grasping.grasp_array import GraspSet, ParallelJawGripper
from stages.grasping.proposers import (
    GraspScene,
    check_contacts,
    check_proposer,
    get_proposer,
    proposer_names,
    read_grasp_scenes,
)
from stages.grasping.proposers import contact_graspnet as cgn
from stages.grasping.proposers.antipodal import AntipodalConfig, AntipodalProposer, DepthImage
from stages.sim.layout import TASKS

ON_PART_M = 0.015


def _one_scene(path: Path) -> GraspScene:
    return read_grasp_scenes(path)[1][0]


def _check_valid(grasps: GraspSet, scene: GraspScene) -> None:
    """Orthonormal, right-handed, widths within the gripper's, centres on the functional part."""
    R = grasps.rotation.astype(float)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    assert np.all((grasps.width_m >= 0) & (grasps.width_m <= 0.1))
    assert np.all((grasps.score >= 0) & (grasps.score <= 1))
    assert np.all(np.diff(grasps.score) <= 0)
    gap = cKDTree(scene.functional_part).query(grasps.translation.astype(float))[0]
    assert gap.max() < ON_PART_M, gap.max()


def test_registry_lists_every_backend_default_first() -> None:
    assert proposer_names() == ("antipodal", "anygrasp", "contact-graspnet")
    assert check_proposer("contact-graspnet") == "contact-graspnet"
    with pytest.raises(UnknownNameError, match="expected one of antipodal, anygrasp, contact-graspnet"):
        get_proposer("graspnet")


def test_contacts_sets_the_antipodal_samplers_first_contacts(make_scenes) -> None:
    assert get_proposer("antipodal").config.num_contacts == AntipodalConfig().num_contacts == 128
    many = get_proposer("antipodal", contacts=1024)
    assert many.config.num_contacts == 1024
    assert many.config.friction_coef == AntipodalConfig().friction_coef
    # More first contacts cover more of the lid: more grasps survive before the cut, and every
    # one still lies on the part.
    scene = _one_scene(make_scenes("laptop"))
    few = get_proposer("antipodal", contacts=16).propose(scene, max_grasps=1000, seed=0)
    lots = many.propose(scene, max_grasps=1000, seed=0)
    assert len(lots) > len(few) > 0
    _check_valid(lots, scene)
    with pytest.raises(ConfigError, match="--contacts must be at least 1"):
        check_contacts("antipodal", 0)
    with pytest.raises(ConfigError, match="leave it out with --proposer anygrasp"):
        get_proposer("anygrasp", contacts=64)
    assert check_contacts("anygrasp", None) is None


@pytest.mark.parametrize("task", TASKS)
def test_antipodal_grasps_lie_on_the_functional_part_of_real_scenes(make_scenes, task: str) -> None:
    scene = _one_scene(make_scenes(task))
    proposer = get_proposer("antipodal")
    grasps = proposer.propose(scene, max_grasps=40, seed=3)
    assert 5 <= len(grasps) <= 40
    _check_valid(grasps, scene)
    again = proposer.propose(scene, max_grasps=40, seed=3)
    np.testing.assert_array_equal(again.to_array(), grasps.to_array())
    other = proposer.propose(scene, max_grasps=40, seed=4)
    assert other.to_array().shape != grasps.to_array().shape or not np.array_equal(
        other.to_array(), grasps.to_array())


def test_antipodal_grasps_the_bar_handle_with_observed_pairs(make_box_handle_scene, bar_handle) -> None:
    bar_centre, bar_half = bar_handle
    scene = _one_scene(make_box_handle_scene())
    grasps = AntipodalProposer().propose(scene, max_grasps=50, seed=0)
    assert len(grasps) >= 5
    _check_valid(grasps, scene)
    # On the bar, between its posts, and as wide as the 1 cm bar plus the fingers' clearance.
    offset = np.abs(grasps.translation - bar_centre)
    assert np.all(offset <= bar_half + 0.005)
    assert np.all((grasps.width_m > 0.012) & (grasps.width_m < 0.035))
    # Every side of the bar is in this cloud, so the contacts on both sides are seen and the
    # best pairs score higher than a hidden-back pair can.
    assert grasps.score[0] > 0.7
    # No scene point is inside a finger or the palm, and nothing but the bar between the fingers.
    gripper = ParallelJawGripper()
    for g in grasps:
        local = (scene.points - g.translation[0]) @ g.rotation[0].astype(float)
        body, region = gripper.distances(local, g.width_m[0], g.depth_m[0])
        assert not np.any(body == 0)
        assert not np.any((region == 0) & ~scene.functional_mask)
        assert np.sum((region == 0) & scene.functional_mask) > 0


def test_antipodal_tolerates_a_mask_that_misses_the_bar_edges(make_box_handle_scene, bar_handle) -> None:
    """A segmenter that leaves the bar's edges out (2.5 mm in from every edge) would, counting them
    as obstacles between the fingers, reject every grasp; within a voxel of the part they may be
    there, and the grasps still hold only the bar."""
    bar_centre, bar_half = bar_handle
    scene = _one_scene(make_box_handle_scene())
    local = np.abs(scene.points - bar_centre)
    edges = np.sum(local > bar_half - 0.0025, axis=1) >= 2
    eroded = GraspScene(scene.points, scene.functional_mask & ~edges, scene.camera_pose,
                        scene.camera_K, scene.image_size)
    assert (scene.functional_mask & edges).sum() > 500  # most of a 1 cm bar's points are edges
    strict = AntipodalProposer(AntipodalConfig(part_dilation_m=0.0))
    assert len(strict.propose(eroded, max_grasps=50, seed=0)) == 0
    grasps = AntipodalProposer().propose(eroded, max_grasps=50, seed=0)
    assert AntipodalConfig().part_dilation_m == pytest.approx(0.005)
    assert len(grasps) >= 5
    assert np.all(np.abs(grasps.translation - bar_centre) <= bar_half + 0.005)
    gripper = ParallelJawGripper()
    for g in grasps:
        between = gripper.distances((scene.points - g.translation[0]) @ g.rotation[0].astype(float),
                                    g.width_m[0], g.depth_m[0])[1] == 0
        assert np.all(scene.functional_mask[between])  # in truth nothing but the bar is there


def test_antipodal_does_not_reach_in_from_where_the_camera_cannot_see(make_scenes) -> None:
    scene = _one_scene(make_scenes("laptop"))
    grasps = AntipodalProposer().propose(scene, max_grasps=100, seed=0)
    gripper = ParallelJawGripper()
    palm = grasps.translation - grasps.rotation[:, :, 0] * (gripper.palm_offset_m + gripper.palm_thickness_m / 2)
    assert not DepthImage(scene).hidden(palm.astype(float), 0.01).any()
    # A lid is grasped at its edges: through its thickness, the palm out past the edge.
    assert np.all(np.abs(grasps.rotation[:, 2, 1]) > 0.7)  # closing axis near the lid's normal


def test_antipodal_without_a_functional_part_proposes_nothing(make_box_handle_scene) -> None:
    scene = _one_scene(make_box_handle_scene())
    empty = GraspScene(scene.points, np.zeros(len(scene.points), bool), scene.camera_pose,
                       scene.camera_K, scene.image_size)
    assert len(AntipodalProposer().propose(empty, max_grasps=10, seed=0)) == 0


# The pure-torch ops that stand in for torch-geometric's compiled fps, radius and knn.

def test_fps_takes_ceil_ratio_points_farthest_first() -> None:
    pos = torch.as_tensor(np.random.default_rng(0).uniform(size=(500, 3)), dtype=torch.float32)
    idx = cgn.fps(pos, torch.zeros(500, dtype=torch.long), ratio=0.1)
    assert len(idx) == 50 and idx[0] == 0 and len(set(idx.tolist())) == 50
    p = pos.numpy().astype(float)
    for k in (1, 10, 49):  # each sample is the farthest point from the ones before it
        d = np.min(np.linalg.norm(p[:, None] - p[idx[:k].numpy()][None], axis=2), axis=1)
        assert np.isclose(d[idx[k]], d.max())
    two = cgn.fps(pos, torch.arange(500) // 250, ratio=0.02)
    assert two.tolist()[:5] == cgn.fps(pos[:250], None, 0.02).tolist() and two[5] == 250


def test_radius_keeps_the_first_neighbours_in_index_order() -> None:
    rng = np.random.default_rng(1)
    x = torch.as_tensor(rng.uniform(size=(1500, 3)), dtype=torch.float32)
    y = x[:700:7]
    row, col = cgn.radius(x, y, 0.2, max_num_neighbors=16)
    d = torch.cdist(y, x).numpy()
    for i in range(len(y)):
        expected = np.flatnonzero(d[i] < 0.2)[:16]
        np.testing.assert_array_equal(col[row == i].numpy(), expected)


def test_knn_finds_the_k_nearest() -> None:
    rng = np.random.default_rng(2)
    x = torch.as_tensor(rng.uniform(size=(800, 3)), dtype=torch.float32)
    y = torch.as_tensor(rng.uniform(size=(600, 3)), dtype=torch.float32)
    row, col = cgn.knn(x, y, 3)
    assert row.tolist() == np.repeat(np.arange(600), 3).tolist()
    nearest = np.sort(np.argsort(torch.cdist(y, x).numpy(), axis=1)[:, :3], axis=1)
    np.testing.assert_array_equal(np.sort(col.numpy().reshape(600, 3), axis=1), nearest)


# The optional backends.

def test_contact_graspnet_says_what_to_install(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "cgn_pytorch", None)
    monkeypatch.setitem(sys.modules, "cgn_pytorch.pointnet2", None)
    with pytest.raises(DexError, match=r"pip install --no-deps cgn-pytorch") as info:
        get_proposer("contact-graspnet")
    assert "\n" not in str(info.value)


def test_contact_graspnet_proposes_on_the_functional_part(make_scenes) -> None:
    # A broken install (torch-geometric without its own dependencies) skips too.
    pytest.importorskip("torch_geometric", exc_type=ImportError)
    pytest.importorskip("cgn_pytorch", exc_type=ImportError)
    scene = _one_scene(make_scenes("faucet"))
    proposer = get_proposer("contact-graspnet")
    grasps = proposer.propose(scene, max_grasps=20, seed=0)
    assert len(grasps) >= 1
    _check_valid(grasps, scene)


class _FakeCGN:
    """Stands in for the network (which needs the cgn extra): for each farthest-point centre it
    returns the Panda pose of the nearest of ``grasps`` (graspnet frame), confident (logit +5)
    on the functional part and not (-5) elsewhere."""

    def __init__(self, grasps: GraspSet, mean_holder: list, functional: np.ndarray) -> None:
        self.grasps, self.mean_holder, self.functional = grasps, mean_holder, functional

    def __call__(self, x, pcd_poses, batch, idxs, gripper_depth, gripper_width):
        centres = pcd_poses[idxs].numpy().astype(float)
        mean = self.mean_holder[0]
        g = self.grasps
        nearest = cKDTree(g.translation.astype(float) - mean).query(centres)[1]
        R = g.rotation.astype(float)[nearest]
        a, c = R[:, :, 0], R[:, :, 1]  # graspnet: x approach, y closing
        panda = np.tile(np.eye(4), (len(nearest), 1, 1))
        panda[:, :3, 0], panda[:, :3, 1], panda[:, :3, 2] = c, R[:, :, 2], a
        depth = cgn.ContactGraspNetConfig().depth_m
        panda[:, :3, 3] = g.translation.astype(float)[nearest] - mean - (cgn.PANDA_DEPTH_M - depth) * a
        logits = np.where(self.functional[idxs.numpy()], 5.0, -5.0)
        return None, torch.as_tensor(panda), torch.as_tensor(logits), None, None, None


def test_contact_graspnet_adapter_turns_network_poses_into_valid_grasps(make_box_handle_scene) -> None:
    """The backend's own code (frames, cloud subsampling, widths measured from the cloud, the
    collision filter, the functional-part filter) with the network replaced: this runs without
    the extra, so the adapter is tested everywhere the suite runs."""
    scene = _one_scene(make_box_handle_scene())
    truth = AntipodalProposer().propose(scene, max_grasps=50, seed=0)
    proposer = object.__new__(cgn.ContactGraspNetProposer)
    proposer.config = cgn.ContactGraspNetConfig(max_points=len(scene.points))  # no subsampling
    proposer.model = _FakeCGN(truth, [scene.points.mean(axis=0)], scene.functional_mask)
    grasps = proposer.propose(scene, max_grasps=30, seed=0)
    assert 5 <= len(grasps) <= 30
    _check_valid(grasps, scene)
    # each comes back in the frame it went in (rotation exact; centre re-centred on the part)
    rot = truth.rotation.astype(float).reshape(len(truth), 9)
    for g in grasps:
        assert np.min(np.abs(rot - g.rotation[0].astype(float).reshape(9)).max(axis=1)) < 1e-5
    assert np.all((grasps.width_m > 0.012) & (grasps.width_m < 0.04))  # the 1 cm bar + clearance
    np.testing.assert_array_equal(proposer.propose(scene, max_grasps=30, seed=0).to_array(),
                                  grasps.to_array())


def test_anygrasp_says_what_is_missing(monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "gsnet", None)
    with pytest.raises(DexError, match=r"AnyGrasp SDK \(`from gsnet import AnyGrasp`") as info:
        get_proposer("anygrasp")
    assert "\n" not in str(info.value) and "--proposer antipodal" in str(info.value)


class _FakeGraspGroup:
    """graspnetAPI's GraspGroup, as far as the adapter uses it."""

    def __init__(self, array: np.ndarray) -> None:
        self.grasp_group_array = array

    def __len__(self) -> int:
        return len(self.grasp_group_array)

    def nms(self) -> _FakeGraspGroup:
        return self

    def sort_by_score(self) -> _FakeGraspGroup:
        order = np.argsort(-self.grasp_group_array[:, 0], kind="stable")
        return _FakeGraspGroup(self.grasp_group_array[order])


def test_anygrasp_adapter_returns_robot_frame_grasps_on_the_part(monkeypatch, make_box_handle_scene,
                                                               bar_handle) -> None:
    bar_centre, _ = bar_handle
    scene = _one_scene(make_box_handle_scene())
    T_cam_robot = np.linalg.inv(scene.camera_pose)
    on_bar, off_bar = np.eye(4), np.eye(4)
    on_bar[:3, 3], off_bar[:3, 3] = bar_centre, bar_centre + [0.0, 0.0, 0.2]
    in_camera = GraspSet.from_poses(T_cam_robot @ np.stack([off_bar, on_bar]), width_m=0.03,
                                    score=[0.9, 0.4])
    calls = {}

    class FakeAnyGrasp:
        def __init__(self, cfgs) -> None:
            calls["cfgs"] = cfgs

        def load_net(self) -> None:
            calls["loaded"] = True

        def get_grasp(self, points, colors, lims, **kwargs):
            calls.update(points=points, colors=colors, lims=lims, **kwargs)
            return _FakeGraspGroup(in_camera.to_array()), None

    monkeypatch.setitem(sys.modules, "gsnet", types.SimpleNamespace(AnyGrasp=FakeAnyGrasp))
    monkeypatch.delenv("DEX_ANYGRASP_CHECKPOINT", raising=False)
    with pytest.raises(DexError, match="DEX_ANYGRASP_CHECKPOINT"):
        get_proposer("anygrasp")
    monkeypatch.setenv("DEX_ANYGRASP_CHECKPOINT", "/sdk/checkpoint_detection.tar")
    grasps = get_proposer("anygrasp").propose(scene, max_grasps=10, seed=0)
    assert calls["loaded"] and calls["cfgs"].max_gripper_width <= 0.1
    assert calls["collision_detection"] and calls["apply_object_mask"] and not calls["dense_grasp"]
    np.testing.assert_allclose(calls["points"], scene.points_in_camera(), atol=1e-5)
    assert calls["points"].dtype == np.float32 and len(calls["lims"]) == 6
    assert len(grasps) == 1  # the grasp off the bar is dropped
    np.testing.assert_allclose(grasps.poses()[0], on_bar, atol=1e-5)
