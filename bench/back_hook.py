"""Why a laptop placement gets no back hook: its candidates by reject reason, and which hand links collide.

    .venv/bin/python bench/back_hook.py [--table data/hand_table.zarr] [--instance 3] [--n 10]
                                        [--split test] [--model results/laptop/seg.zarr] [--contacts 1024]

Phase one as `dex plan-inits` runs it with the laptop's pipeline.toml flags (`--choose goal
--hand-types back_hook,power_wrap,pinch,tripod,hook --prefer-hand-types back_hook --max-grasps
200 --contacts 1024`), on placement seeds 0..n-1 of one laptop instance (``--split``), with the hand
table ``--table``. Per placement: the hand type chosen, the two-finger grasps proposed, and the
back-hook candidates per `RejectReason` (NONE: kept). Then, over every back-hook candidate
rejected for HAND_COLLISION, how many touch the functional part's points and the rest of the
cloud, per hand link (a candidate counts once per link it touches; the check is the stage's,
`stages.grasping.collision.CloudCollisionChecker` with its 3 mm margin, on the whole cloud
before the stage's crop). The functional part is the PointNet1 mask of ``--model`` where it
exists, else the ground truth. Compare two tables by running it twice.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np

LAPTOP_HAND_TYPES = ("back_hook", "power_wrap", "pinch", "tripod", "hook")


def main() -> None:
    from stages.core.seeding import derive_seed
    from stages.datasets.scenes import capture_sim_scene
    from stages.grasping.collision import CloudCollisionChecker
    from stages.grasping.hand_map import (
        DEFAULT_TABLE_PATH,
        HandType,
        RejectReason,
        SelectionConfig,
        hand_shape_poses,
    )
    from stages.grasping.planning import PlanSpec, _prior_for, _view_for
    from stages.grasping.prior import MapSettings, PriorSettings, map_scene
    from stages.grasping.proposers import GraspScene

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--table", type=Path, default=DEFAULT_TABLE_PATH)
    parser.add_argument("--instance", type=int, default=3)
    parser.add_argument("--n", type=int, default=10)
    parser.add_argument("--split", default="test")
    parser.add_argument("--model", type=Path, default=Path("results/laptop/seg.zarr"))
    parser.add_argument("--contacts", type=int, default=1024)
    args = parser.parse_args()

    prior = PriorSettings(choose="goal", prefer_hand_types=("back_hook",), max_grasps=200,
                          contacts=args.contacts, table_path=args.table,
                          mapping=MapSettings(hand_types=LAPTOP_HAND_TYPES))
    model = args.model if args.model.exists() else None
    spec = PlanSpec("laptop", args.split, args.n, instances=(args.instance,), model=model, prior=prior)
    margin = SelectionConfig().margin_m
    print(f"laptop {args.split} instance {args.instance}, placement seeds 0..{args.n - 1}, table {args.table}, "
          f"functional part from {model or 'the ground truth'}")
    links: dict[str, Counter] = {"part": Counter(), "rest": Counter()}
    chosen, kept_total, rejected_total = Counter(), 0, 0
    for k in range(args.n):
        instance, seed = spec.placement(k)
        view = _view_for(spec, instance)
        capture = capture_sim_scene(view, seed)
        cam = capture.camera
        planner = _prior_for(spec)
        plan = planner.plan(capture.points, capture.labels, cam.T_robot_cam, cam.K, (cam.width, cam.height),
                            index=k, goal_point=view.world.goal_point())
        # The plan's own steps again, to see the back-hook candidates' verdicts.
        points = np.asarray(capture.points, np.float32)
        mask = planner.segmenter("laptop", points, capture.labels, k)
        scene = GraspScene(points.astype(np.float64), mask, cam.T_robot_cam, cam.K, (cam.width, cam.height))
        grasps = planner.proposer.propose(scene, prior.max_grasps, derive_seed(prior.seed, k))
        candidates, verdict = map_scene(grasps, scene.points, scene.camera_pose[:3, 3], planner.table_z,
                                        planner.table, planner.model, prior.mapping)
        back_hook = candidates.hand_type == HandType.BACK_HOOK
        reasons = verdict.reject_reason[back_hook]
        name = HandType(plan.hand_type).name.lower() if plan.valid else "none"
        chosen[name] += 1
        kept_total += int((reasons == RejectReason.NONE).sum())
        print(f"  seed {seed}: chose {name:10s} grasps {len(grasps):3d}, back-hook candidates "
              + ", ".join(f"{RejectReason(r).name.lower()} {int((reasons == r).sum())}" for r in np.unique(reasons)))
        hit = np.flatnonzero(back_hook & (verdict.reject_reason == RejectReason.HAND_COLLISION))
        rejected_total += len(hit)
        if not len(hit):
            continue
        poses = hand_shape_poses(planner.model, candidates.palm_pose[hit], candidates.hand_qpos[hit])
        for where, select in (("part", mask), ("rest", ~mask)):
            checker = CloudCollisionChecker(scene.points[select], planner.model.shapes, margin)
            for pose_set in poses:
                links[where].update({planner.model.shapes[s].link for s in checker.touching_shapes(pose_set)})
    print(f"chosen: {dict(chosen)}; back-hook candidates kept {kept_total}, rejected for hand collision {rejected_total}")
    for where in ("part", "rest"):
        print(f"  links touching the {where:4s} (candidates): "
              + (", ".join(f"{link} {n}" for link, n in links[where].most_common()) or "none"))


if __name__ == "__main__":
    main()
