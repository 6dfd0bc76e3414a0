#!/usr/bin/env python3
"""PyTorch side of benches/sampler_ssim.rs: grid_sample and Monodepth2's SSIM, forward
and forward + backward, at the shapes of the training step. A benchmarking aid only.

Extends the shared yardstick (perf/torch_bench.py: [4,3,96,320] only) to
[1,3,192,640], with the same definitions: grid uniform in [-1.1, 1.1], border padding,
align_corners=True (Monodepth2's normalisation), gradient w.r.t. the grid only; SSIM as
Monodepth2's module, loss mean(), gradient w.r.t. the first image.

Usage: python bench_ops.py [--runs N] [--out results.json]
"""
import argparse
import json
import statistics
import time

import torch
import torch.nn.functional as F

from torch_bench import SSIM  # Monodepth2's module, from the yardstick beside this file

torch.set_num_threads(2)
torch.manual_seed(0)
SHAPES = [(4, 3, 96, 320), (1, 3, 192, 640)]


def bench(fn, warmup, runs):
    for _ in range(warmup):
        fn()
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    res = {"torch": torch.__version__, "threads": torch.get_num_threads(), "median_ms": {}}
    for (b, c, h, w) in SHAPES:
        label = f"{b}x{c}x{h}x{w}"
        img = torch.rand(b, c, h, w)
        grid = (torch.rand(b, h, w, 2) * 2.2 - 1.1).requires_grad_(True)

        def gs_fwd():
            with torch.no_grad():
                F.grid_sample(img, grid, mode="bilinear", padding_mode="border", align_corners=True)

        def gs_fwdbwd():
            y = F.grid_sample(img, grid, mode="bilinear", padding_mode="border", align_corners=True)
            y.sum().backward()
            grid.grad = None

        ssim = SSIM()
        a = torch.rand(b, c, h, w, requires_grad=True)
        bb = torch.rand(b, c, h, w)

        def ssim_fwdbwd():
            ssim(a, bb).mean().backward()
            a.grad = None

        for name, fn in (("grid_sample/fwd", gs_fwd), ("grid_sample/fwdbwd", gs_fwdbwd), ("ssim/fwdbwd", ssim_fwdbwd)):
            ms = bench(fn, 5, args.runs)
            res["median_ms"][f"{name}/{label}"] = ms
            print(f"{name:22s} {label:14s} {ms:8.3f} ms", flush=True)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1)


if __name__ == "__main__":
    main()
