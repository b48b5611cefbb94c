"""Generalisation to objects no generator made: PointNet1's IoU and the grasp prior's executed
grasps on hand-made objects, against the same figures on the procedural test instances.

    .venv/bin/python bench/generalisation.py [--tasks laptop bucket] [--objects ROOT]
        [--models results] [--clouds 48] [--grasps 12] [--handmade 6]

The hand-made objects are `stages.sim.objects.examples` (PartNet-Mobility's raw layout: y-up
meshes under textured_objs/, a concave moving part, brought in by dex.json's up / front /
"scale": "auto"), ``--handmade`` test objects per task written into ROOT/TASK (default: a
temporary folder); any other ROOT of PartNet-style folders (ROOT/TASK/[test/]...) works too.

For each task, with the PointNet1 of ``--models``/TASK/seg.zarr (a `dex train-seg` model trained
on the procedural train instances, as results/build-priors.sh makes it):
- **IoU**: ``--clouds`` initial-camera clouds of the test split (`dex gen-data --kind seg`'s
  samples, seed 0), the model's per-class IoU at its own points per cloud, procedural vs
  hand-made;
- **grasps**: ``--grasps`` test placements planned with that model (`bench/grasp.py`'s `bench`:
  the whole of phase one, then the grasp executed in the env's physics); the share that holds
  the part with at least two finger groups, procedural vs hand-made.
Prints one table. Other processes on the machine do not change these figures (only the time).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from grasp import bench  # noqa: E402  (bench/grasp.py)

from stages.datasets.parallel import generate  # noqa: E402
from stages.datasets.samples import DataSpec  # noqa: E402
from stages.nets.artifact import read_model  # noqa: E402
from stages.nets.training import evaluate, point_subsets  # noqa: E402
from stages.sim.layout import TASKS  # noqa: E402
from stages.sim.objects.examples import write_object_set  # noqa: E402


def seg_iou(task: str, model: Path, clouds: int, objects: Path | None) -> float:
    """The functional part's IoU of ``model`` on ``clouds`` test clouds."""
    spec = DataSpec(task, "seg", "test", clouds, seed=0, objects=None if objects is None else str(objects))
    arrays = generate(spec, range(clouds), workers=1, desc=f"{task} clouds")
    net, art = read_model(model, kind="seg")
    data = point_subsets(arrays["points"], arrays["labels"], int(art.meta["points_per_cloud"]))
    return float(evaluate(net, data)[list(art.meta["classes"]).index("functional_part")])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    ap.add_argument("--objects", type=Path, default=None, help="ROOT/TASK object folders (default: hand-made, written to a temp dir)")
    ap.add_argument("--models", type=Path, default=Path("results"), help="folder with TASK/seg.zarr")
    ap.add_argument("--clouds", type=int, default=48, help="test clouds per task and object set")
    ap.add_argument("--grasps", type=int, default=12, help="test placements per task and object set")
    ap.add_argument("--handmade", type=int, default=6, help="hand-made test objects per task")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    root = args.objects
    if root is None:
        root = Path(tempfile.mkdtemp(prefix="dex-handmade-"))
        for task in args.tasks:
            write_object_set(root / task, task, n_train=0, n_test=args.handmade)
    print(f"hand-made objects in {root}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    rows = []
    for task in args.tasks:
        model = args.models / task / "seg.zarr"
        if not model.exists():
            print(f"{task}: no {model}; skipped (make it with results/build-priors.sh {task})")
            continue
        row = {"task": task}
        for name, objects in (("procedural", None), ("hand-made", root / task)):
            began = time.perf_counter()
            row[f"iou {name}"] = seg_iou(task, model, args.clouds, objects)
            o = bench(task, "antipodal", args.grasps, "test", model, objects)
            row[f"grasps {name}"] = (o.grasped, o.placements)
            row[f"planned {name}"] = o.planned
            print(f"{task} {name}: IoU {row[f'iou {name}']:.3f}, executed grasps {o.grasped}/{o.placements} "
                  f"(planned {o.planned}); {time.perf_counter() - began:.0f} s")
        rows.append(row)
    print()
    print(f"{'task':7s} {'IoU procedural':>15s} {'IoU hand-made':>14s} {'grasps procedural':>18s} "
          f"{'grasps hand-made':>17s}")
    for r in rows:
        gp, gh = r["grasps procedural"], r["grasps hand-made"]
        print(f"{r['task']:7s} {r['iou procedural']:15.3f} {r['iou hand-made']:14.3f} "
              f"{gp[0]:>8d}/{gp[1]:<3d} ({gp[0] / gp[1]:4.0%}) {gh[0]:>7d}/{gh[1]:<3d} ({gh[0] / gh[1]:4.0%})")
    print(f"(IoU: the functional part's, {args.clouds} test clouds each; grasps: placements whose executed "
          f"grasp holds the part with >= 2 finger groups, {args.grasps} each, planned with the task's PointNet1)")


if __name__ == "__main__":
    main()
