"""`dex solve-ik`: round trip on a small dex.dexgrasps artifact, verified by pybullet; candidates
whose arm holds a point of the scene's cloud are passed over."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from stages.core.artifacts import ArtifactWriter, read_artifact
from stages.core.errors import ConfigError, CorruptArtifactError, OutputExistsError
from stages.grasping.ik import ArmIK
from stages.sim.robots.kinematics import PALM_CENTER_LINK
from stages.solve_ik import SolveIKConfig, run

torch.set_num_threads(1)

# Scene 0's candidates, as (arm pose that reaches it or None, reject_reason, camera distance):
# the closest is rejected, the next closest unreachable, so candidate 2 must win over 3.
REACH_A = (0.0, 0.2, -1.0, 0.0, 0.8, 0.0)
REACH_B = (0.4, 0.1, -0.9, 0.2, 0.9, -0.3)
SCENE0 = [(REACH_B, 1, 0.1), (None, 0, 0.2), (REACH_A, 0, 0.3), (REACH_B, 0, 0.4)]


def write_dexgrasps(path: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    ik = ArmIK()
    palm = np.full((2, 4, 4, 4), np.nan)
    for k, (q, _, _) in enumerate(SCENE0):
        if q is None:
            palm[0, k] = np.eye(4)
            palm[0, k, :3, 3] = (1.6, 0.0, 0.3)  # out of reach
        else:
            palm[0, k] = ik.forward(np.array([q]))[0]
    palm[1, 0] = palm[0, 2]  # scene 1: one candidate, rejected
    pregrasp = palm.copy()
    pregrasp[..., :3, 3] -= 0.05 * palm[..., :3, 0]
    rng = np.random.default_rng(0)
    hand = rng.uniform(0.0, 0.5, size=(2, 4, 16)).astype(np.float32)
    reason = np.array([[r for _, r, _ in SCENE0], [1, -1, -1, -1]], np.int8)
    distance = np.array([[d for _, _, d in SCENE0], [0.1, np.nan, np.nan, np.nan]], np.float32)
    with ArtifactWriter(path, schema="dex.dexgrasps", stage="map-grasps") as w:
        sc = ("scene", "candidate")
        w.array("palm_pose", palm, dims=(*sc, "row", "col"))
        w.array("hand_qpos", hand, dims=(*sc, "joint"))
        w.array("hand_type", np.array([[0, 1, 2, 3], [0, -1, -1, -1]], np.int8), dims=sc)
        w.array("source_grasp", np.array([[0, 0, 0, 0], [0, -1, -1, -1]], np.int32), dims=sc)
        w.array("reject_reason", reason, dims=sc)
        w.array("camera_distance_m", distance, dims=sc)
        w.array("count", np.array([4, 1], np.int32), dims=("scene",))
        w.array("chosen", np.array([1, -1], np.int32), dims=("scene",))
        w.array("pregrasp_palm_pose", pregrasp, dims=(*sc, "row", "col"))
        w.array("pregrasp_hand_qpos", hand + 0.1, dims=(*sc, "joint"))
    return path, palm, pregrasp


@pytest.fixture(scope="module")
def write_clouds(scene_writer):
    """Factory: a `dex.scenes` artifact holding ``clouds`` (robot base frame), one scene each."""
    from stages.sim.cameras import Camera

    camera = Camera.look_at(np.array([0.8, 0.0, 0.8]), np.array([0.3, 0.0, 0.2]), width=320,
                            height=240, fovy_deg=58.0)

    def write(path: Path, clouds: list[np.ndarray]) -> Path:
        return scene_writer(path, [(c, np.zeros(len(c), np.int8), camera) for c in clouds], "laptop",
                            with_mask=False)

    return write


# A cloud that touches no arm: two points far out of reach.
FAR = np.array([[1.5, 1.5, 0.0], [1.5, -1.5, 0.0]])


@pytest.fixture(scope="module")
def solved(tmp_path_factory, write_clouds):
    root = tmp_path_factory.mktemp("ik")
    path, palm, pregrasp = write_dexgrasps(root / "dexgrasps.zarr")
    scenes = write_clouds(root / "scenes.zarr", [FAR, FAR])
    return run(SolveIKConfig(path, scenes, root / "ik.zarr")), path, palm, pregrasp


def test_round_trip_in_rank_order_verified_in_pybullet(solved):
    from stages.sim.bullet import p
    from stages.sim.robots.xarm_allegro import Robot

    out, dexgrasps, palm, pregrasp = solved
    art = read_artifact(out, "dex.ik")
    assert [i["schema"] for i in art.header["inputs"]] == ["dex.dexgrasps", "dex.scenes"]
    assert art.load("success").tolist() == [True, False]
    assert art.load("candidate").tolist() == [2, -1]
    grasp_qpos, pregrasp_qpos = art.load("grasp_qpos"), art.load("pregrasp_qpos")
    hand = read_artifact(dexgrasps).load("hand_qpos")
    np.testing.assert_array_equal(grasp_qpos[0, 6:], hand[0, 2].astype(np.float64))
    np.testing.assert_allclose(pregrasp_qpos[0, 6:], hand[0, 2] + 0.1, rtol=1e-6)
    assert np.isnan(grasp_qpos[1]).all() and np.isnan(art.load("position_error_m")[1])
    client = p.connect(p.DIRECT)
    try:
        robot = Robot.load(client, base_pos=(-0.5, 0.0, 0.0))
        for qpos, target in ((grasp_qpos[0], palm[0, 2]), (pregrasp_qpos[0], pregrasp[0, 2])):
            robot.reset_joints(qpos)
            reached = robot.link_pose(PALM_CENTER_LINK)
            assert np.linalg.norm(reached[:3, 3] - target[:3, 3]) < 1e-3
            cos = (np.trace(reached[:3, :3].T @ target[:3, :3]) - 1) / 2
            assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 0.5
    finally:
        p.disconnect(client)
    assert art.load("position_error_m")[0] < 1e-3 and art.load("rotation_error_rad")[0] < np.radians(0.5)
    # The pre-grasp was solved from the grasp: a short move of the arm.
    assert np.abs(pregrasp_qpos[0, :6] - grasp_qpos[0, :6]).max() < 0.5
    assert art.meta["candidates_tried"][0] >= 2
    assert art.meta["arm_collisions"] == [0, 0]


def test_a_candidate_whose_arm_touches_the_cloud_is_passed_over(solved, write_clouds, tmp_path):
    """Scene 0's cloud sits on link4 of candidate 2's solution: candidate 3 wins instead, and
    its arm holds none of the cloud by pybullet."""
    from stages.grasping.collision import ArmCloudChecker
    from stages.sim.bullet import p
    from stages.sim.robots.xarm_allegro import Robot

    out, dexgrasps, *_ = solved
    first = read_artifact(out, "dex.ik").load("grasp_qpos")[0, :6]
    ik = ArmIK()
    link4 = ik.link_poses(first[None])["link4"][0, :3, 3]
    cloud = link4 + np.random.default_rng(0).uniform(-0.01, 0.01, size=(20, 3))
    scenes = write_clouds(tmp_path / "scenes.zarr", [cloud, FAR])
    art = read_artifact(run(SolveIKConfig(dexgrasps, scenes, tmp_path / "ik.zarr")), "dex.ik")
    assert art.load("candidate").tolist() == [3, -1]
    assert art.meta["arm_collisions"] == [1, 0]  # candidate 2, passed over
    grasp_qpos, pregrasp_qpos = art.load("grasp_qpos")[0], art.load("pregrasp_qpos")[0]
    checker = ArmCloudChecker(cloud)
    assert not checker.collides(ik.link_poses(np.stack([grasp_qpos[:6], pregrasp_qpos[:6]]))).any()
    client = p.connect(p.DIRECT)
    try:
        robot = Robot.load(client, base_pos=(0.0, 0.0, 0.0))
        probe = p.createMultiBody(0, p.createCollisionShape(p.GEOM_SPHERE, radius=0.012,
                                                            physicsClientId=client),
                                  basePosition=link4.tolist(), physicsClientId=client)
        for qpos, touches in ((first, True), (grasp_qpos[:6], False), (pregrasp_qpos[:6], False)):
            robot.reset_joints(np.concatenate([qpos, np.zeros(16)]))
            hits = p.getClosestPoints(robot.body_id, probe, 0.0, physicsClientId=client)
            assert bool(hits) == touches
    finally:
        p.disconnect(client)


def test_needs_the_pregrasp_and_refuses_to_overwrite(solved, write_clouds, tmp_path):
    out, *_ = solved
    path, *_ = write_dexgrasps(tmp_path / "old.zarr")
    shutil.rmtree(path / "pregrasp_palm_pose")  # as an artifact from before the pre-grasp existed
    with pytest.raises(CorruptArtifactError, match="pregrasp_palm_pose.*dex map-grasps"):
        run(SolveIKConfig(path, write_clouds(tmp_path / "s.zarr", [FAR, FAR]), tmp_path / "ik.zarr"))
    with pytest.raises(OutputExistsError):
        SolveIKConfig(path, path, out)
    one = write_clouds(tmp_path / "one.zarr", [FAR])
    with pytest.raises(ConfigError, match="has 2 scenes but .* has 1"):
        run(SolveIKConfig(write_dexgrasps(tmp_path / "dg.zarr")[0], one, tmp_path / "ik2.zarr"))
    with pytest.raises(ConfigError, match="--arm-margin"):
        SolveIKConfig(path, one, tmp_path / "ik3.zarr", arm_margin=-0.01)


def test_cli(write_clouds, tmp_path):
    import typer
    from typer.testing import CliRunner

    from stages import solve_ik

    path, *_ = write_dexgrasps(tmp_path / "dexgrasps.zarr")
    app = typer.Typer()
    app.command("solve-ik")(solve_ik.cli)
    scenes = write_clouds(tmp_path / "scenes.zarr", [FAR, FAR])
    result = CliRunner().invoke(app, [str(path), "--scene", str(scenes), "--out", str(tmp_path / "ik.zarr"),
                                      "--batch", "2"])
    assert result.exit_code == 0, result.output
    assert "1/2 scenes reachable" in result.output
    assert "0 reachable candidates passed over for the arm" in result.output
    assert read_artifact(tmp_path / "ik.zarr").load("candidate").tolist() == [2, -1]
