"""Configs of the task environments: the reward's coefficients, each task's rules, the options.

Every number of the MDP that is not physics lives here, in frozen dataclasses, so a run's
config says exactly which reward and which success rule it trained against.

The reward is the paper's (§Method, Reinforcement Learning)::

    R = alpha * r_in + beta * r_co + eta * r_re
    r_in  = r_finger + r_palm
    r_finger = sum over fingertips i of min(-|X_i - X_object|, lambda)
    r_palm   = -min(angle(Y_palm, Y_object), gamma)
    r_co  = Progress(task) + delta * IsCompletion * (H_s - H_c)  [+ grasp_bonus * IsGrasped]
                                                              [+ palm_bonus * IsPalmOn * Progress]
    r_re  = r_robot + r_en
    r_robot = -(|G_{t+1,palm} - G_{t,palm}| + q_vel)
    r_en    = -sum over arm links j of IsCollision(j, object)

How the text is read where it leaves room:

* ``r_finger``: taken literally. ``-|X_i - X_object|`` is never positive, so ``lambda`` must be
  negative to act: it is a ceiling, reached when a fingertip is within ``-lambda`` of the goal
  point, so the term stops pulling once the finger is at the part and does not jump as
  contacts come and go (the paper's "prevent abrupt changes"). A fingertip touches the part's
  surface, not the red ball's centre, so the ceiling also stops it pushing into the part.
* ``r_palm``: the text prints ``min(|Y_palm - Y_object|, gamma)`` with a plus sign, which would
  reward turning the palm away from the part; we read it as the penalty the prose describes
  ("ensures that the proper amount of force is applied"), capped at ``gamma``. Rotations of a
  palm and of a lid have no common zero, so ``Y`` is each one's rotation since the episode
  started: the term is the angle between how far the palm turned and how far the functional
  part turned, 0 while the hand turns rigidly with the part (what a held lid or lever needs).
  The bucket is the exception (``TaskRules.palm_follows``): its bail turns in the hand's hook
  while the palm keeps its orientation and the bucket hangs from it, so there ``Y_object`` is the
  bucket's body (the base link). Measured against the bail, the scripted bucket solution pays
  -159 of r_palm over an episode (the cap at every step once the bail has turned by 1 rad) and
  any partial swing of the bail costs more in r_palm than its progress pays, so PPO learned to
  leave the bail lying (results/bucket, 110 k steps, 0 %).
* ``X``: the four fingertip frames (``ff_tip`` ... ``th_tip``); ``X_object`` and the goal
  point: the functional part's red ball where the part is now; the palm is ``palm_center``.
* ``IsCompletion``: the task's success now; ``H_s`` the horizon, ``H_c`` the step just taken
  (1 to ``H_s``), so finishing early pays more. ``completion`` "per_step" (the default) pays it
  on every step that succeeds and runs the episode on; "terminal" ends the episode at its first
  success, so the bonus is paid once, as DexArt's laptop and faucet envs do (their
  ``early_done``: ``(horizon - step) * 1.2 * progress``, and progress paid only while grasped).
  With a small ``delta`` and the episode running on, an opened lid pays its progress every
  step whether or not the hand holds it, and the success the benchmark counts pays almost
  nothing more.
* ``grasp_bonus * IsGrasped`` (ours, 0 by default: the paper's reward has no such term; times
  ``Progress(task)`` with ``grasp_bonus_scale="progress"``): a reward per step while the
  task's "grasped" rule holds (palm near the part, enough finger
  groups and, for laptop and faucet, the palm on it). Success needs that rule; without the
  term nothing but the rare success itself rewards the palm's contact, and trained laptop
  policies opened the lid fully with two or three finger groups on it and the palm off.
* ``palm_bonus * IsPalmOn * Progress(task)`` (ours, 0 by default): where success needs the
  palm on the part (laptop, faucet), a reward per step while the palm link touches the
  functional part, in proportion to progress (so pressing the palm on a closed lid pays
  nothing); it rewards the one condition of "grasped" that those policies missed.
* ``progress_gate`` (ours, "none" by default, the paper's): r_co's ``Progress(task)`` is paid
  only while the hand holds the part ("fingers": the grasp rule's number of finger groups on
  it; "grasped": the whole rule); the two bonuses above use the ungated progress.
  ``progress_gate_floor`` (0 by default) is the share of progress paid while the gate is shut:
  r_co's term is ``Progress(task) * (f + (1 - f) * held)``, between the paper's (1) and a hard
  gate (0).
* ``Progress(task)``: the object's progress (0 at the start state, 1 done); for the bucket,
  whose success also needs the base lifted, the mean of the handle's progress and the lift's
  share of the required lift (capped at 1), so that lifting is rewarded before it succeeds. The
  lift is the rise of the base link's lowest point (its collision shapes' world box), not of its
  origin: the origin sits at the bottom of the footprint and rises by the bucket's radius when the
  bucket is tipped on its side, which a policy (results/bucket, 120 k steps) learned to do for the
  reward.
* ``|G_{t+1} - G_t|``: the norm of the palm's 6-D motion over the step (translation in m and
  rotation vector in rad); ``q_vel``: the norm of the six arm joint velocities (rad/s).
* ``IsCollision(j, object)``: arm link ``j`` (the paper's "joint meshes": ``link1`` to
  ``link6``, the links the arm's joints move) touches any link of the object in the last
  physics step; the hand's links and the fixed base do not count.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from stages.core.errors import ConfigError, UnknownNameError, check_range
from stages.sim.objects import check_split

INIT_MODES: tuple[str, ...] = ("fixed", "grasp", "mgp", "mgpr")
WORKSPACES: tuple[str, ...] = ("normal", "big")
HAND_ACTIONS: tuple[str, ...] = ("absolute", "relative")
GRASP_STARTS: tuple[str, ...] = ("teleport", "execute")
TWIST_ORIGINS: tuple[str, ...] = ("palm", "part_axis")
FINGER_TARGETS: tuple[str, ...] = ("goal_point", "part_surface")
GRASP_BONUS_SCALES: tuple[str, ...] = ("flat", "progress")
PROGRESS_GATES: tuple[str, ...] = ("none", "fingers", "grasped")
# What r_palm compares the palm's turn with: the task's choice (TaskRules.palm_follows), the
# functional part, or the object's base link.
PALM_FRAMES: tuple[str, ...] = ("task", "part", "base")
# How r_co's completion term pays: "per_step" (delta (H_s - H_c) on every step that succeeds, the
# episode running on to the horizon) or "terminal" (the episode ends at the first success, which
# pays delta (H_s - H_c) once: DexArt's laptop and faucet envs, whose early_done ends the episode
# with (horizon - step) x 1.2 x progress).
COMPLETIONS: tuple[str, ...] = ("per_step", "terminal")
# Fingertips farther than this from the functional part count as this far (part_surface).
FINGER_SURFACE_MAX_M = 0.5


@dataclass(frozen=True)
class RewardConfig:
    """Coefficients of the paper's reward (see the module docstring for each term).

    The paper gives none of the values; these are ours, chosen so that the terms have similar
    magnitudes per step (r_in about -0.5 near the part, r_co up to about 1 before success, r_re
    about -0.1 in smooth motion).
    """

    alpha: float = 0.5  # weight of r_in
    beta: float = 1.0  # weight of r_co
    eta: float = 0.1  # weight of r_re
    finger_lambda: float = -0.03  # lambda: ceiling of each fingertip's -distance (m), <= 0
    palm_gamma: float = 1.0  # gamma: cap of the palm's rotation error (rad), > 0
    completion_delta: float = 0.01  # delta: the completion bonus per remaining step
    completion: str = "per_step"  # "per_step" or "terminal" (COMPLETIONS; see above)
    grasp_bonus: float = 0.0  # per step while the task's "grasped" rule holds (ours), >= 0
    # "flat": grasp_bonus per grasped step; "progress": grasp_bonus x Progress(task) per grasped
    # step, so that holding the part pays as it moves (success is both at once). Flat, a
    # laptop policy learned to press its palm on the closed lid and keep it there.
    grasp_bonus_scale: str = "flat"
    # part_surface, where success needs the palm on the part: the palm's term's weight in
    # r_finger (ours; the fingertips' is 1). Executed laptop grasps start with the palm 5-10 cm
    # off the lid, and at weight 1 the pull to close that is a few hundredths of the reward.
    palm_weight: float = 1.0
    # part_surface, where success needs the palm on the part: the ceiling of the palm's
    # -distance in r_finger (m, <= 0; ours, lambda's for the fingertips). At lambda's 3 cm the
    # term stops pulling a palm that hovers 1-3 cm off the lid, where the contact is missing.
    palm_lambda: float = -0.03
    # Per step while the palm touches the functional part, times Progress(task) (ours), >= 0;
    # only where success needs the palm on the part (laptop, faucet). Laptop policies opened
    # the lid with the fingertips and the palm 0-3 cm off it, where palm_weight's term is at
    # its lambda ceiling and says nothing more.
    palm_bonus: float = 0.0
    # When r_co's Progress(task) pays (ours; "none" is the paper's: always): "fingers", only
    # while at least the task's grasp rule's number of finger groups touch the functional part;
    # "grasped", only while the whole grasp rule holds. Laptop policies flicked the lid open
    # in about 20 steps and let go: an open lid paid its progress without a hand on it.
    progress_gate: str = "none"
    # The share of Progress(task) that r_co pays while progress_gate's rule does not hold, in
    # [0, 1] (ours; 0: a hard gate). Gated hard on "grasped", a laptop policy learned to hold
    # the lid with the palm and not open it; ungated, to open it with the palm off.
    progress_gate_floor: float = 0.0
    # Y_object of r_palm: "task" (the task's TaskRules.palm_follows: the functional part, but the
    # bucket's base), "part" or "base" (see the module docstring).
    palm_frame: str = "task"
    palm_motion_weight: float = 1.0  # weight of |G_{t+1} - G_t| in r_robot (the paper's 1)
    arm_qvel_weight: float = 1.0  # weight of q_vel in r_robot (the paper's 1)
    collision_weight: float = 1.0  # weight of each colliding arm link in r_en (the paper's 1)
    # X_object of r_finger: "goal_point" (the part's red ball) or "part_surface" (each
    # fingertip's closest point on the functional part, pybullet's closest points; where the
    # task's success needs the palm on the part, laptop and faucet, the palm link's too).
    finger_target: str = "goal_point"

    def __post_init__(self) -> None:
        # Every coefficient is a weight or bonus >= 0, but the lambdas (ceilings on -distance, <= 0)
        # and gamma (a cap in rad, > 0).
        bounds = {"finger_lambda": {"high": 0.0}, "palm_lambda": {"high": 0.0},
                  "palm_gamma": {"low": 0.0, "low_open": True},
                  "progress_gate_floor": {"low": 0.0, "high": 1.0}}
        choices = {"finger_target": FINGER_TARGETS, "grasp_bonus_scale": GRASP_BONUS_SCALES,
                   "progress_gate": PROGRESS_GATES, "palm_frame": PALM_FRAMES,
                   "completion": COMPLETIONS}
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in choices:
                check_choice(f.name, value, choices[f.name])
            else:
                check_range(f"reward.{f.name}", value, **bounds.get(f.name, {"low": 0.0}))


@dataclass(frozen=True)
class GraspRule:
    """DexArt's "grasped": the palm near the functional part and enough of the hand on it."""

    palm_distance_m: float  # palm_center within this of the goal point
    min_finger_groups: int  # finger groups (ff, mf, rf, th) touching the functional part
    needs_palm: bool  # the palm link must touch the functional part too


@dataclass(frozen=True)
class TaskRules:
    """One task's success rule (dexart-benchmark.md), checked at every step."""

    task: str
    grasp: GraspRule
    success_needs_grasp: bool
    success_progress: float | None = None  # progress above this (laptop, toilet, bucket)
    success_angle_rad: float | None = None  # functional joint turned more than this (faucet)
    success_lift_m: float | None = None  # object base's lowest point lifted more than this (bucket)
    # Whose turn r_palm holds the palm's turn to: "part" (a lid or lever turns with the hand) or
    # "base" (the bucket: the bail turns in the hook, the palm keeps the bucket's orientation).
    palm_follows: str = "part"


TASK_RULES: dict[str, TaskRules] = {
    "laptop": TaskRules("laptop", GraspRule(0.2, 2, True), True, success_progress=0.95),
    "faucet": TaskRules("faucet", GraspRule(0.2, 2, True), True, success_angle_rad=1.5),
    "bucket": TaskRules("bucket", GraspRule(0.2, 3, False), False, success_progress=0.7,
                        success_lift_m=0.25, palm_follows="base"),
    "toilet": TaskRules("toilet", GraspRule(0.1, 2, False), True, success_progress=0.95),
}


# The "fixed" init mode's arm joints (DexArt's fixed start, the hand open): World.HOME_QPOS's
# (None) except where home puts the hand into the object, found over 50 train placements:
# into the taller faucets (35 of 50) and the toilet's tank (12 of 50). There the palm, still
# facing down, is raised to (0.45, 0, 0.40) and (0.30, 0, 0.30) in the robot base frame.
FIXED_ARM_QPOS: dict[str, tuple[float, ...] | None] = {
    "laptop": None,
    "faucet": (-0.006, -0.107, -1.274, 0.0, 1.381, -0.006),
    "bucket": None,
    "toilet": (-0.008, -0.619, -0.549, 0.0, 1.169, -0.008),
}


@dataclass(frozen=True)
class ControlConfig:
    """How the 22-D action drives the robot (DexArt's action scaling)."""

    max_linear_mps: float = 1.0  # palm linear speed at |action| = 1
    max_angular_radps: float = 1.0  # palm angular speed at |action| = 1
    damping: float = 0.05  # damped least squares: J^T (J J^T + damping^2 I)^-1
    max_arm_qvel_radps: float = 3.141592653589793  # arm joint velocities clipped to this


@dataclass(frozen=True)
class EnvConfig:
    """Options of a task environment; ``gymnasium.make(id, **fields)`` sets them.

    Attributes:
        split: the object split, train or test.
        instances: instance indices to draw from at each reset; None: all of the split.
        workspace: "normal" placement noise, or "big" (16x the area, the paper's hard setting).
        init_mode: "fixed" (DexArt's fixed arm pose, `FIXED_ARM_QPOS`, open hand, wherever the
            object is), "grasp" (a planned grasp),
            "mgp" (its palm position only) or "mgpr" (its palm position and rotation).
        inits_path: the ``dex.inits`` artifact the grasp-based modes start from.
        horizon: steps per episode; the episode is truncated after it.
        imagined_points: append the 96 imagined hand points to the observed cloud.
        cloud_points: points in the observed cloud (DexArt: 512).
        objects_dir: a folder of PartNet-Mobility objects to use instead of generated ones.
        info_labels: put the observed points' ground-truth labels in ``info["point_labels"]``.
        reward: the reward's coefficients.
        control: the action's scaling.
        solver_iterations: pybullet's constraint solver iterations per physics step; 50 is what
            reference/pybullet-physics.md measured to work. 20 gave the scripted controllers the
            same overall success on the test objects (82 of 96 placements, 81 at 50; the faucet
            16 of 24, 18 at 50) at about 0.7x the physics cost, 1.2-1.5x the env steps/s.
        max_object_speed_mps: faster than this, the simulation has blown up (truncate).
        max_joint_speed_radps: a robot or object joint faster than this has blown up.
        hand_action: "absolute" (DexArt: the 16 hand values are joint targets, -1..1 onto each
            joint's range, so an action of 0 is mid-range) or "relative" (targets are the
            episode's start targets plus ``hand_action_scale`` x the value x the joint's
            half-range, so an action of 0 holds the start hand: the planned grasp B, closed).
        hand_action_scale: the relative action's reach, as a fraction of each joint's half-range.
        grasp_start: how the "grasp" mode starts: "teleport" (the robot set to the planned joints,
            the hand open around the part at B, touching nothing) or "execute" (from the plan's
            pre-grasp, approach and close the hand on the part as `stages.grasping.execute`
            does, in the env's physics, before the episode's first step; about 75 control steps
            that are not counted as env steps).
        grasp_press_s: with "execute", after the hand closes, the arm drives the palm out of its
            face this long (the fingers held), so the episode starts with the palm pressed on
            the part; 0: no press. Not counted as env steps.
        grasp_press_mps: the press's palm speed.
        twist_origin: where the action's angular velocity turns the palm about: "palm" (DexArt:
            palm_center, the twist as it is) or "part_axis" (ours: the functional joint's axis
            line, the linear part gaining omega x (palm - axis point)), so that a constant
            action about the hinge turns the hand rigidly with a lid or lever.
    """

    split: str = "train"
    instances: tuple[int, ...] | None = None
    workspace: str = "normal"
    init_mode: str = "fixed"
    inits_path: Path | None = None
    horizon: int = 250
    imagined_points: bool = True
    cloud_points: int = 512
    objects_dir: Path | None = None
    info_labels: bool = False
    reward: RewardConfig = field(default_factory=RewardConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    solver_iterations: int = 50
    # Far above what contact gives (measured: fingers up to ~95 rad/s under random actions,
    # objects under 1 m/s); an exploding contact or a NaN gives far more.
    max_object_speed_mps: float = 20.0
    max_joint_speed_radps: float = 1000.0
    hand_action: str = "absolute"
    hand_action_scale: float = 0.5
    grasp_start: str = "teleport"
    grasp_press_s: float = 0.0
    grasp_press_mps: float = 0.4
    twist_origin: str = "palm"

    def __post_init__(self) -> None:
        check_split(self.split)
        check_choice("hand_action", self.hand_action, HAND_ACTIONS)
        check_choice("grasp_start", self.grasp_start, GRASP_STARTS)
        check_choice("twist_origin", self.twist_origin, TWIST_ORIGINS)
        check_range("hand_action_scale", self.hand_action_scale, low=0.0, high=2.0, low_open=True)
        check_range("grasp_press_s", self.grasp_press_s, low=0.0, high=10.0)
        check_range("grasp_press_mps", self.grasp_press_mps, low=0.0, high=1.0)
        check_range("max_object_speed_mps", self.max_object_speed_mps, low=0.0, low_open=True)
        check_range("max_joint_speed_radps", self.max_joint_speed_radps, low=0.0, low_open=True)
        check_choice("workspace", self.workspace, WORKSPACES)
        check_choice("init_mode", self.init_mode, INIT_MODES)
        if self.init_mode != "fixed" and self.inits_path is None:
            raise ConfigError(f"init_mode {self.init_mode!r} starts from planned grasps; pass "
                              "inits_path=PATH of a dex.inits artifact (dex plan-inits)")
        if self.horizon < 1:
            raise ConfigError(f"horizon must be >= 1, got {self.horizon}")
        if self.solver_iterations < 1:
            raise ConfigError(f"solver_iterations must be >= 1, got {self.solver_iterations}")
        if self.cloud_points < 1:
            raise ConfigError(f"cloud_points must be >= 1, got {self.cloud_points}")
        if self.instances is not None:
            object.__setattr__(self, "instances", tuple(int(i) for i in self.instances))
            if not self.instances:
                raise ConfigError("instances is empty; pass None for every instance of the split")
        if self.inits_path is not None:
            object.__setattr__(self, "inits_path", Path(self.inits_path))
        if self.objects_dir is not None:
            object.__setattr__(self, "objects_dir", Path(self.objects_dir))

    @property
    def big(self) -> bool:
        return self.workspace == "big"

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> EnvConfig:
        """An EnvConfig from ``gymnasium.make`` keyword arguments, naming any unknown one."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise ConfigError(f"unknown env option(s) {', '.join(unknown)}; expected some of "
                              f"{', '.join(sorted(known))}")
        return cls(**kwargs)


def check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise UnknownNameError(f"unknown {name} {value!r}; expected one of {', '.join(choices)}")

