"""The hand's collision model (URDF shapes, FK in the palm-centre frame) and the python-fcl check;
the arm's convex collision pieces against a cloud, compared with pybullet."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from stages.grasping.collision import (
    ARM_CHECKED_LINKS,
    FINGERTIP_RADIUS_M,
    ArmCloudChecker,
    CloudCollisionChecker,
    HandModel,
    hand_collision_shapes,
    points_in_box,
    shape_bounding_radius,
    shape_lowest_z,
    voxel_downsample,
)
from stages.sim.robots.kinematics import (
    ARM_LOWER,
    ARM_UPPER,
    HAND_LOWER,
    HAND_UPPER,
    PALM_CENTER_LINK,
    ROBOT_URDF,
    TIP_LINK_NAMES,
    HandArmKinematics,
)

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model() -> HandModel:
    return HandModel()


def box_surface(centre, half, spacing: float) -> np.ndarray:
    """Points on the six faces of a box, about ``spacing`` apart."""
    centre, half = np.asarray(centre, float), np.asarray(half, float)
    faces = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        gu = np.linspace(-half[u], half[u], int(2 * half[u] / spacing) + 2)
        gv = np.linspace(-half[v], half[v], int(2 * half[v] / spacing) + 2)
        uu, vv = np.meshgrid(gu, gv, indexing="ij")
        for sign in (-1.0, 1.0):
            face = np.zeros((uu.size, 3))
            face[:, axis], face[:, u], face[:, v] = sign * half[axis], uu.ravel(), vv.ravel()
            faces.append(face + centre)
    return np.concatenate(faces)


def penetration(points: np.ndarray, shapes, poses: np.ndarray, margin: float) -> float:
    """How deep the deepest point lies inside any inflated shape (negative: clear by that much).

    Boxes are inflated with sharp corners, as the fcl check inflates them.
    """
    deepest = -np.inf
    for shape, pose in zip(shapes, poses, strict=True):
        local = (points - pose[:3, 3]) @ pose[:3, :3]
        half = np.array(shape.half_extents)
        if shape.kind == "box":
            depth = (margin - (np.abs(local) - half)).min(axis=1)
        else:
            z = np.clip(local[:, 2], -half[2], half[2])
            axis_point = np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1)
            depth = half[0] + margin - np.linalg.norm(local - axis_point, axis=1)
        deepest = max(deepest, float(depth.max()))
    return deepest


def test_shapes_follow_the_urdf():
    shapes = hand_collision_shapes()
    assert len(shapes) == 21  # palm, 4 links x 4 fingers, a capsule tip on each distal link
    # The composed robot carries the hand verbatim: both files give the same model.
    for a, b in zip(hand_collision_shapes(ROBOT_URDF), shapes, strict=True):
        assert (a.link, a.kind, a.half_extents) == (b.link, b.kind, b.half_extents)
        np.testing.assert_array_equal(a.origin, b.origin)
    palm = shapes[0]
    assert palm.link == "palm" and palm.kind == "box"
    np.testing.assert_allclose(palm.half_extents, (0.0204, 0.0565, 0.0475))
    np.testing.assert_allclose(palm.origin[:3, 3], (-0.0093, 0.0, -0.0475))
    capsules = [s for s in shapes if s.kind == "capsule"]
    assert [s.link for s in capsules] == ["ff_distal", "mf_distal", "rf_distal", "th_distal"]
    assert all(s.half_extents[0] == FINGERTIP_RADIUS_M for s in capsules)
    assert capsules[-1].half_extents[2] == pytest.approx(0.008)
    np.testing.assert_allclose(capsules[-1].origin[:3, 3], (0.0, 0.0, 0.035))


def test_hand_model_agrees_with_the_robot_model(model):
    rng = np.random.default_rng(0)
    hand = rng.uniform(HAND_LOWER, HAND_UPPER, size=(5, 16))
    arm = rng.uniform(-1.0, 1.0, size=(5, 6))
    kinematics = HandArmKinematics()
    frames = kinematics.frames(torch.tensor(np.concatenate([arm, hand], 1)),
                               [PALM_CENTER_LINK, *TIP_LINK_NAMES, "palm"])
    to_center = torch.linalg.inv(frames[PALM_CENTER_LINK])
    want = torch.stack([(to_center @ frames[n])[:, :3, 3] for n in TIP_LINK_NAMES], dim=1)
    tips, shapes = model.tips_and_shapes(torch.tensor(hand))
    np.testing.assert_allclose(tips.numpy(), want.numpy(), atol=1e-9)
    np.testing.assert_allclose(model.tip_positions(torch.tensor(hand)).numpy(), want.numpy(), atol=1e-9)
    palm_shape = (to_center @ frames["palm"]).numpy() @ model.shapes[0].origin
    np.testing.assert_allclose(shapes[:, 0].numpy(), palm_shape, atol=1e-9)


def test_box_cloud_flags_a_hand_inside_and_passes_one_clear(model):
    cloud = box_surface((0.5, 0.0, 0.1), (0.06, 0.06, 0.06), 0.003)
    checker = CloudCollisionChecker(cloud, model.shapes, margin_m=0.003)
    local = model.shape_poses(torch.zeros(1, 16, dtype=torch.float64)).numpy()[0]
    inside, clear = np.eye(4), np.eye(4)
    inside[:3, 3] = (0.5, 0.0, 0.1)
    clear[:3, 3] = (0.5, 0.0, 0.5)
    poses = np.stack([inside @ local, clear @ local])
    assert checker.collides(poses).tolist() == [True, False]
    assert penetration(cloud, model.shapes, poses[1], 0.003) < 0


def test_margin_decides_a_near_miss(model):
    local = model.shape_poses(torch.zeros(1, 16, dtype=torch.float64)).numpy()[0]
    palm = local[0]  # the palm box, in the palm-centre frame
    back = palm[:3, 3] - palm[:3, 0] * (model.shapes[0].half_extents[0] + 0.002)
    point = back[None]  # 2 mm behind the palm's back face, nothing else of the hand near it
    assert penetration(point, model.shapes, local, 0.0) == pytest.approx(-0.002, abs=1e-6)
    for margin, hit in ((0.003, True), (0.001, False)):
        checker = CloudCollisionChecker(point, model.shapes, margin_m=margin, voxel_m=0.0)
        assert checker.collides(local[None]).tolist() == [hit]


def test_fcl_check_matches_an_exact_point_check(model):
    cloud = np.concatenate([box_surface((0.5, 0.0, 0.1), (0.05, 0.08, 0.04), 0.003),
                            box_surface((0.5, 0.0, -0.001), (0.2, 0.2, 0.001), 0.004)])
    checker = CloudCollisionChecker(cloud, model.shapes, margin_m=0.003)
    rng = np.random.default_rng(1)
    hand = rng.uniform(HAND_LOWER, HAND_UPPER, size=(60, 16))
    local = model.shape_poses(torch.tensor(hand)).numpy()
    palm = np.tile(np.eye(4), (60, 1, 1))
    palm[:, :3, :3] = np.linalg.qr(rng.normal(size=(60, 3, 3)))[0]
    palm[:, :3, 3] = (0.5, 0.0, 0.1) + rng.uniform(-0.2, 0.2, size=(60, 3))
    poses = palm[:, None] @ local
    hits = checker.collides(poses)
    depth = np.array([penetration(cloud, model.shapes, p, 0.003) for p in poses])
    assert 10 < hits.sum() < 50  # both verdicts occur
    # Voxels keep one point in 4 mm and a point is a 1 mm triangle: the verdicts may differ
    # only for points within a millimetre or two of an inflated shape's surface.
    unsure = np.abs(depth) < 0.002
    assert np.all(hits[~unsure] == (depth[~unsure] > 0))


def test_empty_cloud_collides_with_nothing(model):
    checker = CloudCollisionChecker(np.zeros((0, 3)), model.shapes)
    local = model.shape_poses(torch.zeros(2, 16, dtype=torch.float64)).numpy()
    assert checker.collides(local).tolist() == [False, False]


def test_lowest_z_and_bounding_radius_hold_every_shape(model):
    rng = np.random.default_rng(2)
    hand = rng.uniform(HAND_LOWER, HAND_UPPER, size=(10, 16))
    poses = model.shape_poses(torch.tensor(hand)).numpy()
    radius = shape_bounding_radius(model.shapes)
    for k in range(len(poses)):
        lowest = np.inf
        for s, shape in enumerate(model.shapes):
            half = np.array(shape.half_extents)
            if shape.kind == "box":
                signs = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)])
                corners = signs * half
                world = corners @ poses[k, s, :3, :3].T + poses[k, s, :3, 3]
                low = world[:, 2].min()
                far = np.linalg.norm(corners, axis=1).max()
            else:
                ends = np.array([[0, 0, -half[2]], [0, 0, half[2]]]) @ poses[k, s, :3, :3].T
                low = (ends[:, 2] + poses[k, s, 2, 3]).min() - half[0]
                far = half[2] + half[0]
            lowest = min(lowest, low)
            assert radius[s] == pytest.approx(far)
        assert shape_lowest_z(model.shapes, poses[k : k + 1])[0] == pytest.approx(lowest)


def test_voxel_downsample_and_box_filter():
    points = np.array([[0.0001, 0.0, 0.0], [0.0009, 0.0002, 0.0], [0.0031, 0.0, 0.0], [0.5, 0.5, 0.5]])
    kept = voxel_downsample(points, 0.002)
    np.testing.assert_array_equal(kept, points[[0, 2, 3]])  # the first point of each voxel
    np.testing.assert_array_equal(voxel_downsample(points, 0.0), points)
    inside = points_in_box(points, np.array([-0.1, -0.1, -0.1]), np.array([0.1, 0.1, 0.1]))
    assert len(inside) == 3


def test_arm_cloud_check_agrees_with_pybullet() -> None:
    """Points inside the xArm's moving links (link2 to link6) by pybullet (its V-HACD pieces) are
    the ones the checker flags, outside a 3 mm band around the surface (pybullet's margin)."""
    from stages.grasping.ik import ArmIK
    from stages.sim.bullet import p
    from stages.sim.robots.xarm_allegro import Robot

    ik = ArmIK()
    rng = np.random.default_rng(0)
    client = p.connect(p.DIRECT)
    try:
        robot = Robot.load(client, base_pos=(0.0, 0.0, 0.0))
        probe = p.createMultiBody(0, p.createCollisionShape(p.GEOM_SPHERE, radius=1e-4,
                                                            physicsClientId=client),
                                  physicsClientId=client)
        links = [robot.link_index(name) for name in ARM_CHECKED_LINKS]
        for _ in range(2):
            q = rng.uniform(np.maximum(ARM_LOWER, -2.0), np.minimum(ARM_UPPER, 2.0))
            robot.reset_joints(np.concatenate([q, np.zeros(16)]))
            poses = ik.link_poses(q[None])
            points = poses["link3"][0, :3, 3] + rng.uniform(-0.3, 0.3, size=(800, 3))
            ours = np.array([ArmCloudChecker(pt[None], margin_m=0.0, voxel_m=0.0).collides(poses)[0]
                             for pt in points])
            distance = np.ones(len(points))
            for i, pt in enumerate(points):
                p.resetBasePositionAndOrientation(probe, pt.tolist(), [0, 0, 0, 1], physicsClientId=client)
                for link in links:
                    for hit in p.getClosestPoints(robot.body_id, probe, 0.05, linkIndexA=link,
                                                  physicsClientId=client):
                        distance[i] = min(distance[i], hit[8])
            clear = np.abs(distance) > 0.003
            assert (distance < 0).sum() >= 10  # the sample does reach into the arm
            np.testing.assert_array_equal(ours[clear], distance[clear] < 0)
            # One checker over the whole cloud says the same as the points one by one.
            assert ArmCloudChecker(points, margin_m=0.0, voxel_m=0.0).collides(poses)[0] == ours.any()
    finally:
        p.disconnect(client)


def test_arm_cloud_check_margin_and_batch() -> None:
    from stages.grasping.ik import ArmIK

    ik = ArmIK()
    q = np.array([[0.0, 0.2, -1.0, 0.0, 0.8, 0.0], [0.6, 0.2, -1.0, 0.0, 0.8, 0.0]])
    poses = ik.link_poses(q)
    link4 = poses["link4"][0, :3, 3]
    inside = ArmCloudChecker(link4[None], margin_m=0.0, voxel_m=0.0).collides(poses)
    assert inside.tolist() == [True, False]  # the other configuration turned the arm away
    # Walk out of the arm from link4's origin: the first point outside is caught by the margin.
    direction = np.array([0.0, 0.0, 1.0])
    step = next(d for d in np.arange(0.0, 0.3, 0.001)
                if not ArmCloudChecker((link4 + d * direction)[None], margin_m=0.0,
                                       voxel_m=0.0).collides(poses)[0])
    outside = (link4 + (step + 0.002) * direction)[None]
    assert not ArmCloudChecker(outside, margin_m=0.0, voxel_m=0.0).collides(poses)[0]
    # It lies 2-3 mm out (the walk steps 1 mm): a 1 mm margin misses it, a 3.5 mm one catches it.
    assert not ArmCloudChecker(outside, margin_m=0.001, voxel_m=0.0).collides(poses)[0]
    assert ArmCloudChecker(outside, margin_m=0.0035, voxel_m=0.0).collides(poses)[0]
    with pytest.raises(ValueError, match="poses of the arm links"):
        ArmCloudChecker(outside).collides({})
    assert not ArmCloudChecker(np.zeros((0, 3))).collides(poses).any()
    assert not ArmCloudChecker(np.array([[2.0, 2.0, 2.0]])).collides(poses).any()
