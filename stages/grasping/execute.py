"""Execute a planned grasp in simulation: pre-grasp -> approach -> close the hand.

The check of phase one (the grasp prior) in the world the policy trains in. The robot starts at
the plan's pre-grasp (palm backed off along the approach, hand opened) and its joint targets
move on a straight line in joint space to the grasp (arm from IK, hand at its B) over
``approach_s``. A hand that runs into the object's body on the way gives way: the palm target
is offset along the mean contact normal, ``comply_m`` per control step and at most
``max_comply_m`` (a fingertip sliding over the base under a lid instead of jamming against it).

Then the hand closes along the grasp's own opposition: the hand type (``HAND_TYPES``) says which
fingertips form the +y jaw and which the -y jaw (or the palm face, for HOOK); every step, each
jaw finger's joint targets move (damped least squares on the fingertip's Jacobian) so that its
tip goes ``close_speed_mps`` toward the other jaw's tips, for ``close_s``. Flexing alone would
sweep a pinch's thumb past a lever or a lid. A finger that touches the functional part is
driven ``squeeze_m`` past where it touched and held there, so the force-capped Allegro motors
press instead of pushing the part away; the hand types' idle fingers stay at B. After
``hold_s``, optionally (``press_s`` > 0), the arm drives the palm out of its face at
``press_speed_mps`` for ``press_s``, the fingers held, so that a grasp that closed with the palm
off the part (a pinch on a laptop lid) ends with the palm pressed on it; the arm's targets are
the env's (``q + qvel * dt`` from the palm Jacobian), so the palm stops where it meets the part.
Then the contacts of the last physics step decide: which finger groups (index ff, middle
mf, ring rf, thumb th; the env's grouping, ``FINGER_GROUP_LINKS``) and whether the palm touch
the functional part. The prior's acceptance check counts two finger groups (DexArt's
"grasped" also needs the palm near the part, and three groups for the bucket).

Physics is the env's: the world's time step, solver iterations and motors, one set of joint
targets per 50 Hz control step of ``substeps`` physics steps. The scene must be fresh (see
:func:`place_for_execution`, which rebuilds it as the env's reset does); a run is then
deterministic.

Example::

    row, plan = plan_one(spec, k)
    world = World(spec.task, get_instance(spec.task, spec.split, row["instance"]))
    place_for_execution(world, row["object_xyz"], row["object_yaw"])
    result = execute_grasp(world, plan.pregrasp_qpos, plan.grasp_qpos, plan.hand_type)
    result.finger_groups, result.grasped    # ("ff", "mf", "th"), True
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stages.core.errors import ConfigError, check_range
from stages.grasping.collision import ARM_CHECKED_LINKS
from stages.sim.bullet import p
from stages.sim.objects import ObjectInstance
from stages.sim.robots.kinematics import FINGERS
from stages.sim.tasks.config import ControlConfig
from stages.sim.tasks.control import ARM_DOF, HAND_DOF, arm_qvel, damped_least_squares
from stages.sim.world import World

N_JOINTS = ARM_DOF + HAND_DOF
FINGER_JOINTS = {finger: slice(ARM_DOF + 4 * i, ARM_DOF + 4 * i + 4) for i, finger in enumerate(FINGERS)}
# Joint targets stay this far inside the limits (the hand table keeps B as far in).
LIMIT_MARGIN_RAD = 0.02
MIN_GROUPS = 2  # the acceptance check's finger groups on the functional part


@dataclass(frozen=True)
class ExecuteSettings:
    """How a planned grasp is executed.

    Attributes:
        approach_s: pre-grasp to grasp, joint targets on a straight line in joint space.
        settle_s: targets held at the grasp before the hand closes.
        comply_m: per control step of the approach in contact with the object's body, the palm
            target moves this far along the contacts' mean normal.
        max_comply_m: and at most this far in all.
        close_s: how long the fingertips move toward the opposite jaw.
        close_speed_mps: how fast their targets move.
        squeeze_m: a finger that touches the functional part is driven this far past where it
            touched (toward the other jaw), so it presses without pushing the part away.
        hold_s: the closed hand is held this long before the contacts are read.
        press_s: then the palm is driven out of its face (its +x) this long, fingers held; 0: not.
        press_speed_mps: how fast.
        damping: of the damped least squares that turn palm and fingertip motions into joints.
        knocked_m: the object's base moved farther than this: knocked (over).
        knocked_rad: or turned more than this.
    """

    approach_s: float = 0.5
    settle_s: float = 0.1
    comply_m: float = 0.002
    max_comply_m: float = 0.02
    close_s: float = 0.6
    close_speed_mps: float = 0.08
    squeeze_m: float = 0.01
    hold_s: float = 0.3
    press_s: float = 0.0
    press_speed_mps: float = 0.4
    damping: float = 0.05
    knocked_m: float = 0.02
    knocked_rad: float = 0.1

    def __post_init__(self) -> None:
        for name in ("approach_s", "settle_s", "comply_m", "max_comply_m", "close_s",
                     "close_speed_mps", "squeeze_m", "hold_s", "press_s", "press_speed_mps",
                     "damping"):
            check_range(f"ExecuteSettings.{name}", getattr(self, name), low=0.0)


@dataclass(frozen=True)
class GraspExecution:
    """What executing one planned grasp gave.

    Attributes:
        finger_groups: finger groups on the functional part at the end (``FINGERS`` order).
        palm: the palm link touches the functional part at the end.
        arm_links: arm links (link1 to link6) touching the object at the end.
        touched_groups: finger groups that touched the functional part at any time while closing.
        approach_contacts: robot parts ("ff", "mf", "rf", "th", "palm", "arm") that touched any
            link of the object during the approach (before the hand closes).
        approach_body_contact: something touched the object's body (not the functional part)
            during the approach.
        pregrasp_clearance_m: the robot's closest distance to the object at the pre-grasp
            (negative: it starts inside it).
        grasp_clearance_m: the same with the robot placed at the planned grasp.
        arm_clearance_m: :func:`arm_clearance` at the pre-grasp or the grasp, whichever is less.
        palm_error_m: palm_center's distance from its planned place at the end of the approach.
        palm_to_goal_m: palm_center's distance from the goal point (the part's red ball) at the end.
        part_moved: how far the functional joint moved (rad, or m for a prismatic joint).
        object_moved_m: how far the object's base moved.
        object_turned_rad: how far it turned.
        knocked: the object moved or turned past ``ExecuteSettings``' thresholds.
        steps: control steps taken (50 Hz).
        targets: (22,) the joint targets the motors hold at the end (arm at the grasp, each
            finger where the close left it): what a controller that keeps the grasp sends.
    """

    finger_groups: tuple[str, ...]
    palm: bool
    arm_links: int
    touched_groups: tuple[str, ...]
    approach_contacts: tuple[str, ...]
    approach_body_contact: bool
    pregrasp_clearance_m: float
    grasp_clearance_m: float
    arm_clearance_m: float
    palm_error_m: float
    palm_to_goal_m: float
    part_moved: float
    object_moved_m: float
    object_turned_rad: float
    knocked: bool
    steps: int
    targets: tuple[float, ...]

    @property
    def grasped(self) -> bool:
        """At least two finger groups on the functional part (the acceptance check)."""
        return len(self.finger_groups) >= MIN_GROUPS


def place_for_execution(world: World, object_xyz: ArrayLike, object_yaw: float,
                        instance: ObjectInstance | None = None) -> None:
    """Rebuild the simulation and place the object as the env's reset does.

    A fresh simulation (``World.reload``) makes the execution repeat exactly; the object goes
    to ``object_xyz`` / ``object_yaw`` (robot base frame: a plan row's ``object_xyz`` and
    ``object_yaw``) with its functional part at the start state.

    Args:
        instance: the object to load instead of the world's current one (same task).
    """
    world.reload(instance)
    world.place_object(object_xyz, float(object_yaw))
    world.set_functional_q(world.instance.start_q)


class _ContactReader:
    """Classifies the robot's contact points with the object by robot part and object part."""

    def __init__(self, world: World) -> None:
        if world.robot is None:
            raise ConfigError("executing a grasp needs a world with the robot (with_robot=True)")
        self.world = world
        self.part_of = world.robot_part

    def body_normal(self) -> NDArray[np.float64] | None:
        """Unit mean normal (object to robot) of the hand's contacts with the object's body."""
        w = self.world
        total = np.zeros(3)
        for contact in p.getContactPoints(w.robot.body_id, w.object_id, physicsClientId=w.client):
            if contact[4] not in w.functional_links and self.part_of(contact[3]) not in (None, "arm"):
                total += np.asarray(contact[7]) * max(contact[9], 1e-3)
        size = np.linalg.norm(total)
        return None if size < 1e-9 else total / size

    def read(self) -> tuple[set[str], set[str], bool]:
        """(finger groups on the functional part, robot parts on any object link, body touched)."""
        w = self.world
        on_part: set[str] = set()
        anywhere: set[str] = set()
        body = False
        for contact in p.getContactPoints(w.robot.body_id, w.object_id, physicsClientId=w.client):
            part = self.part_of(contact[3])
            if part is None:
                continue
            anywhere.add(part)
            if contact[4] in w.functional_links:
                if part in FINGERS:
                    on_part.add(part)
            else:
                body = True
        return on_part, anywhere, body


def robot_clearance(world: World, within_m: float = 0.05) -> float:
    """The robot's closest distance to the object now, up to ``within_m`` (negative: inside)."""
    hits = p.getClosestPoints(world.robot.body_id, world.object_id, within_m,
                              physicsClientId=world.client)
    return min((h[8] for h in hits), default=within_m)


def arm_clearance(world: World, within_m: float = 0.05) -> float:
    """The closest distance of the arm's moving links (link2 to link6; link_base and link1 sit on
    the table or pedestal) to the object, the table and the pedestal now, up to ``within_m``."""
    robot = world.robot
    links = [robot.link_index(name) for name in ARM_CHECKED_LINKS]
    hits = [h for link in links for body in (world.object_id, *world.static_ids)
            for h in p.getClosestPoints(robot.body_id, body, within_m, linkIndexA=link,
                                        physicsClientId=world.client)]
    return min((h[8] for h in hits), default=within_m)


def _ordered(groups: set[str]) -> tuple[str, ...]:
    return tuple(f for f in FINGERS if f in groups)


def _check_qpos(name: str, q: ArrayLike) -> NDArray[np.float64]:
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
        raise ConfigError(f"{name} must be 22 finite joint values (a valid plan's), got "
                          f"shape {q.shape}" + ("" if q.shape != (N_JOINTS,) else " with NaN"))
    return q


def _jaws(hand_type: int | None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The hand type's two jaws: fingers on +y, and fingers on -y (empty: the palm face)."""
    if hand_type is None or hand_type < 0:
        return ("ff", "mf", "rf"), ("th",)
    from stages.grasping.hand_map import HAND_TYPES, HandType

    spec = HAND_TYPES[HandType(int(hand_type))]
    return spec.plus_jaw, spec.minus_jaw


_DEFAULT_CONTROL = ControlConfig()  # the task envs' default action scaling (frozen)


def execute_grasp(world: World, pregrasp_qpos: ArrayLike, grasp_qpos: ArrayLike,
                  hand_type: int | None = None,
                  settings: ExecuteSettings = ExecuteSettings(),
                  control_cfg: ControlConfig = _DEFAULT_CONTROL) -> GraspExecution:
    """Move to the pre-grasp, approach the grasp, close the hand; read the contacts.

    The world must hold the placed object with nothing stepped since it was placed
    (:func:`place_for_execution`). The robot is teleported to ``pregrasp_qpos`` (at rest, the
    motors holding it), then driven as described in the module docstring.

    Args:
        pregrasp_qpos: (22,) the plan's pre-grasp joints.
        grasp_qpos: (22,) the plan's grasp joints (arm IK + hand B).
        hand_type: the plan's ``HandType``: which fingers oppose which as the hand closes.
            None: index, middle and ring against the thumb.
        settings: timing and thresholds.
        control_cfg: the arm's velocity limits for the press (a task env passes its own
            ``EnvConfig.control``).
    """
    pre = _check_qpos("pregrasp_qpos", pregrasp_qpos)
    grasp = _check_qpos("grasp_qpos", grasp_qpos)
    reader = _ContactReader(world)
    robot = world.robot
    phys = world.physics
    dt = phys.time_step_s * phys.substeps
    s = settings

    def steps_of(seconds: float) -> int:
        return int(round(seconds / dt))

    # Where the grasp puts the robot, and how clear of the object it is there and at the start.
    robot.reset_joints(grasp)
    grasp_clearance = robot_clearance(world)
    arm_clear = arm_clearance(world)
    planned_palm = world.hand_frames().palm_pos
    robot.reset_joints(pre)
    pregrasp_clearance = robot_clearance(world)
    arm_clear = min(arm_clear, arm_clearance(world))
    world.refresh_contacts()
    part0 = world.functional_q()
    pos0, quat0 = world.object_pose()

    steps = 0
    approach_parts: set[str] = set()
    approach_body = False
    offset = np.zeros(3)  # the palm's compliant offset off the object's body

    def control(targets: NDArray[np.float64]) -> tuple[set[str], set[str], bool]:
        nonlocal steps
        robot.set_targets(targets)
        world.step(phys.substeps)
        steps += 1
        return reader.read()

    def arm_with_offset(arm: NDArray[np.float64]) -> NDArray[np.float64]:
        if not offset.any():
            return arm
        q = robot.joint_positions()
        jac = world.link_jacobian(q, robot.palm_center_link)[0][:, :ARM_DOF]
        return arm + damped_least_squares(jac, offset, s.damping)

    # Approach: a straight line in joint space, hand and arm together, then a short settle. A
    # hand that runs into the object's body gives way along the contact normals.
    n_approach = max(1, steps_of(s.approach_s))
    n_settle = steps_of(s.settle_s)
    for k in range(1, n_approach + n_settle + 1):
        line = pre + (grasp - pre) * min(1.0, k / n_approach)
        targets = line.copy()
        targets[:ARM_DOF] = arm_with_offset(line[:ARM_DOF])
        _, parts, body = control(targets)
        approach_parts |= parts
        approach_body |= body
        normal = reader.body_normal()
        if normal is not None and s.comply_m > 0:
            offset = offset + s.comply_m * normal
            size = np.linalg.norm(offset)
            if size > s.max_comply_m:
                offset *= s.max_comply_m / size
    arm_hold = arm_with_offset(grasp[:ARM_DOF])
    palm_error = float(np.linalg.norm(world.hand_frames().palm_pos - planned_palm))

    # Close: each jaw's fingertips move toward the other jaw's (the palm face's, for a hook);
    # a finger on the part is driven a little past where it touched, then held.
    plus, minus = _jaws(hand_type)
    moving = [f for f in FINGERS if f in plus or f in minus]
    lower = robot.lower + LIMIT_MARGIN_RAD
    upper = robot.upper - LIMIT_MARGIN_RAD
    targets = grasp.copy()
    targets[:ARM_DOF] = arm_hold
    stopped: set[str] = set()
    touched: set[str] = set()
    n_close = max(1, steps_of(s.close_s))
    tip_link = dict(zip(FINGERS, robot.tip_links.tolist(), strict=True))
    step_m = s.close_speed_mps * dt
    for k in range(1, n_close + steps_of(s.hold_s) + 1):
        q = robot.joint_positions()
        frames = world.hand_frames()
        tip = dict(zip(FINGERS, frames.tips, strict=True))
        opposite = {
            "plus": np.mean([tip[f] for f in minus], axis=0) if minus else frames.palm_pos,
            "minus": np.mean([tip[f] for f in plus], axis=0),
        }
        for finger in moving:
            if finger in stopped or k > n_close:
                continue
            goal = opposite["plus" if finger in plus else "minus"]
            direction = goal - tip[finger]
            gap = np.linalg.norm(direction)
            if gap < 1e-6:
                continue
            joints = FINGER_JOINTS[finger]
            jac = world.link_jacobian(q, tip_link[finger])[0][:, joints]
            targets[joints] = np.clip(targets[joints] + damped_least_squares(jac, direction / gap * step_m, s.damping),
                                      lower[joints], upper[joints])
        on_part, _, _ = control(targets)
        touched |= on_part
        for finger in (on_part & set(moving)) - stopped:
            q = robot.joint_positions()
            joints = FINGER_JOINTS[finger]
            goal = opposite["plus" if finger in plus else "minus"]
            direction = goal - tip[finger]
            direction /= max(np.linalg.norm(direction), 1e-9)
            jac = world.link_jacobian(q, tip_link[finger])[0][:, joints]
            targets[joints] = np.clip(q[joints] + damped_least_squares(jac, direction * s.squeeze_m, s.damping),
                                      lower[joints], upper[joints])
            stopped.add(finger)

    # Press: the palm out of its face, as the env's arm action moves it; the fingers held.
    for _ in range(steps_of(s.press_s)):
        q = robot.joint_positions()
        normal = world.hand_frames().palm_rot[:, 0]
        twist = np.concatenate([s.press_speed_mps * normal, np.zeros(3)])
        targets[:ARM_DOF] = q[:ARM_DOF] + arm_qvel(twist, world.palm_jacobian(q), control_cfg) * dt
        control(targets)

    contacts = world.hand_contacts()
    palm_to_goal = float(np.linalg.norm(world.hand_frames().palm_pos - world.goal_point()))
    pos, quat = world.object_pose()
    moved = float(np.linalg.norm(pos - pos0))
    turned = float(2.0 * np.arccos(min(1.0, abs(float(np.dot(quat, quat0))))))
    return GraspExecution(
        finger_groups=_ordered(set(contacts.finger_groups)),
        palm=bool(contacts.palm),
        arm_links=int(contacts.arm_links),
        touched_groups=_ordered(touched),
        approach_contacts=tuple(x for x in (*FINGERS, "palm", "arm") if x in approach_parts),
        approach_body_contact=approach_body,
        pregrasp_clearance_m=float(pregrasp_clearance),
        grasp_clearance_m=float(grasp_clearance),
        arm_clearance_m=float(arm_clear),
        palm_error_m=palm_error,
        palm_to_goal_m=palm_to_goal,
        part_moved=abs(world.functional_q() - part0),
        object_moved_m=moved,
        object_turned_rad=turned,
        knocked=moved > s.knocked_m or turned > s.knocked_rad,
        steps=steps,
        targets=tuple(float(t) for t in targets),
    )
