"""The task environment: one DexArt task as a gymnasium env with the paper's MDP.

Observation (``Dict``), everything in the robot base frame:

* ``points`` (P, 3) float32: the RL camera's cloud (jittered at each reset) cropped to the
  task box, resampled to ``cloud_points`` (512) with DexArt's multiplicative noise, then the
  96 imagined hand points (``imagined_points=True``): (608, 3).
* ``state`` (32,) float32: the 22 joint angles, the palm's (``palm_center``) linear and angular
  velocity, the palm position, and t / horizon.
* ``goal`` (9,) float32: the goal point (the functional part's red ball, where the part is now)
  and the functional link's rotation in the 6-D form of Zhou et al. (its first two columns,
  x axis then y axis), which is continuous, unlike a quaternion's sign.

Action (22,) in [-1, 1]: palm twist then hand joint targets (`stages.sim.tasks.control`).
Physics 0.004 s, 5 substeps per action (50 Hz). The episode is truncated after ``horizon``
actions; with the reward's ``completion="terminal"`` it terminates at its first success (as
DexArt's laptop and faucet envs), otherwise success is reported, not ended on.

``info`` on every step: each reward term (``r_finger``, ``r_palm``, ``r_in``, ``progress_term``,
``grasp_bonus``, ``palm_bonus``, ``completion_bonus``, ``r_co``, ``palm_motion``, ``arm_qvel``, ``r_robot``, ``arm_collisions``,
``r_en``, ``r_re``, ``reward``), ``success`` (now), ``success_ever`` (at any step so far),
``progress``, ``grasped``, ``finger_groups``, ``palm_contact``, ``lift_m``, ``instance``,
``placement_seed`` and ``sim_unstable``; ``point_labels`` with ``info_labels=True``.

A simulation that blows up (non-finite state, an object faster than ``max_object_speed_mps``,
a joint faster than ``max_joint_speed_radps``) truncates the episode with
``info["sim_unstable"] = True``, a zero reward and the last good observation. Every reset
rebuilds the pybullet world from scratch (`World.reload`, about 40 ms), which is what makes a
seeded episode repeat exactly and what clears a blown-up state.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from stages.core.errors import ConfigError
from stages.sim.bullet import p, rotation_matrix
from stages.sim.cameras import Camera, crop_box, rl_camera
from stages.sim.objects import ObjectInstance, get_instance, instance_count
from stages.sim.pointcloud import sample_cloud
from stages.sim.robots.kinematics import IMAGINED_LINKS, POINTS_PER_LINK
from stages.sim.scene import placement_rng
from stages.sim.tasks.config import FINGER_SURFACE_MAX_M, FIXED_ARM_QPOS, TASK_RULES, EnvConfig
from stages.sim.tasks.control import (
    ACTION_DIM,
    ARM_DOF,
    arm_qvel,
    check_action,
    hand_targets,
    twist_from_action,
)
from stages.sim.tasks.inits import InitialGrasps
from stages.sim.world import (
    HOME_QPOS,
    FunctionalState,
    HandContacts,
    HandFrames,
    PhysicsConfig,
    World,
)

logger = logging.getLogger(__name__)

REWARD_TERMS: tuple[str, ...] = (
    "r_finger", "r_palm", "r_in", "progress_term", "grasp_bonus", "palm_bonus", "completion_bonus",
    "r_co",
    "palm_motion", "arm_qvel", "r_robot", "r_en", "r_re", "reward",
)
STATE_DIM = 32
GOAL_DIM = 9
IMAGINED_POINTS = len(IMAGINED_LINKS) * POINTS_PER_LINK
# Placement seeds drawn at reset in the fixed mode.
MAX_PLACEMENT_SEED = 2**31 - 1


def _rotation_angle(rotation: NDArray[np.float64]) -> float:
    """Geodesic angle (rad) of a rotation matrix."""
    return float(np.arccos(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)))


def _rotation_vector(rotation: NDArray[np.float64]) -> NDArray[np.float64]:
    """Axis times angle of a rotation matrix (scipy's is 10x slower for one matrix)."""
    angle = _rotation_angle(rotation)
    if angle > 3.0:  # near pi the skew part vanishes; let scipy handle it
        return Rotation.from_matrix(rotation).as_rotvec()
    skew = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0],
                     rotation[1, 0] - rotation[0, 1]])
    # angle / (2 sin angle) -> 1/2 as angle -> 0
    scale = 0.5 if angle < 1e-6 else angle / (2.0 * np.sin(angle))
    return scale * skew


@dataclass(frozen=True)
class _SimState:
    """Everything a step reads from pybullet after the physics, read once."""

    q: NDArray[np.float64]  # (22,) robot joints
    qvel: NDArray[np.float64]  # (22,)
    hand: HandFrames
    part: FunctionalState
    object_pos: NDArray[np.float64]  # (3,) object base link origin
    object_rot: NDArray[np.float64]  # (3, 3) object base link orientation
    object_bottom_z: float  # lowest point of the object's base link (the bucket's lift)
    object_linear: NDArray[np.float64]  # (3,) m/s
    object_angular: NDArray[np.float64]  # (3,) rad/s
    contacts: HandContacts


class ArticulationEnv(gym.Env[dict[str, NDArray[np.float32]], NDArray[np.float32]]):
    """One of the four DexArt tasks: the robot starts near an articulated object and must move
    its functional part (open the lid, turn the handle, lift the bucket).

    Subclasses set ``task``; keyword arguments are the fields of `EnvConfig` (or pass
    ``config=EnvConfig(...)``).

    ``reset(options=...)`` accepts ``instance`` (an index of the split) and ``placement_seed``
    to pick the episode's object and placement; otherwise both are drawn from the env's own
    generator (seeded by ``reset(seed=...)``). The grasp-based modes draw a planned row of
    ``inits_path`` instead, among the configured instances.
    """

    task: ClassVar[str]
    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, config: EnvConfig | None = None, **options: Any) -> None:
        if config is not None and options:
            raise ConfigError("pass either config=EnvConfig(...) or keyword options, not both")
        self.cfg = config if config is not None else EnvConfig.from_kwargs(**options)
        self.rules = TASK_RULES[self.task]
        cfg = self.cfg
        self.instance_indices = self._instance_indices()
        self.inits = (None if cfg.init_mode == "fixed"
                      else InitialGrasps.read(cfg.inits_path, self.task, cfg.split, cfg.objects_dir))
        self._init_rows = (None if self.inits is None
                           else self.inits.rows(self.instance_indices, cfg.init_mode))
        self._instances: dict[int, ObjectInstance] = {}
        self._fixed_qpos = HOME_QPOS.copy()
        if FIXED_ARM_QPOS[self.task] is not None:
            self._fixed_qpos[:ARM_DOF] = FIXED_ARM_QPOS[self.task]
        physics = PhysicsConfig(solver_iterations=cfg.solver_iterations)
        self.world = World(self.task, self.instance(self.instance_indices[0]), physics=physics)
        self._base_camera = rl_camera(self.task)
        self._crop = crop_box(self.task)
        self._dt = self.world.physics.time_step_s * self.world.physics.substeps
        robot = self.world.robot
        self._hand_lower, self._hand_upper = robot.lower[ARM_DOF:], robot.upper[ARM_DOF:]
        # Each tip frame's parent: the distal link that carries the fingertip's capsule.
        self._distal_links = [p.getJointInfo(robot.body_id, tip, physicsClientId=self.world.client)[16]
                              for tip in robot.tip_links.tolist()]

        n_points = cfg.cloud_points + (IMAGINED_POINTS if cfg.imagined_points else 0)
        self.observation_space = spaces.Dict({
            "points": spaces.Box(-np.inf, np.inf, (n_points, 3), np.float32),
            "state": spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
            "goal": spaces.Box(-np.inf, np.inf, (GOAL_DIM,), np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.camera: Camera = self._base_camera
        self.t = 0
        self._unstable = False
        self._last_obs: dict[str, NDArray[np.float32]] | None = None
        self._sim: _SimState | None = None

    # ---- construction ------------------------------------------------------------------
    def _instance_indices(self) -> tuple[int, ...]:
        cfg = self.cfg
        count = instance_count(cfg.split, cfg.objects_dir)
        indices = cfg.instances if cfg.instances is not None else tuple(range(count))
        bad = [i for i in indices if not 0 <= i < count]
        if bad:
            raise ConfigError(f"instances {bad} are out of range for the {cfg.split} split; "
                              f"expected 0 to {count - 1}")
        return indices

    def instance(self, index: int) -> ObjectInstance:
        """Object instance ``index`` of the configured split (cached)."""
        if index not in self._instances:
            self._instances[index] = get_instance(self.task, self.cfg.split, index,
                                                  self.cfg.objects_dir)
        return self._instances[index]

    # ---- gymnasium API -----------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"instance", "placement_seed"})
        if unknown:
            raise ConfigError(f"unknown reset option(s) {unknown}; expected instance, placement_seed")
        index, placement_seed, row = self._draw_episode(options)
        inst = self.instance(index)
        world = self.world
        # A fresh simulation per episode: the only way pybullet repeats a seeded episode exactly,
        # and it clears whatever a blown-up episode left.
        world.reload(inst)
        self._unstable = False
        xyz, yaw = inst.sample_placement(placement_rng(self.task, self.cfg.split, index, placement_seed),
                                         big=self.cfg.big)
        if row is not None:
            self.inits.check_placement(row, xyz, yaw)
        world.place_object(xyz, yaw)
        world.set_functional_q(inst.start_q)
        qpos = self._fixed_qpos if row is None else self.inits.qpos[self.cfg.init_mode][row]
        world.robot.reset_joints(qpos)
        self._hand_start = np.asarray(qpos[ARM_DOF:], dtype=np.float64).copy()
        if row is not None and self.cfg.init_mode == "grasp" and self.cfg.grasp_start == "execute":
            self._hand_start = self._execute_grasp(row)
        world.refresh_contacts()
        self.camera = self._base_camera.jittered(self.np_random)
        self.t = 0
        self.episode = {"instance": index, "placement_seed": placement_seed,
                        "init_row": -1 if row is None else row}
        sim = self._sim = self._read()
        self._object_z0 = sim.object_bottom_z
        self._palm_R0, self._part_R0 = sim.hand.palm_rot, self._palm_reference(sim)
        self._success_ever = False
        obs = self._observe(sim)
        info = {**self._status(sim), **self.episode, "sim_unstable": False, **self._labels_info()}
        return obs, info

    def step(self, action):
        if self._unstable:
            return self._blown_up_step()
        a = check_action(action)
        world, prev = self.world, self._sim
        jacobian = world.palm_jacobian(prev.q)
        twist = twist_from_action(a, self.cfg.control)
        if self.cfg.twist_origin == "part_axis":  # turn about the functional joint's axis line
            point, _ = world.functional_axis()
            twist[:3] += np.cross(twist[3:], prev.hand.palm_pos - point)
        qvel = arm_qvel(twist, jacobian, self.cfg.control)
        targets = np.concatenate([prev.q[:ARM_DOF] + qvel * self._dt,
                                  self._hand_targets(a)])
        self.t += 1
        if not np.all(np.isfinite(targets)):  # the state went bad outside a step
            return self._blow_up("non-finite arm Jacobian")
        world.robot.set_targets(targets)
        world.step(world.physics.substeps)
        sim = self._read()
        if self._blew_up(sim):
            return self._blow_up("non-finite or runaway state")
        self._sim = sim
        status = self._status(sim)
        terms = self._reward_terms(sim, prev, status)
        obs = self._observe(sim)
        terminated = status["success"] and self.cfg.reward.completion == "terminal"
        truncated = not terminated and self.t >= self.cfg.horizon
        info = {**status, **terms, **self.episode, "sim_unstable": False, **self._labels_info()}
        return obs, float(terms["reward"]), terminated, truncated, info

    def _tip_part_distances(self, palm: bool = False) -> NDArray[np.float64]:
        """(4,) each finger's distal link's closest distance to the functional part (0 in
        contact), at most `FINGER_SURFACE_MAX_M`; with ``palm``, (5,): the palm link's last.
        The tip frames themselves have no shape: the distance is their parent's, the link with
        the fingertip's collision capsule."""
        world = self.world
        robot = world.robot
        links = self._distal_links + ([world.palm_link] if palm else [])
        out = np.full(len(links), FINGER_SURFACE_MAX_M)
        for i, tip in enumerate(links):
            for link in world.functional_links:
                hits = p.getClosestPoints(robot.body_id, world.object_id, FINGER_SURFACE_MAX_M,
                                          linkIndexA=tip, linkIndexB=link,
                                          physicsClientId=world.client)
                for h in hits:
                    out[i] = min(out[i], max(float(h[8]), 0.0))
        return out

    def _execute_grasp(self, row: int) -> NDArray[np.float64]:
        """Approach and close the planned grasp of inits row ``row`` (``grasp_start="execute"``);
        return the hand's joint targets at the end, the start of the relative hand action."""
        from stages.grasping.execute import ExecuteSettings, execute_grasp

        inits = self.inits
        settings = ExecuteSettings(press_s=self.cfg.grasp_press_s,
                                   press_speed_mps=self.cfg.grasp_press_mps)
        done = execute_grasp(self.world, inits.pregrasp_qpos[row], inits.qpos["grasp"][row],
                             int(inits.hand_type[row]), settings, self.cfg.control)
        return np.clip(np.asarray(done.targets[ARM_DOF:]), self._hand_lower, self._hand_upper)

    def _hand_targets(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        """The 16 hand joint targets of a clipped action (absolute or relative, see EnvConfig)."""
        if self.cfg.hand_action == "absolute":
            return hand_targets(a, self._hand_lower, self._hand_upper)
        half = 0.5 * (self._hand_upper - self._hand_lower)
        return np.clip(self._hand_start + self.cfg.hand_action_scale * a[ARM_DOF:] * half,
                       self._hand_lower, self._hand_upper)

    def close(self) -> None:
        if getattr(self, "world", None) is not None:
            self.world.close()

    # ---- simulation state --------------------------------------------------------------
    def _read(self) -> _SimState:
        world = self.world
        q, qvel = world.joint_state()
        pos, quat = world.object_pose()
        linear, angular = world.object_velocity()
        rot = rotation_matrix(quat)
        return _SimState(q, qvel, world.hand_frames(), world.functional_state(), pos, rot,
                         world.object_bottom_z(), linear, angular, world.hand_contacts())

    def _observe(self, sim: _SimState) -> dict[str, NDArray[np.float32]]:
        points, labels = self.world.cloud(self.camera)
        points, labels = sample_cloud(points, labels, self.np_random, box=self._crop,
                                      n=self.cfg.cloud_points)
        if self.cfg.imagined_points:
            points = np.concatenate([points, self.world.imagined_points().astype(np.float32)])
        hand, part = sim.hand, sim.part
        state = np.concatenate([sim.q, hand.palm_linear, hand.palm_angular, hand.palm_pos,
                                [self.t / self.cfg.horizon]])
        goal = np.concatenate([part.goal_point, part.link_rot[:, 0], part.link_rot[:, 1]])
        obs = {"points": points, "state": state.astype(np.float32), "goal": goal.astype(np.float32)}
        self._last_obs = obs
        self._last_labels = labels
        return obs

    def _labels_info(self) -> dict[str, NDArray[np.int8]]:
        """Ground-truth labels of the observed cloud's points, for debugging only."""
        return {"point_labels": self._last_labels} if self.cfg.info_labels else {}

    # ---- task state --------------------------------------------------------------------
    def _status(self, sim: _SimState) -> dict[str, Any]:
        """Progress, contacts, grasped and success now."""
        rules, contacts = self.rules, sim.contacts
        near = np.linalg.norm(sim.hand.palm_pos - sim.part.goal_point) < rules.grasp.palm_distance_m
        grasped = bool(near and len(contacts.finger_groups) >= rules.grasp.min_finger_groups
                       and (contacts.palm or not rules.grasp.needs_palm))
        progress = float(self.world.instance.progress(sim.part.q))
        # The base's lowest point, not its origin: a bucket tipped on its side is not lifted
        # (its origin, at the bottom, rises by its radius; policies learned to tip it for that).
        lift_m = sim.object_bottom_z - self._object_z0
        success = grasped or not rules.success_needs_grasp
        if rules.success_progress is not None:
            success = success and progress > rules.success_progress
        if rules.success_angle_rad is not None:
            inst = self.world.instance
            turned = (sim.part.q - inst.start_q) * np.sign(inst.done_q - inst.start_q)
            success = success and turned > rules.success_angle_rad
        if rules.success_lift_m is not None:
            success = success and lift_m > rules.success_lift_m
        self._success_ever = self._success_ever or success
        return {
            "success": bool(success),
            "success_ever": bool(self._success_ever),
            "progress": progress,
            "grasped": grasped,
            "finger_groups": len(contacts.finger_groups),
            "palm_contact": contacts.palm,
            "arm_collisions": contacts.arm_links,
            "lift_m": lift_m,
        }

    def _palm_reference(self, sim: _SimState) -> NDArray[np.float64]:
        """The rotation r_palm holds the palm's turn to: the functional part's or the base's."""
        frame = self.cfg.reward.palm_frame
        frame = self.rules.palm_follows if frame == "task" else frame
        return sim.object_rot if frame == "base" else sim.part.link_rot

    def task_progress(self, status: dict[str, Any]) -> float:
        """Progress(task) of the completion reward (the bucket adds its lift, see config.py)."""
        if self.rules.success_lift_m is None:
            return status["progress"]
        lift = float(np.clip(status["lift_m"] / self.rules.success_lift_m, 0.0, 1.0))
        return 0.5 * status["progress"] + 0.5 * lift

    def _reward_terms(self, sim: _SimState, prev: _SimState, status: dict[str, Any]) -> dict[str, float]:
        """Every term of R = alpha r_in + beta r_co + eta r_re (config.py gives the reading)."""
        rc, hand = self.cfg.reward, sim.hand
        if rc.finger_target == "part_surface":
            # The fingertips and, where success needs the palm on the part (laptop, faucet),
            # the palm: what DexArt's "grasped" counts.
            distances = self._tip_part_distances(palm=self.rules.grasp.needs_palm)
        else:
            distances = np.linalg.norm(hand.tips - sim.part.goal_point, axis=1)
        weights = np.ones(len(distances))
        ceilings = np.full(len(distances), rc.finger_lambda)
        weights[4:], ceilings[4:] = rc.palm_weight, rc.palm_lambda  # the palm's term, if any
        r_finger = float((weights * np.minimum(-distances, ceilings)).sum())
        palm_turn = hand.palm_rot @ self._palm_R0.T
        part_turn = self._palm_reference(sim) @ self._part_R0.T
        r_palm = -min(_rotation_angle(palm_turn @ part_turn.T), rc.palm_gamma)
        r_in = r_finger + r_palm

        progress = self.task_progress(status)
        held = {"none": True, "grasped": status["grasped"],
                "fingers": status["finger_groups"] >= self.rules.grasp.min_finger_groups}
        progress_term = progress if held[rc.progress_gate] else rc.progress_gate_floor * progress
        completion_bonus = (rc.completion_delta * (self.cfg.horizon - self.t)
                            if status["success"] else 0.0)
        grasp_bonus = rc.grasp_bonus if status["grasped"] else 0.0
        if rc.grasp_bonus_scale == "progress":
            grasp_bonus *= progress
        palm_bonus = (rc.palm_bonus * progress
                      if status["palm_contact"] and self.rules.grasp.needs_palm else 0.0)
        r_co = progress_term + grasp_bonus + palm_bonus + completion_bonus

        motion = np.concatenate([hand.palm_pos - prev.hand.palm_pos,
                                 _rotation_vector(hand.palm_rot @ prev.hand.palm_rot.T)])
        palm_motion = float(np.linalg.norm(motion))
        arm_qvel_norm = float(np.linalg.norm(sim.qvel[:ARM_DOF]))
        r_robot = -(rc.palm_motion_weight * palm_motion + rc.arm_qvel_weight * arm_qvel_norm)
        r_en = -rc.collision_weight * float(sim.contacts.arm_links)
        r_re = r_robot + r_en
        reward = rc.alpha * r_in + rc.beta * r_co + rc.eta * r_re
        return {
            "r_finger": r_finger, "r_palm": r_palm, "r_in": r_in,
            "progress_term": progress_term, "grasp_bonus": grasp_bonus, "palm_bonus": palm_bonus,
            "completion_bonus": completion_bonus, "r_co": r_co,
            "palm_motion": palm_motion, "arm_qvel": arm_qvel_norm, "r_robot": r_robot,
            "r_en": r_en, "r_re": r_re, "reward": reward,
        }

    # ---- blow-ups ----------------------------------------------------------------------
    def _blew_up(self, sim: _SimState) -> bool:
        cfg = self.cfg
        values = np.concatenate([sim.q, sim.qvel, sim.object_pos, sim.object_linear,
                                 sim.object_angular, sim.hand.palm_pos, [sim.part.q, sim.part.qvel]])
        if not np.all(np.isfinite(values)):
            return True
        return bool(np.abs(sim.qvel).max() > cfg.max_joint_speed_radps
                    or abs(sim.part.qvel) > cfg.max_joint_speed_radps
                    or np.linalg.norm(sim.object_linear) > cfg.max_object_speed_mps
                    or np.linalg.norm(sim.object_angular) > cfg.max_joint_speed_radps)

    def _blow_up(self, why: str):
        self._unstable = True
        logger.warning("%s: the simulation blew up at step %d (%s; instance %d, placement seed %d); "
                       "truncating the episode", self.task, self.t, why, self.episode["instance"],
                       self.episode["placement_seed"])
        return self._blown_up_step()

    def _blown_up_step(self):
        zero = dict.fromkeys(REWARD_TERMS, 0.0)
        info = {"success": False, "success_ever": self._success_ever, "progress": 0.0,
                "grasped": False, "finger_groups": 0, "palm_contact": False, "arm_collisions": 0,
                "lift_m": 0.0, **zero, **self.episode, "sim_unstable": True}
        obs = {k: v.copy() for k, v in self._last_obs.items()}
        return obs, 0.0, False, True, info

    # ---- episode draw ------------------------------------------------------------------
    def _draw_episode(self, options: dict[str, Any]) -> tuple[int, int, int | None]:
        """(instance, placement seed, inits row or None) of the next episode."""
        rng = self.np_random
        index = options.get("instance")
        if index is not None and int(index) not in self.instance_indices:
            raise ConfigError(f"instance {index} is not in this env's instances "
                              f"{list(self.instance_indices)}")
        seed = options.get("placement_seed")
        if self.inits is None:
            index = int(index) if index is not None else int(rng.choice(self.instance_indices))
            seed = int(seed) if seed is not None else int(rng.integers(MAX_PLACEMENT_SEED))
            return index, seed, None
        if index is not None and seed is not None:
            row = self.inits.lookup(int(index), int(seed), self.cfg.init_mode)
        else:
            rows = self._init_rows
            if index is not None:
                rows = rows[self.inits.instance[rows] == int(index)]
                if len(rows) == 0:
                    raise ConfigError(f"{self.inits.path} has no {self.cfg.init_mode} start for instance {index}")
            if seed is not None:
                rows = rows[self.inits.seed[rows] == int(seed)]
                if len(rows) == 0:
                    raise ConfigError(f"{self.inits.path} has no {self.cfg.init_mode} start with placement seed {seed}")
            row = int(rng.choice(rows))
        return int(self.inits.instance[row]), int(self.inits.seed[row]), row
