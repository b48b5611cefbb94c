"""The 17-float grasp layout, frames, NMS, padding and the parallel-jaw gripper model."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stages.grasping.grasp_array import (
    GRASP_FIELDS,
    GraspSet,
    ParallelJawGripper,
    grasp_rotation,
    pack_grasps,
    stack_grasps,
    unpack_grasps,
)


def _random_grasps(n: int, seed: int = 0) -> GraspSet:
    rng = np.random.default_rng(seed)
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    poses[:, :3, 3] = rng.uniform(-0.5, 0.5, (n, 3))
    return GraspSet.from_poses(poses, width_m=rng.uniform(0, 0.1, n), score=rng.uniform(0, 1, n),
                               depth_m=0.03)


def test_pack_puts_each_field_where_graspnet_has_it() -> None:
    R = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, [0.4, -0.1, 0.2]
    row = pack_grasps(GraspSet.from_poses(T[None], width_m=[0.05], score=[0.7], height_m=0.03,
                                          depth_m=0.01, object_id=3))[0]
    assert row.dtype == np.float32 and row.shape == (GRASP_FIELDS,)
    np.testing.assert_allclose(row[:4], [0.7, 0.05, 0.03, 0.01], rtol=1e-6)
    np.testing.assert_allclose(row[4:13], R.reshape(-1), atol=1e-6)  # row-major
    np.testing.assert_allclose(row[13:16], [0.4, -0.1, 0.2], atol=1e-6)
    assert row[16] == 3
    default = pack_grasps(GraspSet.from_poses(np.eye(4)[None], width_m=[0.02], score=[1.0]))[0]
    np.testing.assert_allclose(default[[2, 3, 16]], [0.02, 0.02, -1])  # graspnetAPI's defaults


def test_unpack_round_trips_and_keeps_the_counted_rows() -> None:
    grasps = _random_grasps(7)
    array = pack_grasps(grasps)
    again = unpack_grasps(array)
    np.testing.assert_array_equal(pack_grasps(again), array)
    np.testing.assert_allclose(again.poses(), grasps.poses(), atol=1e-6)
    assert len(unpack_grasps(array, count=3)) == 3
    with pytest.raises(ValueError, match="17"):
        GraspSet.from_array(np.zeros((2, 16)))


def test_a_frame_change_moves_poses_like_matrices() -> None:
    grasps = _random_grasps(5)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.3, -1.0, 0.5]).as_matrix()
    T[:3, 3] = [1.0, 2.0, -0.5]
    moved = grasps.transformed(T)
    np.testing.assert_allclose(moved.poses(), T @ grasps.poses(), atol=1e-5)
    np.testing.assert_allclose(moved.transformed(np.linalg.inv(T)).poses(), grasps.poses(), atol=1e-5)
    np.testing.assert_array_equal(moved.width_m, grasps.width_m)


def test_grasp_rotation_is_right_handed_with_approach_and_closing_columns() -> None:
    rng = np.random.default_rng(1)
    approach, closing = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    R = grasp_rotation(approach, closing)
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_allclose(R[:, :, 0], approach / np.linalg.norm(approach, axis=1, keepdims=True))


def test_nms_keeps_the_best_of_near_duplicates_and_finger_swaps() -> None:
    base = np.eye(4)
    near = base.copy()
    near[:3, 3] = [0.01, 0.0, 0.0]
    near[:3, :3] = Rotation.from_rotvec([0.1, 0.0, 0.0]).as_matrix()
    swapped = base.copy()  # half a turn about the approach axis: the same grasp
    swapped[:3, :3] = np.diag([1.0, -1.0, -1.0])
    far = base.copy()
    far[:3, 3] = [0.1, 0.0, 0.0]
    turned = base.copy()  # same place, approach turned 90 degrees: a different grasp
    turned[:3, :3] = Rotation.from_rotvec([0.0, 0.0, np.pi / 2]).as_matrix()
    grasps = GraspSet.from_poses(np.stack([near, base, swapped, far, turned]), width_m=0.03,
                                 score=[0.8, 0.9, 0.7, 0.5, 0.6])
    kept = grasps.nms()
    np.testing.assert_allclose(kept.score, [0.9, 0.6, 0.5])
    assert np.all(np.diff(grasps.sorted_by_score().score) <= 0)
    assert len(GraspSet.empty().nms()) == 0


def test_stack_grasps_pads_with_nan_and_counts_rows() -> None:
    sets = [_random_grasps(3), GraspSet.empty(), _random_grasps(5, seed=2)]
    stacked, count = stack_grasps(sets)
    assert stacked.shape == (3, 5, GRASP_FIELDS) and stacked.dtype == np.float32
    np.testing.assert_array_equal(count, [3, 0, 5])
    assert np.isnan(stacked[0, 3:]).all() and np.isnan(stacked[1]).all()
    np.testing.assert_array_equal(stacked[2], pack_grasps(sets[2]))
    empty, none = stack_grasps([GraspSet.empty()])
    assert empty.shape == (1, 1, GRASP_FIELDS) and none.tolist() == [0]


def _inside(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    return np.all(np.abs(points[:, None] - boxes[:, 0]) <= boxes[:, 1], axis=-1)


def test_gripper_distances_match_its_boxes() -> None:
    gripper = ParallelJawGripper()
    width, depth = 0.04, 0.025
    boxes = gripper.boxes(width, depth)[0]  # fingers at -y, +y, palm
    region = gripper.closing_region(width, depth)[0]
    points = np.random.default_rng(3).uniform([-0.08, -0.06, -0.03], [0.05, 0.06, 0.03], (20000, 3))
    body, to_region = gripper.distances(points, width, depth)
    in_body = _inside(points, boxes).any(axis=1)
    np.testing.assert_array_equal(body == 0, in_body)
    np.testing.assert_array_equal(to_region == 0, _inside(points, region[None])[:, 0])
    # Off every box, the distance is to the nearest box surface.
    outside = np.abs(points[:, None] - boxes[:, 0]) - boxes[:, 1]
    np.testing.assert_allclose(body, np.linalg.norm(np.maximum(outside, 0), axis=-1).min(1), atol=1e-12)
    # The fingers sit outside the opening, the palm spans both, behind the centre.
    assert np.isclose(boxes[1, 0, 1] - boxes[1, 1, 1], width / 2)
    assert np.isclose(boxes[0, 0, 0] + boxes[0, 1, 0], depth)
    assert np.isclose(boxes[2, 0, 0] + boxes[2, 1, 0], -gripper.palm_offset_m)
    assert gripper.max_width_m <= 0.1
