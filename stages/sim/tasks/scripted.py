"""Scripted grasps and controllers: each task solved from a grasp computed from the geometry.

They show that the environments are solvable as built (the benchmark's success rule,
unchanged), give a baseline, and build small ``dex.inits`` artifacts for tests and for runs
before the grasp planner exists (`write_scripted_inits`).

Grasps (reference/pybullet-physics.md tells what worked, and what failed first):

* faucet: a power wrap from above, the bar (lever, cross arm, knob fin) across the palm (along
  its y axis), the palm face pressing on the part's top, the fingers pointing away from the
  robot; then the palm turns rigidly about the faucet's axis;
* bucket: a hook from above on the lying bail's middle, the fingers pointing away from the
  bucket and caging the bar without squeezing it; the palm swings round the pivot, keeping its
  orientation (the bar turns in the hook), then lifts. A firm wrap tips the bucket over, and a
  palm turned with the bail ends behind the bar, out of the arm's reach;
* laptop and toilet: a "front pinch", the palm facing the hinge in front of the lid's free
  edge, the fingers bent 90 degrees at the knuckle and slid in under the edge (lifting the lid
  where the wedge under it is too thin), the thumb closing on top; then the palm turns rigidly
  about the hinge.

Every start is collision-free: the palm backs off against its approach direction until no
robot link is within ``START_CLEARANCE_M`` of the object or the table, trying every IK branch.

Controller phases: approach (until the palm presses on the part or stalls against it), close
(hand targets ramped over ``CLOSE_STEPS``, 0.4 s), move. The turn is a closed loop on the
part's own joint: the palm is driven to the grasp pose turned by the part's angle plus a lead,
and never back, so it waits for a part that slips and never follows one pushed backwards.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from stages.core.errors import ConfigError
from stages.sim.bullet import p
from stages.sim.layout import check_task
from stages.sim.objects import check_split, get_instance
from stages.sim.scene import placement_rng
from stages.sim.tasks.config import ControlConfig
from stages.sim.tasks.control import (
    ACTION_DIM,
    ARM_DOF,
    action_from_twist,
    arm_qvel,
    hand_action,
)
from stages.sim.tasks.inits import write_inits_rows
from stages.sim.world import HOME_QPOS, World

logger = logging.getLogger(__name__)

# Palm frame (the URDF's `palm`): x out of the palm face, z along the fingers, y across them
# (index finger at +y). palm_center sits at PALM_CENTER_IN_PALM of it.
PALM_CENTER_IN_PALM = np.array([0.025, 0.0, -0.0475])
PALM_FACE_X_M = 0.0111  # the palm box's front face, palm frame
KNUCKLE_Z_M = 0.0164  # the fingers' flexion axis (j1), palm frame
PHALANX_HALF_M = 0.0098  # half thickness of a phalanx in its flexion direction

WRAP_OFFSET_M = -0.015  # a wrapped bar lies under the palm box, just short of the knuckles
PALM_PRESS_M = 0.004  # grasps drive the palm face this far into the part, so that it touches
HOOK_CLEARANCE_M = 0.003  # the bail's hook keeps the palm this far above the bar
LID_GAP_M = 0.004  # the lids' fingers slide in this far below the free edge
START_CLEARANCE_M = 0.004  # a start is collision-free with every robot link this far off
BACKOFF_STEP_M = 0.004
MAX_BACKOFF_M = 0.16  # the lids' fingers reach 13 cm under the lid
CLOSE_STEPS = 20  # 0.4 s at 50 Hz: finger targets ramp from preshape to closed
HOLD_STEPS = 5
APPROACH_TOLERANCE_M = 0.004
MAX_APPROACH_STEPS = 80
STALL_STEPS, STALL_M = 5, 0.002  # the approach ends when the palm moved less than this
IK_ITERATIONS = 150
IK_TOLERANCE_M = 2e-3
IK_TOLERANCE_RAD = 1e-2

# Arm starts of the IK: home, its wrist flipped (joint4 + pi, -joint5, joint6 + pi: the same
# flange pose) and both with the elbow lower, which reaches low and near grasps.
IK_SEEDS = [
    np.array(HOME_QPOS[:ARM_DOF]),
    np.array([0.0, 0.2, -1.0, np.pi, -0.8, np.pi]),
    np.array([0.0, 0.8, -1.6, 0.0, 0.8, 0.0]),
    np.array([0.0, 0.8, -1.6, np.pi, -0.8, np.pi]),
]

def _hand(fingers: list[float], thumb: list[float]) -> NDArray[np.float64]:
    """(16,) hand joints: the same j0..j3 for ff, mf and rf, then the thumb's."""
    return np.array(fingers * 3 + thumb, dtype=float)


OPEN_HAND = HOME_QPOS[ARM_DOF:].copy()


@dataclass(frozen=True)
class HandShape:
    """Hand joint targets of a grasp: where the fingers start and what they close to."""

    preshape: NDArray[np.float64]  # (16,)
    closed: NDArray[np.float64]  # (16,) beyond contact, so the fingers squeeze


# The thumb starts lateral, in the palm's plane (any other setting sticks out >= 3.4 cm in
# front of the palm face and hits the part's body), and swings under the bar as it closes.
POWER_WRAP = HandShape(
    preshape=_hand([0.0, 0.0, 0.0, 0.0], [0.263, 0.0, 0.0, 0.0]),
    closed=_hand([0.0, 1.5, 1.4, 1.2], [1.3, 0.0, 1.4, 1.2]),
)
# The bail: the fingers cage the bar without the thumb and without squeezing, so that it
# turns in the hook as the bucket swings under the hand.
HOOK = HandShape(preshape=POWER_WRAP.preshape,
                 closed=_hand([0.0, 1.45, 1.3, 1.1], [0.263, 0.0, 0.0, 0.0]))
# The lids: fingers bent 90 degrees at the knuckle, straight beyond it (bending further would
# curl them up into the lid), slid in under the free edge; the thumb closes on top.
FRONT_PINCH = HandShape(
    preshape=_hand([0.0, 1.57, 0.0, 0.0], [1.2, 0.0, 0.0, 0.0]),
    closed=_hand([0.0, 1.61, 0.3, 0.3], [1.3, 0.5, 1.0, 1.0]),
)


@dataclass(frozen=True)
class ScriptedGrasp:
    """A grasp of the functional part and how the controller moves it.

    Attributes:
        palm_pose: (4, 4) palm_center pose at the grasp, robot base frame.
        hand: preshape and closed hand targets.
        approach: (3,) unit direction the palm moves in to reach the grasp (it starts backed
            off against it until collision-free).
        motion: "rotate" (the palm turns rigidly about the joint axis to the done angle) or
            "carry" (the bail: the palm swings round the pivot keeping its orientation, then
            lifts).
        approach_speed_mps: the palm's speed limit on its way in (the lids' fingers slide in
            under the edge gently).
        turn_from_start: "rotate" turns the palm by the part's angle from its start state (the
            lids, which the fingers lift as they slide in, before the hand holds them) rather
            than from the angle at which the hand closed (a handle the closing hand turned).
    """

    palm_pose: NDArray[np.float64]
    hand: HandShape
    approach: NDArray[np.float64]
    motion: str
    turn_from_start: bool = False
    approach_speed_mps: float = 0.5


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return v / np.linalg.norm(v)


def _pose(rot: NDArray[np.float64], palm_origin: NDArray[np.float64]) -> NDArray[np.float64]:
    """palm_center pose of a palm frame with rotation ``rot`` and origin ``palm_origin``."""
    pose = np.eye(4)
    pose[:3, :3] = rot
    pose[:3, 3] = palm_origin + rot @ PALM_CENTER_IN_PALM
    return pose


def _object_hits(world: World, starts: list[list[float]], ends: list[list[float]],
                 ) -> list[float]:
    """Heights where straight-down rays first meet the object, looking through the robot."""
    heights = []
    for _ in range(4):  # a ray stopped by the hand is cast again from just below the hit
        again = []
        for start, end, hit in zip(starts, ends, p.rayTestBatch(
                starts, ends, physicsClientId=world.client), strict=True):
            if hit[0] == world.object_id:
                heights.append(hit[3][2])
            elif hit[0] >= 0 and hit[0] == world.robot.body_id:
                again.append(([start[0], start[1], hit[3][2] - 1e-4], end))
        if not again:
            break
        starts, ends = [a[0] for a in again], [a[1] for a in again]
    return heights


def _top_under_palm(world: World, rot: NDArray[np.float64], origin: NDArray[np.float64]) -> float:
    """Highest point of the object under the palm box's footprint (rays straight down)."""
    ys, zs = np.meshgrid(np.linspace(-0.05, 0.05, 6), np.linspace(-0.09, 0.0, 6))
    local = np.stack([np.zeros(ys.size), ys.ravel(), zs.ravel()], axis=1)
    xy = (origin + local @ rot.T)[:, :2] + world.base_pos[:2]
    top = p.getAABB(world.object_id, -1, physicsClientId=world.client)[1][2]
    for link in range(p.getNumJoints(world.object_id, physicsClientId=world.client)):
        top = max(top, p.getAABB(world.object_id, link, physicsClientId=world.client)[1][2])
    hits = _object_hits(world, [[x, y, top + 0.01] for x, y in xy], [[x, y, -1.0] for x, y in xy])
    if not hits:
        raise ConfigError(f"{world.instance.name}: no part of the object under the palm; the "
                          "grasp point is off the object")
    return max(hits) - world.base_pos[2]


def power_wrap_from_above(world: World, bar_direction: NDArray[np.float64],
                          bar_point: NDArray[np.float64], fingers_toward: NDArray[np.float64],
                          finger_offset_m: float, press_m: float = PALM_PRESS_M) -> ScriptedGrasp:
    """Palm down on a horizontal bar, pressing on the highest point under it.

    The bar lies across the palm (along its y axis) ``finger_offset_m`` along the fingers from
    the knuckle line (negative: under the palm box); the fingers point to the side of the bar
    that ``fingers_toward`` (horizontal) names; the palm face goes ``press_m`` into the part.
    """
    x = np.array([0.0, 0.0, -1.0])
    y = _unit(bar_direction - bar_direction @ x * x)
    z = np.cross(x, y)
    if z @ fingers_toward < 0:
        y, z = -y, -z
    rot = np.column_stack([x, y, z])
    origin = np.array([bar_point[0], bar_point[1], 0.0]) - finger_offset_m * z
    origin[2] = _top_under_palm(world, rot, origin) + PALM_FACE_X_M - press_m
    return ScriptedGrasp(_pose(rot, origin), POWER_WRAP, x, "rotate")


def _horizontal(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return _unit(np.array([v[0], v[1], 0.0]))


def faucet_grasp(world: World) -> ScriptedGrasp:
    """Power wrap from above across the handle (lever, cross arm or knob fin), the fingers
    pointing away from the robot so that the wrist stays on its side."""
    part = world.functional_state()
    return power_wrap_from_above(world, part.link_rot[:, 1], part.goal_point,
                                 _horizontal(part.goal_point), WRAP_OFFSET_M)


def bucket_grasp(world: World) -> ScriptedGrasp:
    """A hook on the lying bail's middle from above: the palm just over the bar, the fingers
    pointing away from the bucket (over it, they close on its rim) and curling round the bar's
    outside and underside without squeezing it. The palm then swings round the pivot keeping
    its orientation, the bar turning in the hook, and lifts: a firm wrap would tip the bucket
    over instead, and turning the palm with the bail ends behind the bar, out of reach.
    """
    part = world.functional_state()
    pivot, axis = world.functional_axis()
    grasp = power_wrap_from_above(world, axis, part.goal_point,
                                  _horizontal(part.goal_point - pivot), WRAP_OFFSET_M,
                                  press_m=-HOOK_CLEARANCE_M)
    return ScriptedGrasp(grasp.palm_pose, HOOK, grasp.approach, "carry")


def front_pinch(world: World) -> ScriptedGrasp:
    """Palm in front of the lid's free edge facing the hinge, fingers down into the gap."""
    part = world.functional_state()
    hinge_point, axis = world.functional_axis()
    edge = part.goal_point
    # Horizontal direction from the free edge to the hinge, perpendicular to the hinge axis.
    to_hinge = hinge_point - edge
    to_hinge[2] = 0.0
    to_hinge = _unit(to_hinge - (to_hinge @ axis) * axis)
    x = to_hinge
    z = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, x)
    rot = np.column_stack([x, y, z])
    thickness = world.instance.params["lid_thickness_m"]
    # Lowest point of the lid's free edge (the lid is tilted by its start angle).
    lid_normal = part.link_rot[:, 2]
    edge_bottom = edge - 0.5 * thickness * lid_normal
    edge_front = edge - 0.5 * thickness * abs(lid_normal @ x) * x
    finger_top_z = edge_bottom[2] - LID_GAP_M
    origin_z = finger_top_z - (PHALANX_HALF_M - KNUCKLE_Z_M)
    origin_xy = (edge_front - (PALM_FACE_X_M - PALM_PRESS_M) * x)[:2]
    origin = np.array([origin_xy[0], origin_xy[1], origin_z])
    return ScriptedGrasp(_pose(rot, origin), FRONT_PINCH, x, "rotate", turn_from_start=True,
                         approach_speed_mps=0.15)


GRASPS = {"laptop": front_pinch, "toilet": front_pinch, "faucet": faucet_grasp,
          "bucket": bucket_grasp}


def scripted_grasp(world: World) -> ScriptedGrasp:
    """The scripted grasp of the world's placed object (at its current joint state)."""
    return GRASPS[world.task](world)


# ---- inverse kinematics -------------------------------------------------------------------
def _rotation_error(target: NDArray[np.float64], current: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation vector that turns ``current`` into ``target`` (both in the same frame)."""
    return Rotation.from_matrix(target @ current.T).as_rotvec()


def solve_ik(world: World, palm_pose: NDArray[np.float64], hand_q: NDArray[np.float64],
             seed_arm: NDArray[np.float64] | None = None, position_only: bool = False,
             more_seeds: bool = True) -> tuple[NDArray[np.float64], float, float]:
    """Arm joints that put palm_center at ``palm_pose``, by damped least squares on pybullet.

    Starts from ``seed_arm`` (a nearby solution: one try is usually enough), then, with
    ``more_seeds``, from each of ``IK_SEEDS`` until one converges. Teleports the world's robot
    (it is a planning tool; reset the robot afterwards).

    Returns:
        (22,) joints (arm solution + ``hand_q``), position error (m), rotation error (rad) of
        the best try.
    """
    robot = world.robot
    lower, upper = robot.lower[:ARM_DOF], robot.upper[:ARM_DOF]
    cfg = ControlConfig()
    best: tuple[NDArray[np.float64], float, float] | None = None
    seeds = ([] if seed_arm is None else [seed_arm]) + (IK_SEEDS if more_seeds else [])
    for seed in seeds:
        q = np.concatenate([seed, hand_q])
        for _ in range(IK_ITERATIONS):
            robot.reset_joints(q)
            frames = world.hand_frames()
            dp = palm_pose[:3, 3] - frames.palm_pos
            dr = np.zeros(3) if position_only else _rotation_error(palm_pose[:3, :3], frames.palm_rot)
            err_p, err_r = float(np.linalg.norm(dp)), float(np.linalg.norm(dr))
            if err_p < IK_TOLERANCE_M / 4 and err_r < IK_TOLERANCE_RAD / 4:
                break
            jac = world.palm_jacobian()
            if position_only:
                jac[3:] = 0.0
            step = arm_qvel(np.concatenate([dp, dr]), jac, cfg)
            q[:ARM_DOF] = np.clip(q[:ARM_DOF] + np.clip(step, -0.3, 0.3), lower, upper)
        if best is None or err_p + 0.1 * err_r < best[1] + 0.1 * best[2]:
            best = (q.copy(), err_p, err_r)
        if err_p < IK_TOLERANCE_M and err_r < IK_TOLERANCE_RAD:
            break
    robot.reset_joints(best[0])
    return best


def _min_distance(world: World, clearance: float) -> float:
    """Closest distance between the robot and the object or table (negative: penetration)."""
    robot = world.robot
    d = clearance
    for body in (world.object_id, *world.static_ids):
        for hit in p.getClosestPoints(robot.body_id, body, clearance, physicsClientId=world.client):
            if body != world.object_id and hit[3] in (-1, 0):
                continue  # base and link1 stand on the table or pedestal
            d = min(d, hit[8])
    return d


def _converged(err_p: float, err_r: float) -> bool:
    return err_p < IK_TOLERANCE_M and err_r < IK_TOLERANCE_RAD


def collision_free_start(world: World, grasp: ScriptedGrasp,
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """Back the palm off against ``grasp.approach`` until the robot clears the object and table.

    Every IK branch of the grasp (one per converging seed: wrist flipped or not, elbow high or
    low) is backed off, and the one that clears soonest wins: near the table one branch often
    drives the wrist into it where the other does not.

    Returns:
        (22,) start joints, (4, 4) start palm pose, and whether a clear start was found.
    """
    best: tuple[int, NDArray[np.float64], NDArray[np.float64]] | None = None
    fallback = None
    steps = int(MAX_BACKOFF_M / BACKOFF_STEP_M) + 1
    for seed in IK_SEEDS:
        q, err_p, err_r = solve_ik(world, grasp.palm_pose, grasp.hand.preshape, seed,
                                   more_seeds=False)
        if not _converged(err_p, err_r):
            continue
        pose = grasp.palm_pose.copy()
        for k in range(steps if best is None else best[0]):
            pose[:3, 3] = grasp.palm_pose[:3, 3] - k * BACKOFF_STEP_M * grasp.approach
            q, err_p, err_r = solve_ik(world, pose, grasp.hand.preshape, q[:ARM_DOF],
                                       more_seeds=False)
            if not _converged(err_p, err_r):
                break
            fallback = fallback or (q.copy(), pose.copy())
            if _min_distance(world, START_CLEARANCE_M) >= START_CLEARANCE_M:
                best = (k, q.copy(), pose.copy())
                break
    if best is not None:
        return best[1], best[2], True
    if fallback is None:
        return np.concatenate([HOME_QPOS[:ARM_DOF], grasp.hand.preshape]), grasp.palm_pose, False
    return fallback[0], fallback[1], False


# ---- scripted inits -----------------------------------------------------------------------
@dataclass(frozen=True)
class PlannedInit:
    """One row of a scripted ``dex.inits`` artifact."""

    object_xyz: NDArray[np.float64]
    object_yaw: float
    palm_pose: NDArray[np.float64]  # the collision-free start pose of the palm
    grasp_qpos: NDArray[np.float64]
    mgp_qpos: NDArray[np.float64]
    mgpr_qpos: NDArray[np.float64]
    valid: bool


def plan_scripted_init(world: World, index: int, seed: int, big: bool = False) -> PlannedInit:
    """Place the world's object for ``(index, seed)`` and plan the scripted start states.

    ``grasp_qpos``: the collision-free start of the scripted grasp (hand in its preshape);
    ``mgpr_qpos``: the same palm pose, open hand; ``mgp_qpos``: the same palm position with the
    home orientation (palm down), open hand.
    """
    inst = world.instance
    xyz, yaw = inst.sample_placement(placement_rng(world.task, inst.split, index, seed), big=big)
    world.place_object(xyz, yaw)
    world.set_functional_q(inst.start_q)
    world.robot.reset_joints(HOME_QPOS)
    grasp = scripted_grasp(world)
    grasp_q, start_pose, valid = collision_free_start(world, grasp)
    mgpr_q, *_ = solve_ik(world, start_pose, OPEN_HAND, grasp_q[:ARM_DOF])
    world.robot.reset_joints(HOME_QPOS)
    home_rot = world.hand_frames().palm_rot
    mgp_pose = start_pose.copy()
    mgp_pose[:3, :3] = home_rot
    mgp_q, *_ = solve_ik(world, mgp_pose, OPEN_HAND)
    world.robot.reset_joints(HOME_QPOS)
    return PlannedInit(np.asarray(xyz, float), float(yaw), start_pose, grasp_q, mgp_q, mgpr_q,
                       valid)


def write_scripted_inits(task: str, split: str, instances: list[int], seeds: list[int],
                         out: Path, *, big: bool = False, overwrite: bool = False) -> Path:
    """A ``dex.inits`` artifact of scripted grasps for every (instance, seed) pair.

    Args:
        task: laptop, faucet, bucket or toilet.
        split: train or test.
        instances: instance indices.
        seeds: placement seeds (each instance gets all of them).
        out: the artifact to write.
        big: plan for the "big" workspace.
        overwrite: replace an existing artifact.

    Returns:
        ``out``.
    """
    check_task(task)
    check_split(split)
    if not instances or not seeds:
        raise ConfigError("write_scripted_inits needs at least one instance and one seed")
    rows: list[tuple[int, int, PlannedInit]] = []
    world = World(task, get_instance(task, split, instances[0]))
    try:
        for index in instances:
            world.reload(get_instance(task, split, index))
            for seed in seeds:
                rows.append((index, seed, plan_scripted_init(world, index, seed, big)))
    finally:
        world.close()
    config = {"task": task, "split": split, "instances": instances, "seeds": seeds, "big": big,
              "planner": "scripted"}
    plans = [r[2] for r in rows]
    arrays = {
        "placement": np.arange(len(rows)),
        "instance": [r[0] for r in rows],
        "seed": [r[1] for r in rows],
        **{name: np.stack([getattr(plan, name) for plan in plans])
           for name in ("object_xyz", "palm_pose", "grasp_qpos", "mgp_qpos", "mgpr_qpos")},
        "object_yaw": [plan.object_yaw for plan in plans],
        # The scripted start is itself backed off the part: it is its own pre-grasp.
        "pregrasp_qpos": np.stack([plan.grasp_qpos for plan in plans]),
        "hand_type": np.zeros(len(rows)),
        "valid": [plan.valid for plan in plans],
    }
    write_inits_rows(out, arrays, stage="scripted-inits", config=config,
                     meta={"task": task, "split": split}, overwrite=overwrite)
    valid = sum(r[2].valid for r in rows)
    logger.info("wrote %s: %d scripted grasps (%d valid)", out, len(rows), valid)
    return out


# ---- controller ---------------------------------------------------------------------------
class ScriptedController:
    """Drives an env (any init mode that starts at a scripted grasp) through the task.

    Call `reset` after each ``env.reset``, then ``action = controller(obs)`` each step. It reads
    the env's world directly: it is a privileged script, not a policy.
    """

    approach_gain = 5.0  # 1/s: palm position error to linear velocity
    rotation_gain = 4.0  # 1/s: palm rotation error to angular velocity
    lead_rad = 0.25  # how far ahead of the part's angle the palm is driven
    turn_margin_rad = 0.15  # drive the part this far past its done angle
    carry_speed_radps = 1.0  # the bucket: how fast the palm swings round the pivot
    lift_m = 0.32  # and how high it goes once the bail stands
    lift_speed_mps = 0.15

    def __init__(self, env) -> None:
        self.env = env.unwrapped
        self.cfg: ControlConfig = self.env.cfg.control

    def reset(self) -> None:
        world = self.env.world
        self.grasp = scripted_grasp(world)
        self.t = 0
        self.hinge_point, self.axis = world.functional_axis()
        self.q_grip: float | None = None  # the part's angle when the hand has closed
        inst = world.instance
        # Turn the part towards done_q: the axis sign that increases progress.
        self.direction = np.sign(inst.done_q - inst.start_q)
        self.phase = "approach"
        self.palm_track: list[NDArray[np.float64]] = []
        self.t_closing = 0
        self.palm_turn = 0.0
        self.swing = 0.0
        self.lift = 0.0

    def _hand(self, fraction: float) -> NDArray[np.float64]:
        shape = self.grasp.hand
        return shape.preshape + np.clip(fraction, 0.0, 1.0) * (shape.closed - shape.preshape)

    def _twist_to(self, target: NDArray[np.float64], max_speed_mps: float | None = None,
                  ) -> NDArray[np.float64]:
        hand = self.env.world.hand_frames()
        v = self.approach_gain * (target[:3, 3] - hand.palm_pos)
        if max_speed_mps is not None and np.linalg.norm(v) > max_speed_mps:
            v *= max_speed_mps / np.linalg.norm(v)
        w = self.rotation_gain * _rotation_error(target[:3, :3], hand.palm_rot)
        return np.concatenate([v, w])

    def _carried(self) -> NDArray[np.float64]:
        """The bail: the grasp pose swung round the pivot as it was (the bucket may slide; the
        path does not chase it), orientation kept, then raised."""
        inst = self.env.world.instance
        swing = abs(inst.done_q - inst.start_q)
        dt = self.env._dt
        if self.swing < swing:
            self.swing = min(self.swing + self.carry_speed_radps * dt, swing)
        else:
            self.lift = min(self.lift + self.lift_speed_mps * dt, self.lift_m)
        rot = Rotation.from_rotvec(self.axis * self.direction * self.swing).as_matrix()
        pose = self.grasp.palm_pose.copy()
        pose[:3, 3] = self.hinge_point + rot @ (pose[:3, 3] - self.hinge_point)
        pose[2, 3] += self.lift
        return pose

    def _turned(self, angle: float) -> NDArray[np.float64]:
        """The grasp pose turned rigidly by ``angle`` about the (current) joint axis."""
        world = self.env.world
        point, axis = world.functional_axis()
        rot = Rotation.from_rotvec(axis * angle).as_matrix()
        pose = self.grasp.palm_pose.copy()
        pose[:3, :3] = rot @ pose[:3, :3]
        pose[:3, 3] = point + rot @ (pose[:3, 3] - point)
        return pose

    def __call__(self, obs=None) -> NDArray[np.float32]:
        world = self.env.world
        self.t += 1
        if self.phase == "approach":
            target = self.grasp.palm_pose
            twist, fraction = self._twist_to(target, self.grasp.approach_speed_mps), 0.0
            # The grasp presses into the part, so "there" is within the press of the target;
            # a palm that stopped short against the part is there too.
            palm = world.hand_frames().palm_pos
            self.palm_track.append(palm)
            stalled = (len(self.palm_track) > STALL_STEPS
                       and np.linalg.norm(palm - self.palm_track[-1 - STALL_STEPS]) < STALL_M)
            gap = np.linalg.norm(target[:3, 3] - palm)
            if gap < PALM_PRESS_M + APPROACH_TOLERANCE_M or stalled or self.t >= MAX_APPROACH_STEPS:
                self.phase, self.t_closing = "close", self.t
        elif self.phase == "close":
            closing = self.t - self.t_closing
            twist, fraction = self._twist_to(self.grasp.palm_pose), closing / CLOSE_STEPS
            if closing >= CLOSE_STEPS + HOLD_STEPS:
                self.phase = "move"
        else:
            fraction = 1.0
            part = world.functional_state()
            inst = world.instance
            if self.q_grip is None:  # the hand's closing may have turned the part already
                self.q_grip = inst.start_q if self.grasp.turn_from_start else part.q
            if self.grasp.motion == "carry":
                twist = self._twist_to(self._carried())
            else:
                # The palm's turn leads the part's by at most lead_rad and never goes back, so
                # a part that lags (or that the closing hand pushed backwards) is waited for.
                turned = self.direction * (part.q - self.q_grip)
                goal = self.direction * (inst.done_q - self.q_grip) + self.turn_margin_rad
                self.palm_turn = max(self.palm_turn, min(turned + self.lead_rad, goal))
                twist = self._twist_to(self._turned(self.direction * self.palm_turn))
        action = np.zeros(ACTION_DIM)
        action[:ARM_DOF] = action_from_twist(twist, self.cfg)
        robot = world.robot
        action[ARM_DOF:] = hand_action(self._hand(fraction), robot.lower[ARM_DOF:], robot.upper[ARM_DOF:])
        return action.astype(np.float32)


def run_scripted(env, episodes: list[tuple[int, int]], *, stop_at_success: bool = True,
                 ) -> list[dict[str, float | int | bool]]:
    """Run the scripted controller for each ``(instance, placement seed)`` of ``episodes``.

    ``env`` must start at scripted grasps (init mode "grasp" on a `write_scripted_inits`
    artifact holding those placements). A placement whose planned grasp is invalid counts as a
    failure without running.

    Returns:
        Per episode: instance, seed, planned (a valid grasp existed), success_ever, steps,
        and the final progress.
    """
    controller = ScriptedController(env)
    inits = env.unwrapped.inits
    results = []
    for instance, seed in episodes:
        result = {"instance": instance, "seed": seed, "planned": False, "success_ever": False,
                  "steps": 0, "progress": 0.0}
        planned = (inits.instance == instance) & (inits.seed == seed) & inits.valid
        if planned.any():
            obs, _ = env.reset(options={"instance": instance, "placement_seed": seed})
            controller.reset()
            result["planned"] = True
            done = False
            while not done:  # terminated: completion="terminal" ends the episode at success
                obs, _, terminated, truncated, info = env.step(controller(obs))
                done = terminated or truncated
                result["steps"] += 1
                if stop_at_success and info["success_ever"]:
                    break
            result.update(success_ever=bool(info["success_ever"]), progress=info["progress"])
        results.append(result)
    return results
