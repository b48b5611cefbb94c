"""`dex plan-inits`: the chain of phase one for many placements, read back and checked.

The plan must equal the single stages run one after the other, be the same for any worker count
and sharding, hold MGP/MGPR starts that put the palm where they say, and start the task
environments at its joints.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from stages.capture_scene import CaptureSceneConfig
from stages.capture_scene import run as capture
from stages.cli import app
from stages.core.artifacts import read_artifact
from stages.core.errors import ConfigError
from stages.grasping.ik import ArmIK
from stages.map_grasps import MapGraspsConfig
from stages.map_grasps import run as map_grasps
from stages.plan_inits import PlanInitsConfig, run
from stages.propose_grasps import ProposeGraspsConfig
from stages.propose_grasps import run as propose
from stages.segment import SegmentConfig
from stages.segment import run as segment
from stages.sim.tasks.inits import InitialGrasps
from stages.sim.world import HOME_QPOS
from stages.solve_ik import SolveIKConfig
from stages.solve_ik import run as solve_ik

torch.set_num_threads(1)
TASK, SPLIT, INSTANCES = "laptop", "test", [0, 3]


@pytest.fixture(scope="module")
def plan(tmp_path_factory):
    """Four placements: instances 0 and 3, placement seeds 0 and 1."""
    out = tmp_path_factory.mktemp("plan") / "inits.zarr"
    run(PlanInitsConfig(out=out, task=TASK, split=SPLIT, n=4, instances=INSTANCES, oracle_seg=True))
    return out


def test_plan_reads_back_with_planned_grasps(plan):
    art = read_artifact(plan, "dex.inits")
    assert art.load("placement").tolist() == [0, 1, 2, 3]
    assert art.load("instance").tolist() == [0, 3, 0, 3]
    assert art.load("seed").tolist() == [0, 0, 1, 1]
    valid = art.load("valid")
    assert valid.sum() >= 3, "laptop test placements should nearly all get a grasp"
    for name in ("grasp_qpos", "pregrasp_qpos", "mgp_qpos", "mgpr_qpos", "palm_pose"):
        assert np.isfinite(art.load(name)[valid]).all(), name
        assert np.isnan(art.load(name)[~valid]).all(), name
    assert set(art.load("hand_type")[valid].tolist()) <= {0, 1, 2, 3}
    assert art.meta["valid_count"] == int(valid.sum())
    assert sum(art.meta["reject_counts"].values()) > 0
    # Grasp palm pose by FK of the grasp's arm joints: the IK stage's accuracy.
    ik = ArmIK()
    q = art.load("grasp_qpos")[valid]
    reached = ik.forward(q[:, :6])
    palm = art.load("palm_pose")[valid]
    assert np.abs(reached[:, :3, 3] - palm[:, :3, 3]).max() < 1e-3
    rows = InitialGrasps.read(plan, TASK, SPLIT)  # what the environments read
    assert rows.valid.sum() == valid.sum()


def test_weaker_priors_keep_position_or_pose_with_an_open_hand(plan):
    art = read_artifact(plan, "dex.inits")
    valid = art.load("valid")
    ik = ArmIK()
    pre = ik.forward(art.load("pregrasp_qpos")[valid][:, :6])
    mgpr = art.load("mgpr_qpos")[valid]
    mgp = art.load("mgp_qpos")[valid]
    ok = np.isfinite(mgp).all(axis=1)
    assert ok.sum() >= 1
    mgpr_pose, mgp_pose = ik.forward(mgpr[:, :6]), ik.forward(mgp[ok][:, :6])
    np.testing.assert_allclose(mgpr_pose, pre, atol=1e-6)  # MGPR: the pre-grasp palm pose
    np.testing.assert_allclose(mgp_pose[:, :3, 3], pre[ok][:, :3, 3], atol=1e-3)  # MGP: its position
    home = ik.forward(HOME_QPOS[None, :6])[0, :3, :3]
    for pose in mgp_pose:  # ... and the home palm rotation
        assert np.degrees(np.arccos(np.clip((np.trace(pose[:3, :3].T @ home) - 1) / 2, -1, 1))) < 0.5
    np.testing.assert_array_equal(mgp[:, 6:], np.broadcast_to(HOME_QPOS[6:], mgp[:, 6:].shape))
    np.testing.assert_array_equal(mgpr[:, 6:], np.broadcast_to(HOME_QPOS[6:], mgpr[:, 6:].shape))


def test_plan_equals_the_single_stages_chained(plan, tmp_path):
    """capture-scene -> segment -> propose-grasps -> map-grasps -> solve-ik gives the same joints."""
    scene = tmp_path / "scene.zarr"
    capture(CaptureSceneConfig(TASK, scene, SPLIT, INSTANCES, seed=0, n=1))  # placements 0, 1
    segment(SegmentConfig(scene, oracle_seg=True))
    propose(ProposeGraspsConfig(scene, tmp_path / "grasps.zarr"))
    map_grasps(MapGraspsConfig(tmp_path / "grasps.zarr", scene, tmp_path / "dexgrasps.zarr"))
    solve_ik(SolveIKConfig(tmp_path / "dexgrasps.zarr", scene, tmp_path / "ik.zarr"))
    chained = read_artifact(tmp_path / "ik.zarr", "dex.ik")
    planned = read_artifact(plan, "dex.inits")
    np.testing.assert_array_equal(chained.load("success"), planned.load("valid")[:2])
    np.testing.assert_array_equal(chained.load("grasp_qpos"), planned.load("grasp_qpos")[:2])
    np.testing.assert_array_equal(chained.load("pregrasp_qpos"), planned.load("pregrasp_qpos")[:2])


def test_same_plan_for_any_workers_and_shards(plan, tmp_path):
    whole = read_artifact(plan, "dex.inits").header["content_hash"]
    two = tmp_path / "two.zarr"
    run(PlanInitsConfig(out=two, task=TASK, split=SPLIT, n=4, instances=INSTANCES, oracle_seg=True,
                        workers=2))
    assert read_artifact(two, "dex.inits").header["content_hash"] == whole
    shards = []
    for i in range(2):
        shards.append(tmp_path / f"shard{i}.zarr")
        run(PlanInitsConfig(out=shards[-1], task=TASK, split=SPLIT, n=4, instances=INSTANCES,
                            oracle_seg=True, shard=f"{i}/2"))
    assert read_artifact(shards[0], "dex.inits").meta["placement_range"] == [0, 2]
    merged = tmp_path / "merged.zarr"
    result = CliRunner().invoke(app, ["plan-inits", "--merge", *map(str, reversed(shards)),
                                      "--out", str(merged)])
    assert result.exit_code == 0, result.output
    assert read_artifact(merged, "dex.inits").header["content_hash"] == whole
    # A shard left out is named.
    result = CliRunner().invoke(app, ["plan-inits", "--merge", str(shards[1]), "--out",
                                      str(tmp_path / "bad.zarr")])
    assert result.exit_code != 0 and "leaves placements 0..1 out" in result.output


def test_environment_starts_at_the_planned_grasp(plan):
    import gymnasium as gym

    import stages  # noqa: F401  (registers the environments)

    rows = InitialGrasps.read(plan, TASK, SPLIT)
    row = int(np.flatnonzero(rows.valid)[0])
    env = gym.make("dex/Laptop-v0", split=SPLIT, instances=tuple(INSTANCES), init_mode="grasp",
                   inits_path=str(plan))
    try:
        env.reset(seed=0, options={"instance": int(rows.instance[row]),
                                   "placement_seed": int(rows.seed[row])})
        q = env.unwrapped.world.robot.joint_positions()
        np.testing.assert_allclose(q, rows.qpos["grasp"][row], atol=1e-4)
    finally:
        env.close()


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["--task", "laptop"], 8, "pass either --model"),
        (["--task", "laptop", "--oracle-seg", "--model", "m.zarr"], 8, "pass either --model"),
        (["--task", "laptop", "--model", "missing.zarr"], 3, "missing.zarr does not exist"),
        (["--task", "sofa", "--oracle-seg"], 9, "unknown task"),
        (["--task", "laptop", "--oracle-seg", "--split", "test", "--instance", "12"], 8, "out of range"),
        (["--task", "laptop", "--oracle-seg", "--proposer", "magic"], 9, "magic"),
        (["--task", "laptop", "--oracle-seg", "--shard", "2/2"], 8, "--shard"),
        (["--task", "laptop", "--oracle-seg", "--hand-types", "pinch,grip"], 8, "hand types must be"),
        (["--task", "laptop", "--oracle-seg", "--contacts", "0"], 8, "--contacts must be at least 1"),
        (["--task", "laptop", "--oracle-seg", "--proposer", "anygrasp", "--contacts", "256"], 8,
         "leave it out with --proposer anygrasp"),
    ],
)
def test_bad_input_gets_a_one_line_error(tmp_path, args, code, message):
    result = CliRunner().invoke(app, ["plan-inits", *args, "--out", str(tmp_path / "o.zarr")])
    assert result.exit_code == code, result.output
    assert message in result.output and len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "o.zarr").exists()


def test_existing_output_needs_overwrite(plan):
    result = CliRunner().invoke(app, ["plan-inits", "--task", "laptop", "--oracle-seg", "--out", str(plan)])
    assert result.exit_code == 12 and "--overwrite" in result.output


def test_choose_goal_puts_the_palm_nearer_the_goal_point(plan, tmp_path):
    """--choose goal: of the same collision-free, reachable candidates, the one whose palm is
    nearest the goal point wins, so the chosen palm is never farther from it than the camera
    rule's choice, and nearer on some placement of these four."""
    import gymnasium

    from stages.sim.tasks import ENV_IDS

    goal_plan = tmp_path / "goal.zarr"
    run(PlanInitsConfig(out=goal_plan, task=TASK, split=SPLIT, n=4, instances=INSTANCES,
                        oracle_seg=True, choose="goal"))
    camera, goal = read_artifact(plan, "dex.inits"), read_artifact(goal_plan, "dex.inits")
    assert goal.header["config"]["choose"] == "goal"
    env = gymnasium.make(ENV_IDS[TASK], split=SPLIT).unwrapped
    try:
        gaps = []
        for k in range(4):
            env.reset(options={"instance": int(camera.load("instance")[k]),
                               "placement_seed": int(camera.load("seed")[k])})
            target = env.world.goal_point()
            d = [np.linalg.norm(a.load("palm_pose")[k][:3, 3] - target) for a in (camera, goal)]
            if camera.load("valid")[k] and goal.load("valid")[k]:
                gaps.append(d[0] - d[1])
    finally:
        env.close()
    assert gaps and min(gaps) >= -1e-9 and max(gaps) > 0.01, gaps
    with pytest.raises(ConfigError, match="choose"):
        PlanInitsConfig(out=tmp_path / "x.zarr", task=TASK, oracle_seg=True, choose="nearest")


def _palm_gaps(path) -> list[float]:
    """The palm link's distance to the part at each valid start of ``path``, as executed."""
    from stages.rl.config import RLSettings
    from stages.rl.envs import env_kwargs, make_env

    inits = read_artifact(path, "dex.inits")
    env = make_env(TASK, env_kwargs(TASK, SPLIT, "grasp", path, RLSettings().env_options()))
    try:
        gaps = []
        for k in np.flatnonzero(inits.load("valid")):
            env.reset(options={"instance": int(inits.load("instance")[k]),
                               "placement_seed": int(inits.load("seed")[k])})
            gaps.append(env._tip_part_distances(palm=True)[-1])
        return gaps
    finally:
        env.close()


def test_front_pinch_chosen_by_palm_starts_with_the_palm_nearer_the_lid(plan, tmp_path):
    """--hand-types with front_pinch and --choose palm: the executed start has the palm nearer
    the lid than the paper's types and rule give (the laptop's "grasped" needs it touching)."""
    from stages.grasping.hand_map import HandType

    palm_plan = tmp_path / "palm.zarr"
    run(PlanInitsConfig(out=palm_plan, task=TASK, split=SPLIT, n=4, instances=INSTANCES,
                        oracle_seg=True, choose="palm",
                        hand_types="power_wrap,pinch,tripod,hook,front_pinch"))
    art = read_artifact(palm_plan, "dex.inits")
    types = art.load("hand_type")[art.load("valid")]
    assert art.meta["hand_type_counts"][HandType.FRONT_PINCH] == (types == HandType.FRONT_PINCH).sum() >= 2
    gaps = {"paper": _palm_gaps(plan), "front_pinch": _palm_gaps(palm_plan)}
    assert np.mean(gaps["front_pinch"]) < np.mean(gaps["paper"]) - 0.01, gaps


def test_back_hook_starts_with_the_palm_on_the_lid(plan, tmp_path):
    """--hand-types back_hook: the executed start has the palm on the lid's top face (within
    1.5 cm), where the paper's types and rule leave it more than 5 cm off."""
    from stages.grasping.hand_map import HandType

    hook_plan = tmp_path / "back-hook.zarr"
    run(PlanInitsConfig(out=hook_plan, task=TASK, split=SPLIT, n=4, instances=INSTANCES,
                        oracle_seg=True, choose="goal", hand_types="back_hook"))
    art = read_artifact(hook_plan, "dex.inits")
    valid = art.load("valid")
    assert valid.sum() >= 2 and (art.load("hand_type")[valid] == HandType.BACK_HOOK).all()
    gaps = {"paper": _palm_gaps(plan), "back_hook": _palm_gaps(hook_plan)}
    assert max(gaps["back_hook"]) < 0.015 < 0.05 < min(gaps["paper"]), gaps


def test_preferred_hand_types_come_first_each_group_in_rank_order():
    from stages.grasping.hand_map import HandType
    from stages.grasping.prior import preferred_first

    rank = np.array([0.3, 0.1, 0.5, 0.2, np.inf, 0.1])
    types = np.array([HandType.PINCH, HandType.PINCH, HandType.POWER_WRAP, HandType.TRIPOD,
                      HandType.HOOK, HandType.HOOK])
    positions = preferred_first(rank, types, ("power_wrap", "hook"))
    # Preferred: 5 (0.1), 2 (0.5), 4 (inf); then 1 (0.1), 3 (0.2), 0 (0.3).
    assert np.argsort(positions).tolist() == [5, 2, 4, 1, 3, 0]
    assert np.argsort(preferred_first(rank, types, ("pinch", "power_wrap", "tripod", "hook"))).tolist() \
        == np.argsort(rank, kind="stable").tolist()


def test_prefer_hand_types_picks_the_preferred_type_where_one_is_reachable(plan, tmp_path):
    """Preferring every type changes nothing; preferring one type chooses it at least as often as
    the camera rule alone, on each placement where the camera rule chose it, too."""
    camera = read_artifact(plan, "dex.inits")
    every = tmp_path / "every.zarr"
    run(PlanInitsConfig(out=every, task=TASK, split=SPLIT, n=4, instances=INSTANCES, oracle_seg=True,
                        prefer_hand_types="power_wrap,pinch,tripod,hook"))
    same = read_artifact(every, "dex.inits")
    for name in ("valid", "hand_type", "grasp_qpos"):
        np.testing.assert_array_equal(same.load(name), camera.load(name))
    assert same.header["config"]["prefer_hand_types"] == "power_wrap,pinch,tripod,hook"
    one = tmp_path / "one.zarr"
    run(PlanInitsConfig(out=one, task=TASK, split=SPLIT, n=4, instances=INSTANCES, oracle_seg=True,
                        prefer_hand_types="power_wrap"))
    preferred = read_artifact(one, "dex.inits")
    chosen = preferred.load("hand_type")
    was = camera.load("hand_type") == 0
    assert (chosen[was] == 0).all() and (chosen == 0).sum() >= was.sum()
    assert (preferred.load("valid") == camera.load("valid")).all()
    result = CliRunner().invoke(app, ["plan-inits", "--task", TASK, "--oracle-seg", "--prefer-hand-types",
                                      "front_pinch", "--out", str(tmp_path / "x.zarr")])
    assert result.exit_code == 8 and "add them to --hand-types" in result.output
    assert len(result.output.strip().splitlines()) == 1 and not (tmp_path / "x.zarr").exists()


def test_contacts_is_recorded_in_the_plan_only_when_set():
    """A plan at the proposer's default contacts records what plans before --contacts did (same
    identity, so their shards merge and their hashes hold); a set value is recorded."""
    from stages.grasping.planning import PlanSpec
    from stages.grasping.prior import PriorSettings

    default = PlanSpec("laptop", "train", 4).identity()["prior"]
    assert "contacts" not in default
    assert PlanSpec("laptop", "train", 4, prior=PriorSettings(contacts=512)).identity()["prior"]["contacts"] == 512
