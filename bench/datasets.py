"""Dataset generation and segmentation training speed, on one core unless told otherwise.

    .venv/bin/python bench/datasets.py [--tasks faucet laptop] [--n 40] [--train-samples 256]

For each task: samples per second per core of `dex gen-data --kind seg` (initial camera,
TinyRenderer, 2048 points) and `--kind pretrain` (robot posed by IK, RL camera, 512 points),
drawn in this process so the figure is per core (`--workers k` scales it by about k on k free
cores). Then the training speed of both nets (`dex train-seg`'s pointnet preset at its default
1024 training points; `dex pretrain`'s smallpn on 512 points), as seconds per epoch of the
paper-sized sets (3,000 and 6,000 clouds), measured on `--train-samples` clouds.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from stages.datasets.samples import DataSpec, make_sample
from stages.datasets.views import SceneView
from stages.nets.pointnet import PointNetSeg, preset
from stages.nets.training import PointSet, TrainSettings, minibatches, set_threads
from stages.sim.layout import TASKS
from stages.sim.objects import N_INSTANCES


def gen_rate(task: str, kind: str, n: int) -> tuple[float, float]:
    """Samples per second in this process once the instance's world is built, and the seconds
    the build took. A dataset of N samples builds one world per instance (20 train instances)
    and per worker, so at the paper's sizes the steady rate is what counts."""
    spec = DataSpec(task, kind, "train", n=n * N_INSTANCES["train"])
    t = time.perf_counter()
    view = SceneView(task, "train", 0)
    build = time.perf_counter() - t
    try:
        make_sample(view, spec, 0)  # warm-up: first render, caches
        t = time.perf_counter()
        for k in range(1, n + 1):
            make_sample(view, spec, k * N_INSTANCES["train"])  # samples of instance 0
        rate = n / (time.perf_counter() - t)
    finally:
        view.close()
    return rate, build


def epoch_seconds(arch: str, n_classes: int, points: int, train_points: int, samples: int,
                  per_epoch: int) -> float:
    """Seconds of one training epoch of ``per_epoch`` clouds, timed on ``samples`` of them."""
    net = PointNetSeg(preset(arch, n_classes))
    rng = np.random.default_rng(0)
    data = PointSet.from_arrays(rng.normal(0.5, 0.1, (samples, points, 3)).astype(np.float32),
                                rng.integers(0, n_classes, (samples, points)))
    settings = TrainSettings(train_points=train_points)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    t = None
    for k, (x, y) in enumerate(minibatches(data, settings, epoch=0)):
        if k == 1:  # the first batch warms the allocator up
            t, done = time.perf_counter(), 0
        logits = net(x)
        loss = torch.nn.functional.cross_entropy(logits.reshape(-1, n_classes), y.reshape(-1))
        opt.zero_grad()
        loss.backward()
        opt.step()
        if t is not None:
            done += len(x)
    assert t is not None, "--train-samples must cover at least two batches"
    return (time.perf_counter() - t) / done * per_epoch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=TASKS)
    parser.add_argument("--n", type=int, default=40, help="samples drawn per task and kind")
    parser.add_argument("--train-samples", type=int, default=256, help="clouds timed per net")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for training")
    args = parser.parse_args()
    print(f"{'task':8s} {'seg samples/s/core':>19s} {'pretrain samples/s/core':>24s} "
          f"{'world build s (seg, pretrain)':>30s}")
    for task in args.tasks:
        (seg, seg_build), (pre, pre_build) = gen_rate(task, "seg", args.n), gen_rate(task, "pretrain", args.n)
        print(f"{task:8s} {seg:19.1f} {pre:24.1f} {seg_build:14.2f} {pre_build:8.2f}")
    threads = set_threads(args.threads)
    seg_epoch = epoch_seconds("pointnet", 2, 2048, 1024, args.train_samples, 3000)
    pre_epoch = epoch_seconds("smallpn", 4, 512, 0, args.train_samples, 6000)
    print(f"train-seg (pointnet, 1024 of 2048 points): {seg_epoch:.1f} s per epoch of 3000 clouds, "
          f"{threads} thread(s)")
    print(f"pretrain (smallpn, 512 points):            {pre_epoch:.1f} s per epoch of 6000 clouds, "
          f"{threads} thread(s)")


if __name__ == "__main__":
    main()
