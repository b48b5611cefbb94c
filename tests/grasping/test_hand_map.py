"""The hand table f(w) (the committed one and the fit), the grasp mapping, and the selection."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from stages.core.errors import ConfigError
from stages.grasping.collision import FINGERTIP_RADIUS_M, HandModel
from stages.grasping.grasp_array import GraspSet, grasp_rotation
from stages.grasping.hand_map import (
    DEFAULT_TABLE_PATH,
    FIT_TOLERANCE_M,
    HAND_TYPES,
    JAW_DEPTH_M,
    JOINT_MARGIN_RAD,
    PALM_FACE_X_M,
    PAPER_HAND_TYPES,
    HandTable,
    HandType,
    RejectReason,
    canonical_grasp_frames,
    default_widths,
    fit_hand_table,
    hand_types_named,
    map_to_hand_types,
    select_grasps,
)
from stages.sim.robots.kinematics import (
    FINGERS,
    HAND_LOWER,
    HAND_UPPER,
    PALM_CENTER_LINK,
    TIP_LINK_NAMES,
)

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def table() -> HandTable:
    return HandTable.read(DEFAULT_TABLE_PATH)


@pytest.fixture(scope="module")
def model() -> HandModel:
    return HandModel()


def gripper_frame_tips(model: HandModel, table: HandTable, b: int, t: int) -> np.ndarray:
    """(4, 3) fingertip points of entry (b, t) in the gripper frame."""
    tips = model.tip_positions(torch.tensor(table.hand_qpos[b, t][None], dtype=torch.float64))[0].numpy()
    pose = table.palm_in_gripper[b, t]
    return tips @ pose[:3, :3].T + pose[:3, 3]


def test_committed_table_layout(table):
    np.testing.assert_allclose(table.width_m, default_widths(8, 0.10), atol=1e-7)
    n = len(HandType)
    assert table.hand_qpos.shape == (8, n, 16) and table.palm_in_gripper.shape == (8, n, 4, 4)
    assert np.all(table.hand_qpos >= HAND_LOWER + JOINT_MARGIN_RAD - 1e-6)
    assert np.all(table.hand_qpos <= HAND_UPPER - JOINT_MARGIN_RAD + 1e-6)
    rot = table.palm_in_gripper[..., :3, :3]
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-9)
    np.testing.assert_array_equal(table.palm_in_gripper[..., 3, :], np.broadcast_to([0, 0, 0, 1], (8, n, 4)))
    # Every shape but the widest hooks fits (a hook cannot curl back round a 9 cm part, nor the
    # back hook's fingers past the widest two bins).
    hooks = (HandType.HOOK, HandType.BACK_HOOK)
    assert table.usable[:, [t for t in HandType if t not in hooks]].all() and table.usable.sum() >= 44
    assert table.usable[:6, HandType.BACK_HOOK].all()
    assert table.bin_of(np.array([0.0, 0.012, 0.045, 0.3])).tolist() == [0, 0, 3, 7]


def test_opposing_contacts_sit_on_the_jaws_at_the_bin_width(table, model):
    for t in HandType:
        spec = HAND_TYPES[t]
        plus = [FINGERS.index(f) for f in spec.plus_jaw]
        minus = [FINGERS.index(f) for f in spec.minus_jaw]
        for b in np.flatnonzero(table.usable[:, t]):
            w = float(table.width_m[b])
            tips = gripper_frame_tips(model, table, b, t)
            plus_surface = tips[plus, 1] - FINGERTIP_RADIUS_M  # the capsule's side facing the part
            if minus:
                minus_surface = tips[minus, 1] + FINGERTIP_RADIUS_M
            else:  # HOOK: the palm face opposes the fingertips
                pose = table.palm_in_gripper[b, t]
                minus_surface = np.array([(pose[:3, :3] @ [PALM_FACE_X_M, 0, 0] + pose[:3, 3])[1]])
            separation = plus_surface[:, None] - minus_surface[None, :]
            assert np.all(np.abs(separation - w) < FIT_TOLERANCE_M), (t.name, w, separation)
            assert np.all(np.abs(plus_surface - w / 2) < FIT_TOLERANCE_M)
            near, far = spec.tip_depth_m
            depth = tips[plus + minus, 0]
            assert np.all((depth > near - FIT_TOLERANCE_M) & (depth < far + FIT_TOLERANCE_M))
            # The palm stays behind the grasp centre.
            assert table.palm_in_gripper[b, t, 0, 3] <= spec.palm_max_x_m + 1e-3
            if spec.palm_on_part:  # the palm face on the part's near face
                pose = table.palm_in_gripper[b, t]
                face = pose[:3, :3] @ [PALM_FACE_X_M, 0, 0] + pose[:3, 3]
                assert abs(face[0] + JAW_DEPTH_M) < 0.01, (t.name, w, face)
                if spec.palm_free_height:  # raised toward the -y jaw, the fingers reaching down
                    assert pose[1, 3] < -0.015, (t.name, w, pose[:3, 3])


def _shape_points(shape, pose: np.ndarray) -> tuple[np.ndarray, float]:
    """A collision shape's extreme points in the pose's frame and the radius around them: a box's
    8 corners (radius 0), a capsule's two axis ends (its radius)."""
    h = np.asarray(shape.half_extents)
    if shape.kind == "box":
        local = np.array(np.meshgrid(*[[-v, v] for v in h], indexing="ij")).reshape(3, -1).T
        radius = 0.0
    else:
        local, radius = np.array([[0.0, 0.0, -h[2]], [0.0, 0.0, h[2]]]), float(h[0])
    return local @ pose[:3, :3].T + pose[:3, 3], radius


def test_the_back_hook_lies_over_the_part_clear_of_it(table, model):
    """The back hook's hand, palm and folded thumb included, keeps out of the part over the
    ``part_length_m`` it lies on (a lid under the palm), not only the jaws' 2 cm: the collision
    shapes themselves, not the fit's spheres (whose cover leaves a box's corners 3 mm out):
    within the clearance the mapping adds on each side of the part, where the collision check
    would drop it. The earlier folded thumb sank 2-3 cm into it."""
    from stages.grasping.hand_map import hand_shape_poses
    from stages.grasping.prior import MapSettings

    clearance = MapSettings().width_clearance_m / 2

    spec = HAND_TYPES[HandType.BACK_HOOK]
    assert spec.part_length_m > 0.1 > JAW_DEPTH_M == HAND_TYPES[HandType.HOOK].part_length_m
    t = HandType.BACK_HOOK
    for b in np.flatnonzero(table.usable[:, t]):
        half = float(table.width_m[b]) / 2
        poses = hand_shape_poses(model, table.palm_in_gripper[b, t][None], table.hand_qpos[b, t][None])[0]
        deepest, where = 0.0, None
        for shape, pose in zip(model.shapes, poses, strict=True):
            points, radius = _shape_points(shape, pose)
            over = (points[:, 0] > -JAW_DEPTH_M) & (points[:, 0] < spec.part_length_m)
            # How far a point (with its radius) is inside |y| < half, from the nearer face.
            depth = np.minimum(points[:, 1] + half, half - points[:, 1]) + radius
            if over.any() and depth[over].max() > deepest:
                deepest, where = float(depth[over].max()), shape.link
        assert deepest < clearance, (float(table.width_m[b]), where, deepest)


def test_table_entries_are_collision_free_and_agree_in_pybullet(table, model):
    from stages.sim.bullet import p
    from stages.sim.robots.xarm_allegro import Robot

    client = p.connect(p.DIRECT)
    try:
        robot = Robot.load(client, base_pos=(0.0, 0.0, 0.0))
        hand_links = set(robot.hand_link_indices())
        q = np.zeros(22)
        q[:6] = (0.0, -0.5, -1.0, 0.0, 1.5, 0.0)  # the hand in free space
        for b in range(len(table.width_m)):
            for t in HandType:
                q[6:] = table.hand_qpos[b, t]
                robot.reset_joints(q)
                p.performCollisionDetection(physicsClientId=client)
                contacts = p.getContactPoints(robot.body_id, robot.body_id, physicsClientId=client)
                touching = [(c[3], c[4]) for c in contacts if c[3] in hand_links and c[4] in hand_links]
                assert not touching, (b, t.name, touching)
                centre = robot.link_pose(PALM_CENTER_LINK)
                tips = np.stack([(np.linalg.inv(centre) @ robot.link_pose(n))[:3, 3] for n in TIP_LINK_NAMES])
                want = model.tip_positions(torch.tensor(table.hand_qpos[b, t][None], dtype=torch.float64))[0]
                np.testing.assert_allclose(tips, want.numpy(), atol=1e-5)
    finally:
        p.disconnect(client)


def test_fit_is_deterministic_and_puts_the_contacts_on_the_jaws():
    first = fit_hand_table(np.array([0.04]), iterations=60)
    second = fit_hand_table(np.array([0.04]), iterations=60)
    np.testing.assert_array_equal(first.hand_qpos, second.hand_qpos)
    np.testing.assert_array_equal(first.palm_in_gripper, second.palm_in_gripper)
    # The paper's four converge in 60 iterations from their nominal posture; the front pinch
    # needs the table's 300 and the narrowest bin's start (its entries are checked above).
    assert np.all(first.fit_error_m[:, list(PAPER_HAND_TYPES)] < FIT_TOLERANCE_M)


def random_grasps(n: int, seed: int, centre=(0.5, 0.0, 0.2), spread=0.0) -> GraspSet:
    rng = np.random.default_rng(seed)
    rot = grasp_rotation(rng.normal(size=(n, 3)), rng.normal(size=(n, 3)))
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = rot
    poses[:, :3, 3] = np.asarray(centre) + rng.uniform(-spread, spread, size=(n, 3))
    return GraspSet.from_poses(poses, width_m=rng.uniform(0.0, 0.09, n), score=np.ones(n))


def test_canonical_frames_put_the_fingers_jaw_down_or_toward_the_robot():
    grasps = random_grasps(200, seed=0)
    level = grasps.rotation.copy()
    level[:5] = grasp_rotation(np.tile([0.0, 0.0, -1.0], (5, 1)), np.tile([1.0, 0.2, 0.0], (5, 1)))
    frames = canonical_grasp_frames(level, grasps.translation)
    rot = frames[:, :3, :3]
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-6)
    np.testing.assert_allclose(rot[:, :, 0], level[:, :, 0], atol=1e-6)  # same approach
    # The same two-finger grasp: its closing axis is the same line.
    np.testing.assert_allclose(np.abs(np.sum(rot[:, :, 1] * level[:, :, 1], axis=1)), 1.0, atol=1e-6)
    closing = rot[:, :, 1]
    tilted = np.abs(closing[:, 2]) > 0.1
    assert np.all(closing[tilted, 2] < 0)  # +y, the fingers' jaw, points down
    assert np.all(closing[~tilted, 0] <= 0) and (~tilted).sum() >= 5  # else toward the robot


def test_map_to_hand_types_composes_the_table(table):
    grasps = random_grasps(6, seed=3)
    mapped = map_to_hand_types(grasps, table, width_clearance_m=0.01, pregrasp_opening_m=0.03,
                               pregrasp_backoff_m=0.05)
    assert len(mapped) == 24
    assert mapped.hand_type.tolist() == [0, 1, 2, 3] * 6  # the paper's four by default
    assert mapped.source_grasp.tolist() == np.repeat(np.arange(6), 4).tolist()
    frames = canonical_grasp_frames(grasps.rotation, grasps.translation)
    for k in range(24):
        g, t = mapped.source_grasp[k], mapped.hand_type[k]
        b = table.bin_of(grasps.width_m[g] + 0.01)
        assert mapped.width_bin[k] == b and mapped.usable[k] == table.usable[b, t]
        np.testing.assert_allclose(mapped.palm_pose[k], frames[g] @ table.palm_in_gripper[b, t], atol=1e-6)
        np.testing.assert_array_equal(mapped.hand_qpos[k], table.hand_qpos[b, t])
        wide = table.bin_of(grasps.width_m[g] + 0.04)
        np.testing.assert_array_equal(mapped.pregrasp_hand_qpos[k], table.hand_qpos[wide, t])
        # The pre-grasp is the wider shape, 5 cm back along the approach.
        back = frames[g] @ table.palm_in_gripper[wide, t]
        back[:3, 3] -= 0.05 * frames[g][:3, 0]
        np.testing.assert_allclose(mapped.pregrasp_palm_pose[k], back, atol=1e-6)
    # Other types, in the order named: the same entries of the table.
    types = hand_types_named(["front_pinch", "pinch"])
    chosen = map_to_hand_types(grasps, table, types=types)
    assert chosen.hand_type.tolist() == [HandType.FRONT_PINCH, HandType.PINCH] * 6
    pinch = np.flatnonzero(chosen.hand_type == HandType.PINCH)
    np.testing.assert_array_equal(chosen.palm_pose[pinch], mapped.palm_pose[mapped.hand_type == HandType.PINCH])
    np.testing.assert_array_equal(chosen.hand_qpos[0], table.hand_qpos[chosen.width_bin[0], HandType.FRONT_PINCH])


@pytest.mark.parametrize("names", [[], ["pinch", "pinch"], ["grip"]])
def test_hand_type_names_are_checked(names):
    with pytest.raises(ConfigError, match="hand types must be distinct names from power_wrap"):
        hand_types_named(names)


def test_select_grasps_gives_each_check_its_reason(table, model):
    # A table top at z = 0 and a 20 cm box standing on it at x = 0.5.
    xs = np.linspace(0.2, 0.8, 121)
    plate = np.stack(np.meshgrid(xs, xs - 0.5, [0.0], indexing="ij"), -1).reshape(-1, 3)
    body = np.stack(np.meshgrid(np.linspace(0.4, 0.6, 41), np.linspace(-0.1, 0.1, 41), np.linspace(0.0, 0.2, 41),
                                indexing="ij"), -1).reshape(-1, 3)
    on_surface = np.any(np.isclose(np.abs(body - [0.5, 0.0, 0.1]), [0.1, 0.1, 0.1]), axis=1)
    cloud = np.concatenate([plate, body[on_surface]])
    down = grasp_rotation(np.array([[0.0, 0.0, -1.0]]), np.array([[1.0, 0.0, 0.0]]))[0]
    centres = {
        RejectReason.NONE: (0.3, 0.0, 0.35),  # in the air beside the box
        RejectReason.HAND_COLLISION: (0.5, 0.0, 0.2),  # on the box's top face
        RejectReason.BELOW_TABLE: (0.3, 0.3, -0.1),
        RejectReason.OUT_OF_REACH: (1.5, 0.0, 0.3),
    }
    poses = np.tile(np.eye(4), (len(centres), 1, 1))
    poses[:, :3, :3] = down
    poses[:, :3, 3] = list(centres.values())
    grasps = GraspSet.from_poses(poses, width_m=np.full(len(centres), 0.03), score=np.ones(len(centres)))
    # The pinch has no usable shape for this width in an edited table.
    bins = table.bin_of(np.array([0.04]))
    fit_error = table.fit_error_m.copy()
    fit_error[bins, HandType.PINCH] = 1.0
    edited = replace(table, fit_error_m=fit_error)
    mapped = map_to_hand_types(grasps, edited)
    camera = np.array([0.9, 0.0, 0.6])
    verdict = select_grasps(mapped, cloud, camera, table_top_z_m=0.0, model=model)
    reasons = verdict.reject_reason.reshape(len(centres), len(PAPER_HAND_TYPES))
    for row, want in enumerate(centres):
        others = [t for t in PAPER_HAND_TYPES if t != HandType.PINCH]
        assert set(reasons[row, others].tolist()) == {want}, (want.name, reasons[row])
    assert set(reasons[:, HandType.PINCH].tolist()) == {RejectReason.NO_HAND_SHAPE}
    kept = np.flatnonzero(verdict.reject_reason == RejectReason.NONE)
    np.testing.assert_allclose(verdict.camera_distance_m,
                               np.linalg.norm(mapped.palm_pose[:, :3, 3] - camera, axis=1), rtol=1e-6)
    assert verdict.chosen == kept[np.argmin(verdict.camera_distance_m[kept])]
    assert verdict.ranked().tolist() == kept[np.argsort(verdict.camera_distance_m[kept])].tolist()


def test_palm_constants_match_the_hand_model(model):
    from stages.grasping import hand_map

    palm = model.shape_poses(torch.zeros(1, 16, dtype=torch.float64))[0, 0].numpy()  # palm box
    half = np.array(model.shapes[0].half_extents)
    np.testing.assert_allclose(palm[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(palm[:3, 3], hand_map._PALM_BOX_CENTRE, atol=1e-9)
    np.testing.assert_allclose(half, hand_map._PALM_BOX_HALF)
    assert palm[0, 3] + half[0] == pytest.approx(PALM_FACE_X_M)
