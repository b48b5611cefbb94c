"""The task environments: gymnasium/SB3 conformance, the MDP's pieces, init modes, blow-ups."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import stages.sim.tasks
from stages.core.errors import ConfigError, DexError
from stages.sim.bullet import p
from stages.sim.layout import TASKS
from stages.sim.objects import N_INSTANCES
from stages.sim.tasks import ENV_IDS, REGISTERED_ENVS, env_class, register_envs
from stages.sim.tasks.base import REWARD_TERMS
from stages.sim.tasks.config import ControlConfig, RewardConfig
from stages.sim.tasks.scripted import write_scripted_inits

torch.set_num_threads(1)

STATUS_KEYS = ("success", "success_ever", "progress", "grasped", "finger_groups", "palm_contact",
               "arm_collisions", "lift_m", "instance", "placement_seed", "sim_unstable")


def make(task: str, **options) -> gymnasium.Env:
    options.setdefault("instances", (0,))
    return gymnasium.make(ENV_IDS[task], split="test", **options)


@pytest.fixture(scope="module")
def inits(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Factory of small scripted ``dex.inits`` artifacts, one per task, built on first use."""
    # Module scope runs before conftest's per-test cache isolation: set the same cache here.
    cache = tmp_path_factory.getbasetemp() / "dex-cache"
    root = tmp_path_factory.mktemp("inits")

    class Factory(dict):
        def __missing__(self, task: str) -> Path:
            with pytest.MonkeyPatch.context() as mp:
                mp.setenv("DEX_CACHE", str(cache))
                self[task] = write_scripted_inits(task, "test", [0, 1], [0, 1], root / f"{task}.zarr")
            return self[task]

    return Factory()


def test_ids_are_registered_once_and_resolve_to_the_task_classes():
    register_envs()
    register_envs()  # idempotent
    assert set(ENV_IDS) == set(TASKS)
    for task, env_id in ENV_IDS.items():
        assert env_id in gymnasium.registry and env_id in REGISTERED_ENVS
        assert env_class(env_id).task == task
    with pytest.raises(DexError, match="expected one of"):
        env_class("dex/Fuacet-v0")


def test_module_prefixed_id_makes_the_env_without_an_import():
    env = gymnasium.make("stages.sim.tasks:dex/Laptop-v0", split="test", instances=(0,))
    assert env.unwrapped.task == "laptop"
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_make_reset_step_close(task):
    env = make(task)
    obs, info = env.reset(seed=0)
    assert obs["points"].shape == (608, 3) and obs["points"].dtype == np.float32
    assert obs["state"].shape == (32,) and obs["goal"].shape == (9,)
    assert env.observation_space.contains(obs)
    assert set(STATUS_KEYS) <= set(info) and "point_labels" not in info
    goal_rot = obs["goal"][3:].reshape(2, 3)
    np.testing.assert_allclose(np.linalg.norm(goal_rot, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(obs["points"][512:], env.unwrapped.world.robot.imagined_points(),
                               atol=1e-5)
    for k in range(5):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert np.isfinite(reward) and not terminated and not truncated
        assert set(REWARD_TERMS) <= set(info) and set(STATUS_KEYS) <= set(info)
        assert obs["state"][-1] == pytest.approx((k + 1) / 250)
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_gymnasium_and_sb3_checkers_pass(task):
    env = make(task)
    with warnings.catch_warnings():
        # Unbounded Box spaces are honest here (points and velocities have no hard bounds);
        # SB3 also recommends flattening the (608, 3) cloud, which its policies do not need.
        warnings.filterwarnings("ignore", message=".*infinity.*")
        warnings.filterwarnings("ignore", message=".*unconventional shape.*")
        gym_check_env(env.unwrapped, skip_render_check=True)
        sb3_check_env(env.unwrapped, warn=True)
    env.close()


@pytest.mark.parametrize("task", ["bucket", "laptop"])
def test_seeded_reset_replays_the_episode_exactly(task):
    env = make(task, instances=(0, 1))
    actions = np.random.default_rng(0).uniform(-1, 1, (4, 22)).astype(np.float32)

    def rollout(seed):
        obs, info = env.reset(seed=seed)
        frames = [obs]
        rewards = []
        for a in actions:
            obs, reward, *_ = env.step(a)
            frames.append(obs)
            rewards.append(reward)
        return frames, rewards, info

    first, second = rollout(7), rollout(7)
    for a, b in zip(first[0], second[0], strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    assert first[1] == second[1]
    other = rollout(8)
    assert (other[2]["placement_seed"], other[2]["instance"]) != (first[2]["placement_seed"],
                                                                   first[2]["instance"]) or \
        not np.array_equal(other[0][0]["points"], first[0][0]["points"])
    env.close()


def test_env_randomness_never_touches_the_global_generators():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    env = make("faucet")
    env.reset(seed=1)
    env.step(env.action_space.sample())
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    env.close()


def test_reward_is_the_weighted_sum_of_the_reported_terms():
    rc = RewardConfig(alpha=0.7, beta=2.0, eta=0.3, finger_lambda=-0.05, palm_gamma=0.5,
                      completion_delta=0.02, grasp_bonus=0.3)
    env = make("laptop", reward=rc)
    env.reset(seed=2)
    rng = np.random.default_rng(1)
    for _ in range(6):
        _, reward, *_, info = env.step(rng.uniform(-1, 1, 22).astype(np.float32))
        assert info["r_in"] == pytest.approx(info["r_finger"] + info["r_palm"])
        assert info["r_co"] == pytest.approx(info["progress_term"] + info["grasp_bonus"]
                                             + info["completion_bonus"])
        assert info["grasp_bonus"] == (0.3 if info["grasped"] else 0.0)
        assert info["r_re"] == pytest.approx(info["r_robot"] + info["r_en"])
        assert info["r_robot"] == pytest.approx(-(info["palm_motion"] + info["arm_qvel"]))
        assert info["r_en"] == pytest.approx(-info["arm_collisions"])
        assert reward == pytest.approx(0.7 * info["r_in"] + 2.0 * info["r_co"] + 0.3 * info["r_re"])
        assert info["r_finger"] <= 4 * rc.finger_lambda + 1e-9  # the ceiling of each fingertip
        assert -rc.palm_gamma - 1e-9 <= info["r_palm"] <= 0.0
        assert info["completion_bonus"] == (0.0 if not info["success"] else pytest.approx(
            0.02 * (250 - env.unwrapped.t)))
    env.close()


def test_a_terminal_completion_ends_the_episode_at_its_first_success_and_pays_once(inits):
    """completion="terminal" (DexArt's laptop and faucet envs): the scripted laptop episode
    terminates at the step where it first succeeds, which pays delta (H - t) once; with
    "per_step" the same episode (same seed, same steps) succeeds at the same step and runs on."""
    from stages.sim.tasks.scripted import ScriptedController

    first = {}
    for completion in ("per_step", "terminal"):
        env = make("laptop", instances=(0, 1), init_mode="grasp", inits_path=inits["laptop"],
                   reward=RewardConfig(completion=completion, completion_delta=1.2))
        controller = ScriptedController(env)
        obs, _ = env.reset(options={"instance": 0, "placement_seed": 0})
        controller.reset()
        steps, succeeded_at = [], None
        for t in range(1, 251):
            obs, reward, terminated, truncated, info = env.step(controller(obs))
            steps.append((info["success"], terminated, truncated, info["completion_bonus"]))
            if info["success"] and succeeded_at is None:
                succeeded_at = t
            # per_step: play 5 steps past the first success to see that the episode runs on.
            if terminated or truncated or (succeeded_at is not None and t > succeeded_at + 5):
                break
        env.close()
        assert succeeded_at is not None, steps[-3:]
        first[completion] = succeeded_at
        if completion == "terminal":
            assert len(steps) == first["terminal"], steps[-3:]  # ended at the first success
            assert steps[-1][1] and not steps[-1][2]  # terminated, not truncated
            assert steps[-1][3] == pytest.approx(1.2 * (250 - first["terminal"]))
        else:
            assert not any(s[1] for s in steps)  # never terminates
            assert len(steps) > first["per_step"]  # ran on past its success
    assert first["terminal"] == first["per_step"]
    with pytest.raises(ConfigError, match="completion"):
        RewardConfig(completion="once")


def test_bad_reward_coefficients_are_refused():
    with pytest.raises(ConfigError, match="finger_lambda"):
        RewardConfig(finger_lambda=0.1)
    with pytest.raises(ConfigError, match="palm_gamma"):
        RewardConfig(palm_gamma=0.0)


def test_nan_and_misshapen_actions_raise_a_one_line_config_error():
    env = make("toilet")
    env.reset(seed=0)
    bad = np.zeros(22, np.float32)
    bad[3] = np.nan
    with pytest.raises(ConfigError, match=r"NaN or inf at indices \[3\]"):
        env.step(bad)
    with pytest.raises(ConfigError, match="22 values"):
        env.step(np.zeros(21, np.float32))
    env.close()


def test_options_are_checked_with_messages_that_name_the_choices(inits):
    with pytest.raises(ConfigError, match="unknown env option"):
        make("laptop", horizn=10)
    with pytest.raises(DexError, match="expected one of fixed, grasp, mgp, mgpr"):
        make("laptop", init_mode="grsp")
    with pytest.raises(ConfigError, match="inits_path"):
        make("laptop", init_mode="grasp")
    with pytest.raises(ConfigError, match="out of range"):
        make("laptop", instances=(N_INSTANCES["test"],))
    env = make("laptop")
    with pytest.raises(ConfigError, match="not in this env's instances"):
        env.reset(options={"instance": 5})
    with pytest.raises(ConfigError, match="unknown reset option"):
        env.reset(options={"seed": 5})
    env.close()
    with pytest.raises(ConfigError, match="task 'laptop'"):
        make("faucet", init_mode="grasp", inits_path=inits["laptop"])


def test_horizon_labels_and_imagined_point_options():
    env = make("faucet", horizon=3, imagined_points=False, info_labels=True)
    obs, info = env.reset(seed=0)
    assert obs["points"].shape == (512, 3) and info["point_labels"].shape == (512,)
    truncated = [env.step(env.action_space.sample())[3] for _ in range(3)]
    assert truncated == [False, False, True]
    env.close()


@pytest.mark.parametrize("mode", ["grasp", "mgp", "mgpr"])
def test_init_modes_start_the_robot_where_the_artifact_says(inits, mode):
    from stages.core.artifacts import read_artifact

    art = read_artifact(inits["laptop"], "dex.inits")
    valid = np.flatnonzero(art.load("valid"))
    assert len(valid), "the scripted factory planned no valid grasp"
    row = int(valid[0])
    instance, seed = int(art.load("instance")[row]), int(art.load("seed")[row])
    env = make("laptop", instances=(0, 1), init_mode=mode, inits_path=inits["laptop"])
    _, info = env.reset(seed=0, options={"instance": instance, "placement_seed": seed})
    world = env.unwrapped.world
    assert (info["instance"], info["placement_seed"], info["init_row"]) == (instance, seed, row)
    np.testing.assert_allclose(world.robot.joint_positions(), art.load(f"{mode}_qpos")[row],
                               atol=1e-9)
    np.testing.assert_allclose(world.object_pose()[0], art.load("object_xyz")[row], atol=1e-6)
    palm, planned = world.hand_frames(), art.load("palm_pose")[row]
    np.testing.assert_allclose(palm.palm_pos, planned[:3, 3], atol=3e-3)
    if mode != "mgp":  # mgp keeps the home orientation, palm down
        np.testing.assert_allclose(palm.palm_rot, planned[:3, :3], atol=2e-2)
    # Without a placement seed, a planned row of the configured instances is drawn.
    _, info = env.reset(seed=1)
    assert art.load("valid")[info["init_row"]] and info["instance"] in (0, 1)
    env.close()


def test_mgp_never_starts_where_its_start_is_out_of_reach_and_evaluation_counts_it_failed(inits, tmp_path):
    """The planner stores NaN as MGP's start where the grasp's position at the home palm
    rotation is out of the arm's reach (the grasp itself reachable): MGP must not draw that row
    (a NaN start crashed its env worker) and dex evaluate counts it as an MGP failure, while
    the grasp and MGPR start there as before."""
    from stages.core.artifacts import read_artifact
    from stages.rl.evaluation import episodes_for
    from stages.sim.tasks.inits import INIT_ARRAYS, write_inits_rows

    art = read_artifact(inits["laptop"], "dex.inits")
    rows = {name: art.load(name) for name in INIT_ARRAYS}
    valid = np.flatnonzero(rows["valid"])
    assert len(valid) >= 2, "the scripted factory planned too few grasps"
    out_of_reach = int(valid[0])
    rows["mgp_qpos"] = rows["mgp_qpos"].copy()
    rows["mgp_qpos"][out_of_reach, :6] = np.nan
    path = write_inits_rows(tmp_path / "nan-mgp.zarr", rows, stage="test", config={},
                            meta=dict(art.meta))
    instance, seed = int(rows["instance"][out_of_reach]), int(rows["seed"][out_of_reach])
    env = make("laptop", instances=(0, 1), init_mode="mgp", inits_path=path.path)
    drawn = {env.reset(seed=k)[1]["init_row"] for k in range(12)}
    assert out_of_reach not in drawn and drawn <= set(valid.tolist())
    with pytest.raises(ConfigError, match="no mgp start for instance"):
        env.reset(seed=0, options={"instance": instance, "placement_seed": seed})
    env.close()
    for mode in ("grasp", "mgpr"):
        env = make("laptop", instances=(0, 1), init_mode=mode, inits_path=path.path)
        _, info = env.reset(seed=0, options={"instance": instance, "placement_seed": seed})
        assert info["init_row"] == out_of_reach
        env.close()
    # dex evaluate's episodes (every test object): the rows copied to all 12 instances, as
    # episodes_for reads only the artifact (the env, not it, checks placements).
    n = len(rows["valid"])
    tiled = {name: np.concatenate([a] * N_INSTANCES["test"]) for name, a in rows.items()}
    tiled["instance"] = np.repeat(np.arange(N_INSTANCES["test"]), n).astype(rows["instance"].dtype)
    tiled["seed"] = np.concatenate([np.arange(n)] * N_INSTANCES["test"]).astype(rows["seed"].dtype)
    path = write_inits_rows(tmp_path / "tiled.zarr", tiled, stage="test", config={},
                            meta=dict(art.meta))
    episodes = {mode: episodes_for("laptop", "test", mode, path.path, n, 0) for mode in ("mgp", "grasp")}
    planned = {m: np.array([e.planned for e in eps]) for m, eps in episodes.items()}
    startable = np.isfinite(tiled["mgp_qpos"]).all(axis=1) & tiled["valid"]
    np.testing.assert_array_equal(planned["grasp"], tiled["valid"])
    np.testing.assert_array_equal(planned["mgp"], startable)
    assert planned["grasp"].sum() - planned["mgp"].sum() == N_INSTANCES["test"]


def test_an_artifact_planned_for_another_placement_is_refused(inits):
    env = make("laptop", instances=(0, 1), init_mode="grasp", inits_path=inits["laptop"],
               workspace="big")
    with pytest.raises(ConfigError, match="another workspace or object set"):
        env.reset(seed=0)
    env.close()


@pytest.mark.parametrize("how", ["runaway object", "nan joint"])
def test_a_blown_up_simulation_truncates_with_a_flag_and_the_next_reset_recovers(how):
    env = make("bucket")
    obs, _ = env.reset(seed=0)
    world = env.unwrapped.world
    if how == "runaway object":
        p.resetBaseVelocity(world.object_id, [1e3, 0, 0], [0, 0, 0], physicsClientId=world.client)
    else:
        p.resetJointState(world.robot.body_id, int(world.robot.joint_indices[3]), float("nan"),
                          physicsClientId=world.client)
    for _ in range(2):  # and it stays truncated until the next reset
        obs_blown, reward, terminated, truncated, info = env.step(np.zeros(22, np.float32))
        assert truncated and not terminated and info["sim_unstable"] and reward == 0.0
        assert all(np.isfinite(v).all() for v in obs_blown.values())
        np.testing.assert_array_equal(obs_blown["state"], obs["state"])
    _, info = env.reset(seed=1)
    assert not info["sim_unstable"]
    obs, reward, _, truncated, info = env.step(np.zeros(22, np.float32))
    assert not truncated and not info["sim_unstable"] and np.isfinite(obs["state"]).all()
    env.close()


def test_package_import_registers_the_ids():
    assert stages.sim.tasks.LaptopEnv.env_id == "dex/Laptop-v0"


@pytest.mark.parametrize(("axis", "angular"), [(0, False), (2, False), (2, True)])
def test_a_palm_twist_moves_the_palm_that_way(axis, angular):
    from scipy.spatial.transform import Rotation

    from stages.sim.tasks.control import hand_action

    env = make("faucet")
    env.reset(seed=0)
    world = env.unwrapped.world
    robot = world.robot
    action = np.zeros(22, np.float32)
    action[6:] = hand_action(robot.joint_positions()[6:], robot.lower[6:], robot.upper[6:])
    speed = 0.2 if not angular else 0.5  # m/s or rad/s: action * 1 m/s (1 rad/s)
    action[axis + (3 if angular else 0)] = speed
    start = world.hand_frames()
    steps = 15
    for _ in range(steps):
        env.step(action)
    end = world.hand_frames()
    if angular:
        moved = Rotation.from_matrix(end.palm_rot @ start.palm_rot.T).as_rotvec()
    else:
        moved = end.palm_pos - start.palm_pos
    commanded = np.eye(3)[axis] * speed * steps * 0.02
    # The direction is the commanded one; position motors lag, so the size is somewhat less.
    assert moved @ commanded / (np.linalg.norm(moved) * np.linalg.norm(commanded)) > 0.97
    assert 0.6 < np.linalg.norm(moved) / np.linalg.norm(commanded) < 1.1
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_the_fixed_start_keeps_the_robot_off_the_object(task):
    env = make(task, instances=(0, 1, 2))
    for seed in range(4):
        _, info = env.reset(seed=seed)
        assert info["arm_collisions"] == 0 and info["finger_groups"] == 0
        assert not info["palm_contact"]
    env.close()


def test_import_stages_registers_the_envs_lazily():
    import subprocess
    import sys

    code = ("import sys, stages, gymnasium; assert 'stages.sim.tasks.envs' not in sys.modules; "
            "env = gymnasium.make('dex/Bucket-v0'); obs, _ = env.reset(seed=0); "
            "print(obs['points'].shape, obs['state'].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["(608,", "3)", "(32,)"]


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The grasp prior (ground-truth mask) for laptop test instances 0 and 1, placement seed 0."""
    from stages.plan_inits import PlanInitsConfig
    from stages.plan_inits import run as plan

    out = tmp_path_factory.mktemp("planned") / "laptop.zarr"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DEX_CACHE", str(tmp_path_factory.getbasetemp() / "dex-cache"))
        plan(PlanInitsConfig(out=out, task="laptop", split="test", n=2, oracle_seg=True))
    return out


def test_the_executed_grasp_start_holds_the_part_and_a_zero_relative_action_keeps_it(planned):
    """grasp_start="execute" closes the planned grasp before the first step; with the relative
    hand action, an action of 0 holds those finger targets (the absolute one opens the hand)."""
    from stages.sim.tasks.control import ARM_DOF

    held = {}
    for hand_action in ("relative", "absolute"):
        env = make("laptop", instances=(0, 1), init_mode="grasp", inits_path=planned,
                   grasp_start="execute", hand_action=hand_action).unwrapped
        _, info = env.reset(seed=0, options={"instance": 0, "placement_seed": 0})
        start = env.world.robot.joint_positions()[ARM_DOF:]
        assert info["finger_groups"] >= 2, info  # closed on the lid before step 1
        for _ in range(10):
            _, _, _, _, info = env.step(np.zeros(22))
        held[hand_action] = (info["finger_groups"],
                             np.abs(env.world.robot.joint_positions()[ARM_DOF:] - start).max())
        env.close()
    assert held["relative"][0] >= 2 and held["relative"][1] < 0.1, held
    assert held["absolute"][1] > 0.3, held  # mid-range targets: the grasp is thrown away


def test_the_grasp_press_starts_the_episode_with_the_palm_pushed_out_of_its_face(planned):
    """grasp_press_s > 0: after the hand closes, the palm is driven along its face normal; the
    episode starts with the palm nearer the lid (here 9.6 -> 3.4 cm, moved 6.7 cm along its
    normal), the fingers still on it."""
    starts = {}
    slow = ControlConfig(max_arm_qvel_radps=0.05)
    for key, press, control in ((0.0, 0.0, ControlConfig()), (0.3, 0.3, ControlConfig()),
                                ("slow", 0.3, slow)):
        env = make("laptop", instances=(0, 1), init_mode="grasp", inits_path=planned,
                   grasp_start="execute", hand_action="relative", grasp_press_s=press,
                   control=control).unwrapped
        _, info = env.reset(seed=0, options={"instance": 0, "placement_seed": 0})
        frames = env.world.hand_frames()
        starts[key] = (frames.palm_pos, frames.palm_rot[:, 0],
                       float(env._tip_part_distances(palm=True)[4]), info["finger_groups"])
        env.close()
    (pos0, normal0, palm_gap0, _), (pos1, _, palm_gap1, groups1) = starts[0.0], starts[0.3]
    pushed = float(np.dot(pos1 - pos0, normal0))
    assert pushed > 0.005, starts  # moved out of the palm face
    assert palm_gap1 < palm_gap0, starts
    assert groups1 >= 2, starts
    # The press moves the arm within the env's own joint-speed limit (EnvConfig.control).
    assert float(np.dot(starts["slow"][0] - pos0, normal0)) < 0.5 * pushed, starts
    with pytest.raises(ConfigError, match="grasp_press_s"):
        make("laptop", grasp_press_s=float("nan"))


def test_a_turn_about_the_part_axis_carries_the_palm_around_the_hinge():
    """twist_origin="part_axis": a pure angular action turns the palm about the functional
    joint's axis line (it travels on a circle about it); "palm" turns it in place."""
    moved, radius = {}, {}
    for origin in ("palm", "part_axis"):
        env = make("laptop", twist_origin=origin).unwrapped
        env.reset(seed=0, options={"instance": 0, "placement_seed": 0})
        point, axis = env.world.functional_axis()

        def off_axis(x, point=point, axis=axis):
            r = x - point
            return float(np.linalg.norm(r - np.dot(r, axis) * axis))

        start = env.world.hand_frames().palm_pos
        a = np.zeros(22)
        a[3:6] = 0.5 * axis
        for _ in range(10):
            env.step(a)
        end = env.world.hand_frames().palm_pos
        moved[origin] = float(np.linalg.norm(end - start))
        radius[origin] = (off_axis(start), off_axis(end))
        env.close()
    r0, r1 = radius["part_axis"]
    # 0.5 rad/s for 0.2 s about an axis r0 away: an arc of about 0.1 * r0
    assert moved["part_axis"] == pytest.approx(0.1 * r0, rel=0.35), (moved, radius)
    assert abs(r1 - r0) < 0.2 * moved["part_axis"], (moved, radius)
    assert moved["palm"] < 0.25 * moved["part_axis"], (moved, radius)
    with pytest.raises(DexError, match="twist_origin"):
        make("laptop", twist_origin="elbow")


def test_relative_hand_targets_are_the_start_plus_the_scaled_half_range(planned):
    env = make("laptop", instances=(0, 1), init_mode="grasp", inits_path=planned,
               hand_action="relative", hand_action_scale=0.25).unwrapped
    env.reset(seed=0)
    a = np.zeros(22)
    a[6:] = np.linspace(-1, 1, 16)
    lo, hi = env._hand_lower, env._hand_upper
    expected = np.clip(env._hand_start + 0.25 * a[6:] * (hi - lo) / 2, lo, hi)
    np.testing.assert_allclose(env._hand_targets(a), expected)
    env.close()


def test_part_surface_finger_term_is_zero_distance_in_contact_and_the_gap_elsewhere(planned):
    """r_finger with finger_target="part_surface": each distal link's distance to the
    functional part, checked against pybullet's own closest points and the ceiling lambda."""
    from stages.sim.bullet import p
    from stages.sim.tasks.config import RewardConfig

    rc = RewardConfig(finger_target="part_surface")
    env = make("laptop", instances=(0, 1), init_mode="grasp", inits_path=planned,
               grasp_start="execute", hand_action="relative", reward=rc).unwrapped
    env.reset(seed=0, options={"instance": 0, "placement_seed": 0})
    _, _, _, _, info = env.step(np.zeros(22))
    d = env._tip_part_distances(palm=True)  # laptop's success needs the palm on the lid
    world = env.world
    assert len(d) == 5
    for tip, got in zip([*env._distal_links, world.palm_link], d, strict=True):
        hits = p.getClosestPoints(world.robot.body_id, world.object_id, 0.5, linkIndexA=tip,
                                  linkIndexB=world.functional_link, physicsClientId=world.client)
        assert got == pytest.approx(max(0.0, min(h[8] for h in hits)), abs=1e-9)
    assert (d[:4] < 2e-3).sum() >= 2  # the closed fingers touch the lid
    assert info["r_finger"] == pytest.approx(float(np.minimum(-d, rc.finger_lambda).sum()), abs=2e-3)
    env.close()


def test_the_bucket_lift_is_its_lowest_point_so_tipping_it_over_is_not_a_lift():
    env = make("bucket")
    _, info = env.reset(seed=0)
    assert abs(info["lift_m"]) < 1e-3
    base, world = env.unwrapped, env.unwrapped.world
    com, quat = p.getBasePositionAndOrientation(world.object_id, physicsClientId=world.client)
    bottom0 = p.getAABB(world.object_id, -1, physicsClientId=world.client)[0][2]
    origin0 = base._read().object_pos[2]

    def place(position, orientation):
        p.resetBasePositionAndOrientation(world.object_id, position, orientation,
                                          physicsClientId=world.client)
        return base._status(base._read())

    raised = place([com[0], com[1], com[2] + 0.1], quat)
    assert raised["lift_m"] == pytest.approx(0.1, abs=1e-6)
    # On its side with its lowest point back on the table: its origin (at the bottom of the
    # footprint) has risen by about its radius, but the bucket is not lifted.
    on_side = p.multiplyTransforms([0, 0, 0], p.getQuaternionFromEuler([np.pi / 2, 0, 0]),
                                   [0, 0, 0], quat)[1]
    place(com, on_side)
    drop = p.getAABB(world.object_id, -1, physicsClientId=world.client)[0][2] - bottom0
    tipped = place([com[0], com[1], com[2] - drop], on_side)
    assert base._read().object_pos[2] - origin0 > 0.05
    assert abs(tipped["lift_m"]) < 1e-6
    env.close()
