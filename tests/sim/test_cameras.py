"""Camera model, presets, jitter and crop boxes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stages.core.errors import ConfigError, UnknownNameError
from stages.sim.bullet import p
from stages.sim.cameras import (
    JITTER_POSITION_STD_M,
    JITTER_ROTATION_STD_RAD,
    LOOK_AT_TARGET,
    Camera,
    CropBox,
    crop_box,
    initial_camera,
    rl_camera,
    table_top_z,
)
from stages.sim.layout import PLACEMENT_NOISE, ROBOT_BASE_POS, TASKS
from stages.sim.pointcloud import render_cloud


def test_intrinsics_project_a_known_point() -> None:
    cam = Camera.look_at((0, 0, 0), (1, 0, 0), width=64, height=48, fovy_deg=60.0)
    f = 24.0 / np.tan(np.deg2rad(30.0))
    np.testing.assert_allclose(cam.K, [[f, 0, 32.0], [0, f, 23.0], [0, 0, 1]])
    # Looking along +x with z up: image right is -y, image down is -z.
    uv, depth = cam.project([[2.0, -0.2, 0.1], [-1.0, 0.0, 0.0]])
    np.testing.assert_allclose(uv[0], [32.0 + f * 0.1, 23.0 - f * 0.05])
    np.testing.assert_allclose(depth, [2.0, -1.0])


def test_projection_matches_the_pixels_pybullet_renders() -> None:
    """A small sphere's pixels in a TinyRenderer image are centred where `project` puts it."""
    client = p.connect(p.DIRECT)
    try:
        base = np.array(ROBOT_BASE_POS["bucket"])
        centre = np.array([0.55, 0.07, -0.12])  # robot frame
        shape = p.createVisualShape(p.GEOM_SPHERE, radius=0.08, physicsClientId=client)
        sphere = p.createMultiBody(
            0, -1, shape, basePosition=(centre + base).tolist(), physicsClientId=client
        )
        for cam in (rl_camera("bucket"), initial_camera("bucket", target=centre + (0.05, 0, 0))):
            cloud = render_cloud(cam, {}, client=client, robot_base_pos=base)
            uv, _ = cam.project(cloud.points[cloud.body == sphere])
            assert len(uv) >= 30
            expected, _ = cam.project(centre[None])
            # The hull TinyRenderer draws is not quite round: allow a few tenths of a pixel.
            np.testing.assert_allclose(np.rint(uv).mean(axis=0), expected[0], atol=0.35)
    finally:
        p.disconnect(client)


def test_look_at_frame() -> None:
    eye, target = np.array([0.6, 0.9, 0.4]), np.array([0.5, 0.0, 0.1])
    cam = Camera.look_at(eye, target, width=64, height=64, fovy_deg=69.4)
    R = cam.T_robot_cam[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(R[:, 2], (target - eye) / np.linalg.norm(target - eye))
    assert abs(R[2, 0]) < 1e-12  # image x is horizontal
    assert R[2, 1] < 0  # image y points down
    uv, depth = cam.project(target[None])
    np.testing.assert_allclose(uv[0], cam.K[:2, 2], atol=1e-9)
    np.testing.assert_allclose(cam.T_cam_robot @ cam.T_robot_cam, np.eye(4), atol=1e-12)


def test_invalid_cameras_are_rejected() -> None:
    with pytest.raises(ConfigError):
        Camera(64, 64, 69.4, np.eye(3))
    with pytest.raises(ConfigError, match="rotation"):
        Camera(64, 64, 69.4, np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ConfigError, match="near"):
        Camera(64, 64, 69.4, np.eye(4), near=1.0, far=0.5)
    with pytest.raises(ConfigError, match="fovy"):
        Camera(64, 64, 180.0, np.eye(4))
    with pytest.raises(ConfigError, match="apart"):
        Camera.look_at((0, 0, 0), (0, 0, 0), width=8, height=8, fovy_deg=60)
    with pytest.raises(ConfigError, match="parallel"):
        Camera.look_at((0, 0, 1), (0, 0, 0), width=8, height=8, fovy_deg=60)
    cam = rl_camera("laptop")
    with pytest.raises(ValueError):
        cam.T_robot_cam[0, 3] = 1.0  # poses are read-only


def test_jitter_statistics_and_determinism() -> None:
    cam = rl_camera("faucet")
    rng = np.random.default_rng(0)
    shifts, turns = [], []
    for _ in range(3000):
        jittered = cam.jittered(rng)
        shifts.append(jittered.T_robot_cam[:3, 3] - cam.T_robot_cam[:3, 3])
        turn = cam.T_robot_cam[:3, :3].T @ jittered.T_robot_cam[:3, :3]  # in the camera frame
        turns.append(Rotation.from_matrix(turn).as_rotvec())
    shifts, turns = np.array(shifts), np.array(turns)
    np.testing.assert_allclose(shifts.std(axis=0), JITTER_POSITION_STD_M, rtol=0.08)
    np.testing.assert_allclose(turns.std(axis=0), JITTER_ROTATION_STD_RAD, rtol=0.08)
    assert np.all(np.abs(shifts.mean(axis=0)) < 0.1 * JITTER_POSITION_STD_M)
    assert np.all(np.abs(turns.mean(axis=0)) < 0.1 * JITTER_ROTATION_STD_RAD)
    a = cam.jittered(np.random.default_rng(7))
    b = cam.jittered(np.random.default_rng(7))
    np.testing.assert_array_equal(a.T_robot_cam, b.T_robot_cam)
    np.testing.assert_array_equal(a.K, cam.K)
    np.testing.assert_array_equal(cam.T_robot_cam, rl_camera("faucet").T_robot_cam)


@pytest.mark.parametrize("task", TASKS)
def test_presets_see_the_placement_area(task: str) -> None:
    target = np.array(LOOK_AT_TARGET[task])
    rl, init = rl_camera(task), initial_camera(task)
    assert (rl.width, rl.height, rl.fovy_deg) == (64, 64, 69.4)
    assert (init.width, init.height) == (320, 240)
    # The corners of the placement area (at the target's height) stay well inside both views.
    noise = PLACEMENT_NOISE[task].position_m
    corners = target + np.array([[sx * noise, sy * noise, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    for cam in (rl, init):
        uv, depth = cam.project(corners)
        assert np.all(depth > 0.3)
        margin = 0.1 * np.array([cam.width, cam.height])
        assert np.all(uv >= margin) and np.all(uv <= [cam.width, cam.height] - margin), task
    # The initial camera looks down from in front of the object (away from the robot).
    assert init.T_robot_cam[0, 3] > target[0] and init.T_robot_cam[2, 3] > target[2]
    aimed = initial_camera(task, target=target + (0.1, -0.2, 0.0))
    uv, _ = aimed.project((target + (0.1, -0.2, 0.0))[None])
    np.testing.assert_allclose(uv[0], aimed.K[:2, 2], atol=1e-9)


@pytest.mark.parametrize("task", TASKS)
def test_crop_box_keeps_the_object_and_drops_table_and_robot(task: str) -> None:
    box = crop_box(task)
    z_table = table_top_z(task)
    target = np.array(LOOK_AT_TARGET[task])
    assert box.contains(target[None])[0]
    assert box.contains([[0.5, 0.0, z_table + 0.02]])[0]  # the object's bottom
    assert box.contains([[0.3, 0.1, z_table + 0.4]])[0]  # a hand above the object
    assert not box.contains([[0.5, 0.0, z_table]])[0]  # the table top
    assert not box.contains([[0.5, 0.0, z_table - 0.3]])[0]  # the floor
    assert not box.contains([[0.0, 0.0, 0.1]])[0]  # the robot base


def test_crop_box_contains_and_validation() -> None:
    box = CropBox((0.0, 0.0, 0.0), (1.0, 2.0, 3.0))
    mask = box.contains([[0.5, 1.0, 1.5], [1.0, 2.0, 3.0], [1.1, 1.0, 1.0], [0.5, -0.1, 1.0]])
    np.testing.assert_array_equal(mask, [True, True, False, False])
    with pytest.raises(ConfigError):
        CropBox((0.0, 0.0, 1.0), (1.0, 1.0, 1.0))


def test_unknown_task_lists_the_choices() -> None:
    for preset in (rl_camera, initial_camera, crop_box):
        with pytest.raises(UnknownNameError, match="laptop"):
            preset("fuacet")


def test_explicit_intrinsics() -> None:
    K = np.array([[610.0, 0.5, 322.0], [0.0, 605.0, 236.5], [0.0, 0.0, 1.0]])
    T = initial_camera("laptop").T_robot_cam
    cam = Camera.from_intrinsics(K, 640, 480, T)
    np.testing.assert_array_equal(cam.K, K)
    assert cam.fy == 605.0
    # fovy follows from fy, so code that reads it (pybullet's projection) stays consistent.
    assert cam.fovy_deg == pytest.approx(np.rad2deg(2 * np.arctan(240.0 / 605.0)))
    np.testing.assert_array_equal(cam.T_robot_cam, T)
    # K is a copy; the camera's own is read-only.
    cam.K[0, 0] = 1.0
    assert cam.K[0, 0] == 610.0
    with pytest.raises(ValueError):
        cam.intrinsics[0, 0] = 1.0
    # project() uses the explicit K, skew included.
    pc = np.array([[0.1, -0.05, 0.8]])
    uv, depth = cam.project(pc @ T[:3, :3].T + T[:3, 3])
    np.testing.assert_allclose(uv[0], [610 * 0.125 + 0.5 * -0.0625 + 322.0, 605 * -0.0625 + 236.5])
    np.testing.assert_allclose(depth, [0.8])
    # Jitter moves the pose and keeps the calibration.
    jittered = cam.jittered(np.random.default_rng(0))
    np.testing.assert_array_equal(jittered.K, K)
    assert not np.allclose(jittered.T_robot_cam, T)


def test_derived_intrinsics_unchanged() -> None:
    cam = initial_camera("laptop")
    assert cam.intrinsics is None
    f = 120.0 / np.tan(np.deg2rad(29.0))
    np.testing.assert_allclose(cam.K, [[f, 0, 160.0], [0, f, 119.0], [0, 0, 1]])
    # The same K made explicit gives the same camera.
    again = Camera.from_intrinsics(cam.K, 320, 240, cam.T_robot_cam)
    np.testing.assert_allclose(again.K, cam.K, rtol=1e-15)
    assert again.fovy_deg == pytest.approx(cam.fovy_deg, rel=1e-12)
    assert again.fy == pytest.approx(cam.fy, rel=1e-12)


def test_invalid_intrinsics_are_rejected() -> None:
    T = np.eye(4)
    with pytest.raises(ConfigError, match="shape"):
        Camera.from_intrinsics(np.eye(2), 64, 48, T)
    with pytest.raises(ConfigError, match="fx, fy > 0"):
        Camera.from_intrinsics([[0, 0, 32], [0, 50, 24], [0, 0, 1]], 64, 48, T)
    with pytest.raises(ConfigError, match=r"\[0, 0, 1\]"):
        Camera.from_intrinsics([[50, 0, 32], [0, 50, 24], [0, 1, 1]], 64, 48, T)
    with pytest.raises(ConfigError, match="finite"):
        Camera.from_intrinsics([[50, 0, np.nan], [0, 50, 24], [0, 0, 1]], 64, 48, T)
    cam = Camera.from_intrinsics([[50, 0, 32], [0, 50, 24], [0, 0, 1]], 64, 48, T)
    # A field of view that disagrees with the explicit fy is refused.
    with pytest.raises(ConfigError, match="from_intrinsics"):
        replace(cam, fovy_deg=60.0)
    with pytest.raises(ConfigError, match="from_intrinsics"):
        replace(cam, height=96)
