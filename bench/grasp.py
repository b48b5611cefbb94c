"""Grasp prior on test placements: executed grasps that hold the functional part, and step times.

    .venv/bin/python bench/grasp.py [--tasks laptop faucet] [--proposers antipodal] [--n 24]
                                    [--seg-model-dir /work/dexruns/models] [--split test]
                                    [--details] [--objects ROOT]

For each task and each installed two-finger proposer (antipodal always; contact-graspnet and
anygrasp where `stages.grasping.proposers` can build them): phase one plans ``--n`` placements
(`stages.grasping.planning.plan_one`: placement k is test instance k mod 12 at placement seed
k div 12, captured by the initial camera as the env places it), and each planned (valid) grasp is
executed in the env's physics (`stages.grasping.execute`: pre-grasp, approach, close the hand).
A grasp counts when at least two finger groups (index, middle, ring, thumb) touch the functional
part at the end. Goal: >= 90 % of all placements per task and proposer. For reference the table
also counts DexArt's "grasped" rule of the task at the end (palm within 0.2 m of the goal point,
0.1 m for the toilet; three groups for the bucket; the palm on the part for laptop and faucet),
which the policy, not the grasp, must meet. "arm in scene" counts the planned grasps whose arm
(link2 to link6) is inside the object, table or pedestal by pybullet at the pre-grasp or the grasp; "arm passed"
the reachable candidates the plan passed over because the arm touched the scene cloud.

Then the seconds of each step of one placement, from cloud to joint angles (segment -> propose
-> map_collide -> ik; the MGP/MGPR start states, "priors", are left out), median and 90th
percentile over all placements (planned or not), and their total; goal: a median <= 1 s on one
core ("<= 1 s" column; the p90 is printed beside it). The capture (placing the object and
rendering the initial camera) is timed apart, over the placements whose instance's world was
already built. The process is pinned to one core; other processes on the machine slow every
figure, so the load average is printed.

The functional part comes from ``--seg-model-dir``/TASK-seg.zarr (a `dex train-seg` model)
where it exists, else from the ground truth (the oracle); the table says which. With
``--objects ROOT`` the placements are of the objects in ROOT/TASK (PartNet-Mobility layout, e.g.
`python -m stages.sim.objects.examples ROOT`) instead of the generated instances.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stages.core.errors import DexError
from stages.grasping.execute import GraspExecution, execute_grasp, place_for_execution
from stages.grasping.planning import PlanSpec, close_worker, plan_one
from stages.grasping.prior import PriorSettings
from stages.grasping.proposers import get_proposer, proposer_names
from stages.sim.layout import TASKS
from stages.sim.objects import get_instance
from stages.sim.tasks.config import TASK_RULES, EnvConfig
from stages.sim.world import PhysicsConfig, World

CHAIN: tuple[str, ...] = ("segment", "propose", "map_collide", "ik")


@dataclass
class Outcome:
    """One task and proposer over its placements."""

    task: str
    proposer: str
    segmenter: str
    placements: int = 0
    planned: int = 0
    grasped: int = 0
    env_grasped: int = 0  # DexArt's "grasped" rule of the task at the end of the execution
    arm_inside: int = 0  # planned grasps whose arm is inside the object/table at the pre-grasp or grasp
    arm_collisions: int = 0  # reachable candidates the plan passed over for the arm touching the cloud
    seconds: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in (*CHAIN, "total")})
    capture_s: list[float] = field(default_factory=list)
    execute_s: list[float] = field(default_factory=list)
    misses: list[str] = field(default_factory=list)


def installed_proposers() -> list[str]:
    """The proposers that can be built here (antipodal always)."""
    names = []
    for name in proposer_names():
        try:
            get_proposer(name)
        except DexError:
            continue
        names.append(name)
    return names


def dexart_grasped(task: str, result: GraspExecution) -> bool:
    """The env's "grasped" (palm near the goal point, the task's finger groups, the palm on the
    part where the task needs it) at the end of an execution."""
    rule = TASK_RULES[task].grasp
    return (result.palm_to_goal_m < rule.palm_distance_m
            and len(result.finger_groups) >= rule.min_finger_groups
            and (result.palm or not rule.needs_palm))


def _miss(row: dict, plan, result: GraspExecution | None) -> str:
    where = f"k={row['placement']} instance {row['instance']} seed {row['seed']}"
    if result is None:
        return f"{where}: no valid grasp ({plan.functional_points} functional points, " \
               f"{plan.grasp_count} two-finger grasps)"
    return (f"{where}: hand type {plan.hand_type}, groups {','.join(result.finger_groups) or '-'} "
            f"(touched {','.join(result.touched_groups) or '-'}), clearance at pre-grasp "
            f"{result.pregrasp_clearance_m * 1e3:.1f} mm / grasp {result.grasp_clearance_m * 1e3:.1f} mm "
            f"(arm {result.arm_clearance_m * 1e3:.1f} mm), "
            f"approach hit {','.join(result.approach_contacts) or '-'}"
            f"{' (body)' if result.approach_body_contact else ''}, part moved {result.part_moved:.2f}")


def bench(task: str, proposer: str, n: int, split: str, model: Path | None,
          objects: Path | None = None) -> Outcome:
    spec = PlanSpec(task, split, n=n, model=model, prior=PriorSettings(proposer=proposer),
                    objects=objects)
    out = Outcome(task, proposer, "oracle" if model is None else f"model {model.name}")
    physics = PhysicsConfig(solver_iterations=EnvConfig().solver_iterations)
    # Instance-major, as `dex plan-inits` splits its work: one world per instance.
    order = sorted(range(n), key=lambda k: (spec.placement(k)[0], k))
    world: World | None = None
    built: int | None = None
    try:
        for k in order:
            instance = spec.placement(k)[0]
            start = time.perf_counter()
            row, plan = plan_one(spec, k)
            wall = time.perf_counter() - start
            if built == instance:  # the instance's scene view was already built
                out.capture_s.append(wall - sum(plan.seconds.values()))
            built = instance
            out.placements += 1
            out.arm_collisions += plan.arm_collisions
            chain = [plan.seconds[s] for s in CHAIN]
            for step, value in zip(CHAIN, chain, strict=True):
                out.seconds[step].append(value)
            out.seconds["total"].append(sum(chain))
            if not plan.valid:
                out.misses.append(_miss(row, plan, None))
                continue
            out.planned += 1
            inst = get_instance(task, split, instance, objects_dir=objects)
            if world is None:
                world = World(task, inst, physics=physics)
            start = time.perf_counter()
            place_for_execution(world, row["object_xyz"], row["object_yaw"], inst)
            result = execute_grasp(world, plan.pregrasp_qpos, plan.grasp_qpos, plan.hand_type)
            out.execute_s.append(time.perf_counter() - start)
            out.env_grasped += dexart_grasped(task, result)
            out.arm_inside += result.arm_clearance_m < 0
            if result.grasped:
                out.grasped += 1
            else:
                out.misses.append(_miss(row, plan, result))
    finally:
        close_worker()
        if world is not None:
            world.close()
    return out


def _ms(values: list[float]) -> str:
    if not values:
        return f"{'-':>11s}"
    v = np.asarray(values) * 1e3
    return f"{np.median(v):5.0f}/{np.percentile(v, 90):<5.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--proposers", nargs="+", default=None,
                    help="default: every installed proposer")
    ap.add_argument("--n", type=int, default=24, help="placements per task (12 test instances x 2 seeds)")
    ap.add_argument("--split", default="test")
    ap.add_argument("--seg-model-dir", type=Path, default=None,
                    help="folder of TASK-seg.zarr models (the oracle where one is missing)")
    ap.add_argument("--details", action="store_true", help="print each placement that missed")
    ap.add_argument("--objects", type=Path, default=None,
                    help="ROOT of object folders, ROOT/TASK per task (default: the generated instances)")
    args = ap.parse_args()
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    import torch

    torch.set_num_threads(1)
    proposers = args.proposers or installed_proposers()
    print(f"grasp prior on {args.n} {args.split} placements per task; one core, load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    outcomes = []
    for task in args.tasks:
        path = None if args.seg_model_dir is None else args.seg_model_dir / f"{task}-seg.zarr"
        model = path if path is not None and path.exists() else None
        for proposer in proposers:
            objects = None if args.objects is None else args.objects / task
            outcomes.append(o := bench(task, proposer, args.n, args.split, model, objects))
            if args.details:
                for line in o.misses:
                    print(f"  miss {task} {proposer}: {line}")
    print()
    print(f"{'task':7s} {'proposer':16s} {'segmenter':19s} {'placed':>6s} {'planned':>11s} "
          f"{'grasped >= 2 groups':>20s} {'of planned':>10s} {'DexArt rule':>11s} {'exec ms':>7s} "
          f"{'arm in scene':>12s} {'arm passed':>10s}")
    for o in outcomes:
        share = o.grasped / max(o.placements, 1)
        of_planned = o.grasped / max(o.planned, 1)
        mark = "ok" if share >= 0.9 else "MISS"
        exec_ms = np.median(o.execute_s) * 1e3 if o.execute_s else float("nan")
        print(f"{o.task:7s} {o.proposer:16s} {o.segmenter:19s} {o.placements:6d} "
              f"{o.planned:4d} ({o.planned / max(o.placements, 1):4.0%}) "
              f"{o.grasped:6d} ({share:4.0%}) {mark:4s} {of_planned:10.0%} "
              f"{o.env_grasped:4d} ({o.env_grasped / max(o.placements, 1):4.0%}) {exec_ms:7.0f} "
              f"{o.arm_inside:12d} {o.arm_collisions:10d}")
    print()
    print("ms per placement, median/p90 over all placements (capture apart)")
    print(f"{'task':7s} {'proposer':16s} " + " ".join(f"{s:>11s}" for s in (*CHAIN, "total"))
          + f" {'<= 1 s':>6s} {'capture':>11s}")
    for o in outcomes:
        total = o.seconds["total"]
        mark = "-" if not total else ("ok" if np.median(total) <= 1.0 else "MISS")
        print(f"{o.task:7s} {o.proposer:16s} "
              + " ".join(_ms(o.seconds[s]) for s in (*CHAIN, "total"))
              + f" {mark:>6s} {_ms(o.capture_s)}")


if __name__ == "__main__":
    main()
