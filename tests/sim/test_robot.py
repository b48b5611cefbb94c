"""The xArm6 + Allegro robot: URDF assets, pybullet robot and pytorch-kinematics model agree."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pybullet
import pytest
import pytorch_kinematics as pk
import torch

from stages.core.errors import SimulationError
from stages.sim.robots.kinematics import (
    ARM_LINK_NAMES,
    IMAGINED_LINKS,
    JOINT_LOWER,
    JOINT_NAMES,
    JOINT_UPPER,
    PALM_CENTER_LINK,
    ROBOT_URDF,
    TIP_LINK_NAMES,
    HandArmKinematics,
    imagined_points_local,
    urdf_bytes_for_pk,
)
from stages.sim.robots.xarm_allegro import Robot, resolved_urdf

HAND_URDF = ROBOT_URDF.parent / "allegro_right.urdf"

# Joint ranges as published in allegro-hand.md (ff, mf, rf identical) and the xArm6 file.
DOC_FINGER_RANGES = [(-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618)]
DOC_THUMB_RANGES = [(0.263, 1.396), (-0.105, 1.163), (-0.189, 1.644), (-0.162, 1.719)]
XARM_RANGES = [
    (-6.28318530718, 6.28318530718),
    (-2.059, 2.0944),
    (-3.927, 0.19198),
    (-6.28318530718, 6.28318530718),
    (-1.69297, 3.14159265359),
    (-6.28318530718, 6.28318530718),
]
DOC_RANGES = XARM_RANGES + DOC_FINGER_RANGES * 3 + DOC_THUMB_RANGES

# An arm pose with the hand in free space in front of the robot.
HOME = np.zeros(22)
HOME[:6] = [0.0, -0.5, -1.0, 0.0, 1.5, 0.0]


@pytest.fixture(scope="module")
def client():
    client_id = pybullet.connect(pybullet.DIRECT)
    yield client_id
    pybullet.disconnect(client_id)


@pytest.fixture(scope="module")
def robot(client) -> Robot:
    return Robot.load(client, base_pos=(-0.5, 0.0, 0.3))


@pytest.fixture(scope="module")
def kinematics() -> HandArmKinematics:
    return HandArmKinematics()


def _self_contacts(robot: Robot, q: np.ndarray) -> set[tuple[str, str]]:
    names = {robot.link_index(n): n for n in (*ARM_LINK_NAMES, *_hand_link_names())}
    robot.reset_joints(q)
    pybullet.performCollisionDetection(physicsClientId=robot.client_id)
    contacts = pybullet.getContactPoints(
        robot.body_id, robot.body_id, physicsClientId=robot.client_id
    )
    return {tuple(sorted((names[c[3]], names[c[4]]))) for c in contacts}


def _hand_link_names() -> list[str]:
    return [link.get("name") for link in ET.parse(HAND_URDF).getroot().iter("link")]


def test_committed_urdf_has_no_absolute_path_and_no_transmission():
    for path in (ROBOT_URDF, HAND_URDF):
        text = path.read_text()
        filenames = re.findall(r'filename="([^"]*)"', text)
        assert all(not f.startswith("/") and "site-packages" not in f for f in filenames), path
        assert ET.parse(path).getroot().find("transmission") is None
    assert all(
        f.startswith("package://xarm_description/")
        for f in re.findall(r'filename="([^"]*)"', ROBOT_URDF.read_text())
    )


def test_composed_urdf_carries_the_hand_verbatim():
    composed = {(e.tag, e.get("name")): ET.tostring(e) for e in ET.parse(ROBOT_URDF).getroot()}
    for element in ET.parse(HAND_URDF).getroot():
        assert composed[(element.tag, element.get("name"))] == ET.tostring(element)
    mount = ET.parse(ROBOT_URDF).getroot().find("joint[@name='hand_mount']")
    assert mount.find("parent").get("link") == "link6"
    assert mount.find("child").get("link") == "palm"
    assert mount.find("origin").attrib == {"xyz": "0 0.045 0.045", "rpy": "0 -1.57 -1.57"}


def test_loads_in_pybullet_with_meshes(robot):
    movable = [
        j
        for j in range(pybullet.getNumJoints(robot.body_id, physicsClientId=robot.client_id))
        if pybullet.getJointInfo(robot.body_id, j, physicsClientId=robot.client_id)[2]
        != pybullet.JOINT_FIXED
    ]
    assert sorted(movable) == sorted(robot.joint_indices.tolist())
    assert len(movable) == 22
    visuals = pybullet.getVisualShapeData(robot.body_id, physicsClientId=robot.client_id)
    meshes = [v for v in visuals if v[2] == pybullet.GEOM_MESH]
    assert sorted(v[1] for v in meshes) == sorted(robot.arm_link_indices())
    assert all(Path(v[4].decode()).is_file() for v in meshes)
    for link in robot.arm_link_indices():
        shapes = pybullet.getCollisionShapeData(
            robot.body_id, link, physicsClientId=robot.client_id
        )
        assert [s[2] for s in shapes] == [pybullet.GEOM_MESH]
    capsules = [v for v in visuals if v[2] == pybullet.GEOM_CAPSULE]
    assert len(capsules) == 4


def test_loads_in_pytorch_kinematics(kinematics):
    assert sorted(kinematics.chain.get_joint_parameter_names()) == sorted(JOINT_NAMES)
    assert b"<?xml" not in urdf_bytes_for_pk()
    # The standalone hand parses too, capsule fingertips included.
    hand = pk.build_chain_from_urdf(urdf_bytes_for_pk(HAND_URDF))
    assert len(hand.get_joint_parameter_names()) == 16


def test_joint_limits_equal_the_doc(robot, kinematics):
    lower, upper = np.array(DOC_RANGES).T
    np.testing.assert_allclose(JOINT_LOWER, lower, atol=1e-9)
    np.testing.assert_allclose(JOINT_UPPER, upper, atol=1e-9)
    infos = [
        pybullet.getJointInfo(robot.body_id, int(j), physicsClientId=robot.client_id)
        for j in robot.joint_indices
    ]
    assert [i[1].decode() for i in infos] == list(JOINT_NAMES)
    np.testing.assert_allclose([i[8] for i in infos], lower, atol=1e-9)
    np.testing.assert_allclose([i[9] for i in infos], upper, atol=1e-9)
    pk_lower, pk_upper = kinematics.chain.get_joint_limits()
    order = [kinematics.chain.get_joint_parameter_names().index(n) for n in JOINT_NAMES]
    np.testing.assert_allclose(np.array(pk_lower)[order], lower, atol=1e-9)
    np.testing.assert_allclose(np.array(pk_upper)[order], upper, atol=1e-9)


def test_pybullet_and_pk_agree_on_palm_center_and_tips(robot, kinematics):
    rng = np.random.default_rng(0)
    qs = rng.uniform(JOINT_LOWER, JOINT_UPPER, size=(20, 22))
    names = [PALM_CENTER_LINK, *TIP_LINK_NAMES]
    frames = kinematics.frames(torch.from_numpy(qs), names)
    for i, q in enumerate(qs):
        robot.reset_joints(q)
        for name in names:
            pose = robot.link_pose(name)
            np.testing.assert_allclose(pose[:3, 3], frames[name][i, :3, 3].numpy(), atol=1e-5)
            np.testing.assert_allclose(pose[:3, :3], frames[name][i, :3, :3].numpy(), atol=1e-5)
            world = robot.link_pose_world(name)
            np.testing.assert_allclose(world[:3, 3] - robot.base_pos, pose[:3, 3], atol=1e-9)


def test_imagined_points_agree_between_pybullet_and_pk(robot, kinematics):
    rng = np.random.default_rng(1)
    qs = rng.uniform(JOINT_LOWER, JOINT_UPPER, size=(5, 22))
    points_pk = kinematics.imagined_points(torch.from_numpy(qs)).numpy()
    assert points_pk.shape == (5, 96, 3)
    assert points_pk.dtype == np.float64
    for q, expected in zip(qs, points_pk, strict=True):
        robot.reset_joints(q)
        np.testing.assert_allclose(robot.imagined_points(), expected, atol=1e-5)


def test_imagined_points_lie_on_their_link_surface(robot):
    assert imagined_points_local().shape == (len(IMAGINED_LINKS), 8, 3)
    robot.reset_joints(HOME)
    radius = 1e-4
    sphere = pybullet.createCollisionShape(
        pybullet.GEOM_SPHERE, radius=radius, physicsClientId=robot.client_id
    )
    probe = pybullet.createMultiBody(0, sphere, physicsClientId=robot.client_id)
    try:
        for i, point in enumerate(robot.imagined_points() + robot.base_pos):
            pybullet.resetBasePositionAndOrientation(
                probe, point.tolist(), [0, 0, 0, 1], physicsClientId=robot.client_id
            )
            closest = pybullet.getClosestPoints(
                robot.body_id,
                probe,
                0.01,
                linkIndexA=int(robot.imagined_links[i // 8]),
                physicsClientId=robot.client_id,
            )
            # Box corners sit up to 0.73 mm off Bullet's margin-rounded corners.
            assert abs(min(c[8] for c in closest) + radius) < 1e-3
    finally:
        pybullet.removeBody(probe, physicsClientId=robot.client_id)


def test_mount_puts_the_palm_on_the_flange(robot):
    robot.reset_joints(HOME)
    flange = robot.link_pose("link6")
    palm = np.linalg.inv(flange) @ robot.link_pose("palm")
    # The palm face (+x) looks out along the tool axis (+z of link6), fingers (+z) along link6 +y.
    assert palm[:3, 0] @ [0, 0, 1] > 0.999
    assert palm[:3, 2] @ [0, 1, 0] > 0.999
    corners = np.array(
        [[x, y, z, 1] for x in (-0.0297, 0.0111) for y in (-0.0565, 0.0565) for z in (-0.095, 0)]
    )
    in_flange = (palm @ corners.T).T[:, :3]
    assert in_flange[:, 2].min() > 0.0  # the whole palm is off the flange face, none inside link6
    assert np.abs(in_flange[:, :2].mean(axis=0)).max() < 0.005  # centred on the flange axis
    palm_center = np.linalg.inv(flange) @ robot.link_pose(PALM_CENTER_LINK)
    assert palm_center[2, 3] > in_flange[:, 2].max()  # in front of the palm face


def test_self_collision_excludes_by_design_overlaps_only(robot):
    assert _self_contacts(robot, HOME) == set()
    assert _self_contacts(robot, np.zeros(22)) == set()
    fingers_crossed = HOME.copy()
    fingers_crossed[6:14] = [-0.47, 1.0, 0, 0, 0.47, 1.0, 0, 0]
    assert ("ff_proximal", "mf_proximal") in _self_contacts(robot, fingers_crossed)
    folded = np.zeros(22)
    folded[4] = 3.0  # joint5 folds the hand back onto the arm
    assert ("link4", "palm") in _self_contacts(robot, folded)


def test_hand_friction_and_link_labels(robot):
    arm, hand = set(robot.arm_link_indices()), set(robot.hand_link_indices())
    assert not arm & hand
    assert len(arm) + len(hand) == 1 + pybullet.getNumJoints(
        robot.body_id, physicsClientId=robot.client_id
    )
    assert robot.palm_center_link in hand and set(robot.tip_links) <= hand
    for link in hand:
        info = pybullet.getDynamicsInfo(robot.body_id, link, physicsClientId=robot.client_id)
        assert info[1] == pytest.approx(1.0)


def test_position_controlled_hand_closes_toward_targets():
    client_id = pybullet.connect(pybullet.DIRECT)
    try:
        pybullet.setGravity(0, 0, -9.81, physicsClientId=client_id)
        pybullet.setTimeStep(0.004, physicsClientId=client_id)
        robot = Robot.load(client_id, base_pos=(-0.5, 0.0, 0.0))
        robot.reset_joints(HOME)
        closed = np.array([0.0, 1.2, 1.2, 1.2] * 3 + [1.2, 0.6, 0.6, 0.6])
        target = HOME.copy()
        palm_center = robot.link_pose(PALM_CENTER_LINK)[:3, 3]
        open_gap = [
            np.linalg.norm(robot.link_pose(t)[:3, 3] - palm_center) for t in robot.tip_links
        ]
        for step in range(150):  # ramp over 0.4 s as the physics notes, then hold 0.2 s
            target[6:] = min(1.0, step / 100) * closed
            robot.set_targets(target)
            pybullet.stepSimulation(physicsClientId=client_id)
        q = robot.joint_positions()
        np.testing.assert_allclose(q[6:], closed, atol=0.02)
        np.testing.assert_allclose(q[:6], HOME[:6], atol=1e-3)  # the arm holds under gravity
        palm_center = robot.link_pose(PALM_CENTER_LINK)[:3, 3]
        closed_gap = [
            np.linalg.norm(robot.link_pose(t)[:3, 3] - palm_center) for t in robot.tip_links
        ]
        assert all(c < o - 0.05 for c, o in zip(closed_gap, open_gap, strict=True))
        assert np.abs(robot.joint_velocities()).max() < 0.5
    finally:
        pybullet.disconnect(client_id)


def test_missing_asset_raises_simulation_error(tmp_path):
    missing = tmp_path / "nope.urdf"
    with pytest.raises(SimulationError, match="not found"):
        resolved_urdf(missing)
    with pytest.raises(SimulationError, match="not found"):
        HandArmKinematics(urdf_path=missing)


def test_bad_joint_vectors_are_rejected(robot, kinematics):
    with pytest.raises(ValueError, match="22"):
        robot.set_targets(np.zeros(21))
    with pytest.raises(ValueError, match="finite"):
        robot.set_targets(np.full(22, np.nan))
    with pytest.raises(ValueError, match="22"):
        kinematics.frames(torch.zeros(3, 16), ["palm"])
