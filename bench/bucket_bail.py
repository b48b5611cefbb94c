"""Where the bucket's prior finds no power wrap: the room between the lowered bail and the wall.

    .venv/bin/python bench/bucket_bail.py [--split test] [--inits INITS.zarr] [EVAL.zarr ...]

Every bucket starts with its bail tipped down to its joint stop (at most 1.45 rad), towards
the robot. A power wrap or hook closes fingers round the bar, so one finger (or the thumb)
must pass between the bar and the bucket's wall. For each instance of the split this prints
the body shape, the gap between the bar's surface (the grip's, where there is one) and the
wall at the bail's apex (the bail's widest point off the wall), the apex's height against the
rim, the thinnest finger part of the hand's collision model (for comparison), and, from an
inits artifact (`dex plan-inits`), the planned hand types per instance; from `dex evaluate`
artifacts of that split, the successes per instance and hand type.
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path

import numpy as np


def apex_gap(instance) -> tuple[float, float, float]:
    """(gap between bar surface and wall at the apex, apex height, rim height), metres."""
    from stages.sim.objects.bucket import _outer_half

    p, extra = instance.params, instance.extra
    down, rise, z_pivot = extra["down_rad"], extra["bail_rise_m"], extra["pivot_height_m"]
    radius = p["bar_radius_m"] + (p["grip_radius_extra_m"] if p["grip"] else 0.0)
    apex_x, apex_z = rise * np.sin(down), z_pivot + rise * np.cos(down)
    wall = float(_outer_half(p, min(apex_z, p["height_m"])))
    return apex_x - radius - wall, apex_z, p["height_m"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("evals", nargs="*", type=Path, help="dex evaluate artifacts of --split")
    parser.add_argument("--split", default="test")
    parser.add_argument("--inits", type=Path, help="a dex plan-inits artifact of the bucket")
    args = parser.parse_args()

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
    print(f"gaps: median {1000 * np.median(rows):.1f} mm, under 45 mm on {sum(g < 0.045 for g in rows)} "
          f"of {len(rows)} instances")


if __name__ == "__main__":
    main()
