"""The composed world: placement, labels on real scenes, fast vs rendered clouds, determinism."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from stages.sim.bullet import p
from stages.sim.cameras import initial_camera, rl_camera
from stages.sim.layout import TASKS, PointLabel
from stages.sim.objects import get_instance
from stages.sim.scene import capture_demo_scene, placement_rng
from stages.sim.world import HOME_QPOS, World


@pytest.fixture(scope="module", params=TASKS)
def world(request):
    task = request.param
    inst = get_instance(task, "test", 1)
    w = World(task, inst)
    xyz, yaw = inst.sample_placement(placement_rng(task, "test", 1, 0))
    w.place_object(xyz, yaw)
    w.robot.reset_joints(HOME_QPOS)
    w.placed = (xyz, yaw)
    yield w
    w.close()


def test_placement_round_trip(world):
    xyz, yaw = world.placed
    pos, quat = world.object_pose()
    np.testing.assert_allclose(pos, xyz, atol=1e-6)
    assert p.getEulerFromQuaternion(quat)[2] == pytest.approx(np.arctan2(np.sin(yaw), np.cos(yaw)), abs=1e-6)
    assert world.progress() == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("camera", ["rl", "initial"])
def test_fast_cloud_matches_rendered_cloud(world, camera):
    cam = rl_camera(world.task) if camera == "rl" else initial_camera(world.task, target=world.placed[0])
    fast, fast_lab = world.cloud(cam, fast=True)
    ref, ref_lab = world.cloud(cam, fast=False)
    ref_keep = ref_lab != PointLabel.BACKGROUND  # the fast sensor leaves out table and pedestal
    ref, ref_lab = ref[ref_keep], ref_lab[ref_keep]
    assert len(fast) > 100 and len(ref) > 100
    d_fast, i_fast = cKDTree(ref).query(fast)
    d_ref, _ = cKDTree(fast).query(ref)
    assert np.median(d_fast) < 0.003 and np.median(d_ref) < 0.003
    assert np.mean(fast_lab == ref_lab[i_fast]) > 0.95
    for label in (PointLabel.OBJECT_BODY, PointLabel.FUNCTIONAL_PART):
        assert (fast_lab == label).any(), f"{camera} camera sees no {label.name}"


def test_functional_points_lie_on_the_functional_link(world):
    pts, lab = world.cloud(initial_camera(world.task, target=world.placed[0]))
    func = pts[lab == PointLabel.FUNCTIONAL_PART][::25]
    body = pts[lab == PointLabel.OBJECT_BODY][::25]
    probe = p.createCollisionShape(p.GEOM_SPHERE, radius=1e-4, physicsClientId=world.client)
    probe_body = p.createMultiBody(0, probe, basePosition=[0, 0, 5], physicsClientId=world.client)

    def distance_to_functional(point) -> float:
        p.resetBasePositionAndOrientation(probe_body, (point + world.base_pos).tolist(), (0, 0, 0, 1),
                                          physicsClientId=world.client)
        best = np.inf
        for link in world.functional_links:
            hits = p.getClosestPoints(probe_body, world.object_id, 0.05, -1, link, physicsClientId=world.client)
            best = min([best, *[h[8] for h in hits]])
        return best

    try:
        d_func = np.array([distance_to_functional(q) for q in func])
        d_body = np.array([distance_to_functional(q) for q in body])
    finally:
        p.removeBody(probe_body, physicsClientId=world.client)
    # Visual and collision shapes may differ a little (convex pieces): a few millimetres.
    assert np.median(d_func) < 0.004 and np.quantile(d_func, 0.9) < 0.01
    assert np.median(d_body) > np.median(d_func)


def test_scene_snapshot_is_deterministic():
    a = capture_demo_scene("faucet", "train", 2, seed=5)
    b = capture_demo_scene("faucet", "train", 2, seed=5)
    c = capture_demo_scene("faucet", "train", 2, seed=6)
    np.testing.assert_array_equal(a.rl_points, b.rl_points)
    np.testing.assert_array_equal(a.initial_points, b.initial_points)
    assert not np.allclose(a.object_xyz, c.object_xyz)
    assert a.rl_points.shape == (512, 3) and a.imagined_points.shape == (96, 3)
