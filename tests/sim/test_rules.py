"""Each task's success rule and the reward's interaction terms on constructed states.

A real env is reset (so the world, the instance and the start frames are the task's own); then
`_SimState`s read from it are edited (palm position, contacts, joint position, lift, fingertip
and palm frames) and passed to the env's rule and reward, and the results checked against what
dexart-benchmark.md's rule and the paper's formulas give by hand.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import replace

import gymnasium
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stages.sim.tasks import ENV_IDS
from stages.sim.tasks.config import TASK_RULES, RewardConfig
from stages.sim.world import HandContacts

ALL_GROUPS = frozenset({"ff", "mf", "rf", "th"})


@contextmanager
def reset_env(task: str, **options):
    """The task's env on test instance 0, reset with seed 0; closed afterwards."""
    e = gymnasium.make(ENV_IDS[task], split="test", instances=(0,), **options).unwrapped
    e.reset(seed=0)
    try:
        yield e
    finally:
        e.close()


@contextmanager
def rewarded(env, reward: RewardConfig):
    """The env with ``reward`` in place of its reward config, restored afterwards."""
    before = env.cfg
    env.cfg = replace(before, reward=reward)
    try:
        yield env
    finally:
        env.cfg = before


@pytest.fixture(scope="module", params=["laptop", "faucet", "toilet", "bucket"])
def env(request):
    with reset_env(request.param) as e:
        yield e


def _q_at(env, progress: float) -> float:
    """The functional joint position at ``progress`` (between the start and the done position;
    a "symmetric" progress, the bucket's, measures from the done position both ways)."""
    inst = env.world.instance
    return float(inst.start_q + progress * (inst.done_q - inst.start_q))


def _state(env, *, palm_offset: float = 0.0, groups=ALL_GROUPS, palm: bool = True,
           progress: float | None = None, turned: float | None = None, lift: float = 0.0):
    """The env's current state with the palm ``palm_offset`` m from the goal point, these
    contacts, the functional joint at ``progress`` (or turned by ``turned`` rad) and the object
    base's lowest point raised ``lift`` m."""
    sim = env._read()
    goal = sim.part.goal_point
    hand = replace(sim.hand, palm_pos=goal + np.array([0.0, 0.0, palm_offset]))
    part = sim.part
    inst = env.world.instance
    if progress is not None:
        part = replace(part, q=_q_at(env, progress))
    if turned is not None:
        part = replace(part, q=float(inst.start_q + turned * np.sign(inst.done_q - inst.start_q)))
    contacts = HandContacts(finger_groups=frozenset(groups), palm=palm, arm_links=0)
    return replace(sim, hand=hand, part=part, contacts=contacts,
                   object_bottom_z=env._object_z0 + lift)


def test_grasped_follows_the_rule_of_each_task(env):
    rule = TASK_RULES[env.task].grasp
    inside, outside = 0.5 * rule.palm_distance_m, 1.5 * rule.palm_distance_m
    enough = frozenset(sorted(ALL_GROUPS)[: rule.min_finger_groups])
    too_few = frozenset(sorted(ALL_GROUPS)[: rule.min_finger_groups - 1])
    assert env._status(_state(env, palm_offset=inside, groups=enough, palm=True))["grasped"]
    assert not env._status(_state(env, palm_offset=outside, groups=enough, palm=True))["grasped"]
    assert not env._status(_state(env, palm_offset=inside, groups=too_few, palm=True))["grasped"]
    # the palm's own contact counts only where the rule needs it (laptop, faucet)
    no_palm = env._status(_state(env, palm_offset=inside, groups=enough, palm=False))["grasped"]
    assert no_palm is (not rule.needs_palm)


@pytest.mark.parametrize("task", ["laptop", "toilet"])
def test_lid_success_needs_progress_over_095_and_the_grasp(task):
    with reset_env(task) as e:
        assert TASK_RULES[task].success_progress == 0.95
        assert not e._status(_state(e, progress=0.94))["success"]
        status = e._status(_state(e, progress=0.96))
        assert status["success"] and status["progress"] == pytest.approx(0.96)
        assert not e._status(_state(e, progress=0.96, groups={"th"}))["success"]  # not grasped
        e._success_ever = False


def test_faucet_success_needs_15_rad_turned_and_the_grasp():
    with reset_env("faucet") as e:
        assert not e._status(_state(e, turned=1.45))["success"]
        assert e._status(_state(e, turned=1.55))["success"]
        assert not e._status(_state(e, turned=1.55, palm=False))["success"]


def test_bucket_success_needs_progress_over_07_and_the_lift_but_no_contact():
    with reset_env("bucket") as e:
        far = 10.0  # the hand far away, touching nothing: the bucket's rule needs no grasp
        assert e._status(_state(e, progress=0.75, lift=0.26, palm_offset=far, groups=(),
                                palm=False))["success"]
        assert not e._status(_state(e, progress=0.65, lift=0.26))["success"]
        assert not e._status(_state(e, progress=0.75, lift=0.24))["success"]
        # its completion progress: half the handle's, half the lift's share of 0.25 m
        status = e._status(_state(e, progress=0.6, lift=0.1))
        assert e.task_progress(status) == pytest.approx(0.5 * 0.6 + 0.5 * 0.1 / 0.25)


def test_success_ever_latches():
    with reset_env("laptop") as e:
        e._status(_state(e, progress=0.96))
        later = e._status(_state(e, progress=0.5))
        assert later["success_ever"] and not later["success"]


def test_r_finger_and_r_palm_against_hand_computed_values():
    """goal_point: r_finger = sum_i min(-|X_i - X_object|, lambda); r_palm = -min(angle
    between the palm's and the part's turns since the start, gamma); grasp_bonus while
    grasped."""
    rc = RewardConfig(finger_lambda=-0.03, palm_gamma=0.5, finger_target="goal_point",
                      grasp_bonus=0.25)
    with reset_env("laptop", reward=rc) as e:
        prev = e._read()
        goal = prev.part.goal_point
        offsets = np.array([[0.01, 0, 0], [0, 0.1, 0], [0, 0, -0.2], [0.3, 0.4, 0]])  # 1, 10, 20, 50 cm
        turn = Rotation.from_rotvec([0.0, 0.0, 0.2]).as_matrix()  # the palm turned 0.2 rad
        hand = replace(prev.hand, tips=goal + offsets, palm_rot=turn @ e._palm_R0)
        sim = replace(_state(e, progress=0.3), hand=hand)
        status = e._status(sim)
        terms = e._reward_terms(sim, prev, status)
        assert terms["r_finger"] == pytest.approx(-0.03 - 0.1 - 0.2 - 0.5)
        assert terms["r_palm"] == pytest.approx(-0.2)
        assert terms["grasp_bonus"] == (0.25 if status["grasped"] else 0.0)
        # the palm turned further than gamma: the penalty is capped
        big = Rotation.from_rotvec([0.0, 0.0, 0.9]).as_matrix()
        sim2 = replace(sim, hand=replace(hand, palm_rot=big @ e._palm_R0))
        assert e._reward_terms(sim2, prev, e._status(sim2))["r_palm"] == pytest.approx(-0.5)
        # scaled by the progress: the same grasped state pays grasp_bonus x progress
        rc_p = RewardConfig(finger_target="goal_point", grasp_bonus=0.25, grasp_bonus_scale="progress")
        with rewarded(e, rc_p):
            held = _state(e, progress=0.4)
            status = e._status(held)
            assert status["grasped"]
            assert e._reward_terms(held, prev, status)["grasp_bonus"] == pytest.approx(0.25 * 0.4)
        # not grasped (no contact): no bonus
        sim3 = replace(sim, contacts=HandContacts(frozenset(), False, 0))
        assert e._reward_terms(sim3, prev, e._status(sim3))["grasp_bonus"] == 0.0


def test_r_palm_follows_the_bucket_body_and_the_other_tasks_part():
    """palm_frame "task": r_palm holds the palm's turn to the functional part's (a lid turns
    with the hand), but to the bucket's body (the bail turns in the hook); "part" and "base"
    choose one for every task."""
    bail_up = Rotation.from_rotvec([1.2, 0.0, 0.0]).as_matrix()  # the part turned 1.2 rad
    tilt = Rotation.from_rotvec([0.0, 0.3, 0.0]).as_matrix()  # the base turned 0.3 rad
    for task, expected in (("bucket", {"task": -0.3, "part": -1.0, "base": -0.3}),
                           ("laptop", {"task": -1.0, "part": -1.0, "base": -0.3})):
        with reset_env(task) as e:
            prev = e._read()
            # the palm keeps its start orientation; the part turned, the base tilted
            sim = replace(prev, part=replace(prev.part, link_rot=bail_up @ prev.part.link_rot),
                          object_rot=tilt @ prev.object_rot)
            for frame, value in expected.items():
                with rewarded(e, RewardConfig(finger_target="goal_point", palm_frame=frame)):
                    # the start reference is taken at reset: take it again for this frame
                    e._part_R0 = e._palm_reference(prev)
                    got = e._reward_terms(sim, prev, e._status(sim))["r_palm"]
                    assert got == pytest.approx(value, abs=1e-6), (task, frame)
            # the palm turned rigidly with the part: nothing to pay where it follows the part
            turned = replace(sim, hand=replace(prev.hand, palm_rot=bail_up @ e._palm_R0))
            with rewarded(e, RewardConfig(finger_target="goal_point", palm_frame="part")):
                e._part_R0 = e._palm_reference(prev)
                assert e._reward_terms(turned, prev, e._status(turned))["r_palm"] == pytest.approx(0.0, abs=1e-6)


def test_part_surface_r_finger_weighs_the_palm_term():
    """part_surface on a task whose success needs the palm: four distal-link terms and the
    palm's, each min(-d, lambda), the palm's times palm_weight and under its own palm_lambda."""
    rc = RewardConfig(finger_lambda=-0.03, finger_target="part_surface", palm_weight=4.0)
    with reset_env("laptop", reward=rc) as e:
        sim = e._read()
        d = np.array([0.0, 0.01, 0.05, 0.2, 0.08])  # four links, then the palm
        e._tip_part_distances = lambda palm=False: d if palm else d[:4]
        terms = e._reward_terms(sim, sim, e._status(sim))
        assert terms["r_finger"] == pytest.approx(-0.03 - 0.03 - 0.05 - 0.2 + 4.0 * -0.08)
        # the palm's own ceiling: 1 cm off the part it still pulls, the fingertips' stays 3 cm
        d[4] = 0.01
        tight = RewardConfig(finger_lambda=-0.03, finger_target="part_surface", palm_weight=4.0,
                             palm_lambda=-0.002)
        with rewarded(e, tight):
            terms = e._reward_terms(sim, sim, e._status(sim))
        assert terms["r_finger"] == pytest.approx(-0.03 - 0.03 - 0.05 - 0.2 + 4.0 * -0.01)
        with rewarded(e, rc):
            terms = e._reward_terms(sim, sim, e._status(sim))
        assert terms["r_finger"] == pytest.approx(-0.03 - 0.03 - 0.05 - 0.2 + 4.0 * -0.03)


def test_palm_bonus_pays_palm_contact_times_progress_where_success_needs_the_palm(env):
    """palm_bonus x Progress(task) per step while the palm touches the functional part, on the
    tasks whose grasp rule needs the palm (laptop, faucet); nothing elsewhere or off the part."""
    with rewarded(env, RewardConfig(finger_target="goal_point", palm_bonus=0.5)):
        # one finger group: not "grasped", so only the palm's contact can pay
        on = _state(env, groups=frozenset({"th"}), palm=True, progress=0.6)
        off = _state(env, groups=frozenset({"th"}), palm=False, progress=0.6)
        term_on = env._reward_terms(on, on, env._status(on))
        term_off = env._reward_terms(off, off, env._status(off))
        progress = env.task_progress(env._status(on))
        if TASK_RULES[env.task].grasp.needs_palm:
            assert progress > 0.3
            assert term_on["palm_bonus"] == pytest.approx(0.5 * progress)
            assert term_on["r_co"] - term_off["r_co"] == pytest.approx(0.5 * progress)
        else:
            assert term_on["palm_bonus"] == 0.0
        assert term_off["palm_bonus"] == 0.0


def test_progress_gate_pays_progress_only_while_the_hand_holds_the_part(env):
    """progress_gate "fingers": r_co's progress only with the grasp rule's number of finger
    groups on the part; "grasped": only while the whole rule holds; "none": always."""
    rule = TASK_RULES[env.task].grasp
    enough = frozenset(sorted(ALL_GROUPS)[: rule.min_finger_groups])
    too_few = frozenset(sorted(ALL_GROUPS)[: rule.min_finger_groups - 1])
    held = _state(env, groups=enough, palm=True, progress=0.6)
    loose = _state(env, groups=too_few, palm=True, progress=0.6)
    far = _state(env, groups=enough, palm=True, progress=0.6,
                 palm_offset=1.5 * rule.palm_distance_m)  # fingers on, but not "grasped"
    progress = env.task_progress(env._status(held))
    assert progress > 0.3
    for gate, pays in {"none": (True, True, True), "fingers": (True, False, True),
                       "grasped": (True, False, False)}.items():
        with rewarded(env, RewardConfig(finger_target="goal_point", progress_gate=gate)):
            got = [env._reward_terms(s, s, env._status(s))["progress_term"] for s in (held, loose, far)]
        assert got == pytest.approx([progress if p else 0.0 for p in pays]), gate
        # With a floor f, a shut gate pays f x progress and an open one all of it.
        with rewarded(env, RewardConfig(finger_target="goal_point", progress_gate=gate,
                                        progress_gate_floor=0.3)):
            got = [env._reward_terms(s, s, env._status(s))["progress_term"] for s in (held, loose, far)]
        assert got == pytest.approx([progress if p else 0.3 * progress for p in pays]), gate


@pytest.mark.parametrize("field, value, says", [
    ("finger_lambda", 0.1, "reward.finger_lambda must be <= 0"),
    ("palm_lambda", float("inf"), "reward.palm_lambda must be"),
    ("palm_lambda", 0.01, "reward.palm_lambda must be <= 0"),
    ("palm_gamma", 0.0, "reward.palm_gamma must be > 0"),
    ("palm_bonus", -0.5, "reward.palm_bonus must be >= 0"),
    ("alpha", float("nan"), "reward.alpha must be a finite number"),
    ("progress_gate", "always", "progress_gate"),
    ("progress_gate_floor", 1.5, "reward.progress_gate_floor must be <= 1"),
    ("progress_gate_floor", float("nan"), "reward.progress_gate_floor must be a finite number"),
    ("palm_frame", "lid", "palm_frame"),
])
def test_reward_config_rejects_out_of_range_coefficients(field, value, says):
    from stages.core.errors import ConfigError

    with pytest.raises(ConfigError, match=says):
        RewardConfig(**{field: value})
