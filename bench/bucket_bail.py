"""Where the bucket's prior finds no power wrap: the room between the lowered bail and the wall.

    .venv/bin/python bench/bucket_bail.py [--split test] [--inits INITS.zarr] [--probe N] [EVAL.zarr ...]

Every bucket starts with its bail tipped down to its joint stop (at most 1.45 rad), towards
the robot. A power wrap or hook closes fingers round the bar, so one finger (or the thumb)
must pass between the bar and the bucket's wall. For each instance of the split this prints
the body shape, the gap between the bar's surface (the grip's, where there is one) and the
wall at the bail's apex (the bail's widest point off the wall), the apex's height against the
rim, the thinnest finger part of the hand's collision model (for comparison), and, from an
inits artifact (`dex plan-inits`), the planned hand types per instance; from `dex evaluate`
artifacts of that split, the successes per instance and hand type. With ``--probe N``, placement
seeds 0 to N - 1 of each instance with under 45 mm are captured and their power-wrap candidates (the prior's
proposer with 200 grasps, PointNet1 of ``--model``) checked against the capture's bucket body
and bail points at the check's 3 mm margin and at none: how many candidates touch each.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np
import torch

# Instances with less room than this between bail and wall are the ones --probe checks.
TIGHT_GAP_M = 0.045


def apex_gap(instance) -> tuple[float, float, float]:
    """(gap between bar surface and wall at the apex, apex height, rim height), metres."""
    from stages.sim.objects.bucket import _outer_half

    p, extra = instance.params, instance.extra
    down, rise, z_pivot = extra["down_rad"], extra["bail_rise_m"], extra["pivot_height_m"]
    radius = p["bar_radius_m"] + (p["grip_radius_extra_m"] if p["grip"] else 0.0)
    apex_x, apex_z = rise * np.sin(down), z_pivot + rise * np.cos(down)
    wall = float(_outer_half(p, min(apex_z, p["height_m"])))
    return apex_x - radius - wall, apex_z, p["height_m"]


def power_wrap_prior(model: Path):
    """The prior whose proposer, hand table and model --probe uses: power wraps only, 200 grasps."""
    from stages.datasets.scenes import ModelSegmenter
    from stages.grasping.prior import GraspPrior, MapSettings, PriorSettings

    settings = PriorSettings(max_grasps=200, mapping=MapSettings(hand_types=("power_wrap",)))
    return GraspPrior("bucket", settings, ModelSegmenter(model, "bucket", settings.seed))


def probe_power_wraps(prior, split: str, index: int, seeds: range) -> str:
    """Per placement: power-wrap candidates, and how many touch the body / the bail / either,
    at 3 mm and 0 mm margins."""
    from stages.core.seeding import derive_seed
    from stages.datasets.scenes import capture_sim_scene
    from stages.datasets.views import SceneView
    from stages.grasping.collision import CloudCollisionChecker
    from stages.grasping.hand_map import hand_shape_poses, hand_types_named, map_to_hand_types
    from stages.grasping.proposers import GraspScene
    from stages.sim.layout import PointLabel

    settings = prior.settings
    m = settings.mapping
    view = SceneView("bucket", split, index)
    parts = []
    try:
        for seed in seeds:
            capture = capture_sim_scene(view, seed)
            points, labels = np.asarray(capture.points, np.float64), np.asarray(capture.labels)
            mask = prior.segmenter("bucket", capture.points.astype(np.float32), capture.labels, seed)
            cam = capture.camera
            scene = GraspScene(points, mask, cam.T_robot_cam, cam.K, (cam.width, cam.height))
            grasps = prior.proposer.propose(scene, settings.max_grasps, derive_seed(settings.seed, seed))
            found = map_to_hand_types(grasps, prior.table, m.width_clearance_m, m.pregrasp_opening_m,
                                      m.pregrasp_backoff_m, hand_types_named(m.hand_types))
            shapes = hand_shape_poses(prior.model, found.palm_pose, found.hand_qpos)
            text = []
            for margin in (0.003, 0.0):
                body, bail = (CloudCollisionChecker(points[labels == lab], prior.model.shapes, margin)
                              .collides(shapes) for lab in (PointLabel.OBJECT_BODY, PointLabel.FUNCTIONAL_PART))
                text.append(f"{1000 * margin:.0f} mm: body {body.sum()}, bail {bail.sum()}, "
                            f"clear {(~body & ~bail).sum()}")
            parts.append(f"seed {seed}: {len(found)} candidates; " + "; ".join(text))
    finally:
        view.close()
    return " | ".join(parts)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evals", nargs="*", type=Path, help="dex evaluate artifacts of --split")
    parser.add_argument("--split", default="test")
    parser.add_argument("--inits", type=Path, help="a dex plan-inits artifact of the bucket")
    parser.add_argument("--probe", type=int, default=0,
                        help="placements per instance whose power-wrap candidates are checked")
    parser.add_argument("--model", type=Path, default=Path("results/bucket/seg.zarr"),
                        help="PointNet1 for --probe (dex train-seg)")
    args = parser.parse_args()
    if args.probe < 0:
        parser.error(f"--probe must be 0 or more, got {args.probe}")
    torch.set_num_threads(1)

    from stages.core.artifacts import read_artifact
    from stages.grasping.collision import hand_collision_shapes
    from stages.grasping.hand_map import HAND_TYPE_NAMES
    from stages.sim.objects import get_instance
    from stages.sim.objects.registry import N_INSTANCES

    fingers = [s for s in hand_collision_shapes() if s.link != "palm"]
    thinnest = min(2 * min(s.half_extents[:2]) for s in fingers)
    print(f"bucket {args.split}: the thinnest finger part of the hand model is {1000 * thinnest:.1f} mm")
    planned: dict[int, Counter] = {}
    if args.inits is not None:
        art = read_artifact(args.inits, "dex.inits")
        for i, t, v in zip(art.load("instance"), art.load("hand_type"), art.load("valid"), strict=True):
            planned.setdefault(int(i), Counter())[HAND_TYPE_NAMES[int(t)] if v else "none"] += 1
    wins: dict[int, Counter] = {}
    for path in args.evals:
        art = read_artifact(path, "dex.eval")
        for i, t, s in zip(art.load("instance"), art.load("hand_type"), art.load("success"), strict=True):
            name = HAND_TYPE_NAMES[int(t)] if t >= 0 else "none"
            wins.setdefault(int(i), Counter())[f"{name} {'won' if s else 'lost'}"] += 1
    prior = power_wrap_prior(args.model) if args.probe else None
    rows = []
    for index in range(N_INSTANCES[args.split]):
        inst = get_instance("bucket", args.split, index)
        gap, apex_z, rim = apex_gap(inst)
        rows.append(gap)
        line = (f"{index:3d} {inst.params['body_shape']:6s} gap {1000 * gap:5.1f} mm, apex "
                f"{1000 * (apex_z - rim):+6.1f} mm from the rim")
        if index in planned:
            line += "; planned " + ", ".join(f"{k} {v}" for k, v in sorted(planned[index].items()))
        if index in wins:
            line += "; evaluated " + ", ".join(f"{k} {v}" for k, v in sorted(wins[index].items()))
        print(line)
        if prior is not None and gap < TIGHT_GAP_M:
            print("      power wraps, " + probe_power_wraps(prior, args.split, index, range(args.probe)))
    print(f"gaps: median {1000 * np.median(rows):.1f} mm, under {1000 * TIGHT_GAP_M:.0f} mm on "
          f"{sum(g < TIGHT_GAP_M for g in rows)} of {len(rows)} instances")


if __name__ == "__main__":
    main()
