"""The PPO point branch's minibatch cost: the max-pool variants, forward + backward, one process.

    .venv/bin/python bench/pointnet.py [--batch 500] [--points 608] [--threads 1] [--repeat 5]

smallpn (per-point Linear(3, 64) -> GELU -> Linear(64, 256), max-pool) on a PPO minibatch:

- plain: ``nn.Linear`` on (B, N, 3), then max (a (B, N, 256) graph; the paper's network as written)
- gather, whole batch: the winners found without gradients over the whole minibatch at once
- gather, blocks of 32: the same, 32 samples at a time (the block size before 2026-12-17)
- gather, blocks: the same, ``PICK_BLOCK`` samples at a time (`stages.nets.pointnet.max_pooled`)
- gather, blocks, bf16 pick: the winner search in bfloat16 (fast only with native bfloat16)

Prints seconds per minibatch (median of --repeat) and the ratio to plain; checks that the exact
variants give plain's value and gradient.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import stages.nets.pointnet as pn


def _time(fn, repeat: int) -> float:
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=500)
    parser.add_argument("--points", type=int, default=608)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    x = torch.randn(args.batch, args.points, 3) * 0.3
    net = pn.SmallPointNet()
    block = pn.PICK_BLOCK

    def step(gather: bool, bf16: bool, block_size: int):
        def run():
            pn.PICK_BLOCK = block_size
            net.zero_grad()
            out = pn.max_pooled(net.mlp, x, gather=gather, pick_bf16=bf16)
            out.sum().backward()
            return out.detach(), net.mlp.net[0].weight.grad.clone()
        return run

    variants = {
        "plain": step(False, False, block),
        "gather, whole batch": step(True, False, args.batch),
        "gather, blocks of 32": step(True, False, 32),
        f"gather, blocks of {block}": step(True, False, block),
        f"gather, blocks of {block}, bf16 pick": step(True, True, block),
    }
    ref_out, ref_grad = variants["plain"]()
    base = None
    for name, fn in variants.items():
        seconds = _time(fn, args.repeat)
        out, grad = fn()
        base = base or seconds
        d_out = float((out - ref_out).abs().max())
        d_grad = float((grad - ref_grad).abs().max() / ref_grad.abs().max())
        print(f"{name:34s} {seconds:7.3f} s per minibatch  {base / seconds:5.2f}x plain  "
              f"value off by {d_out:.1e}, first-layer gradient by {d_grad:.1e} (relative)")
    pn.PICK_BLOCK = block
    print(f"(batch {args.batch} x {args.points} points, {args.threads} torch thread(s))")


if __name__ == "__main__":
    main()
