#!/usr/bin/env python3
"""PyTorch counterpart of benches/tools/conv_shapes.rs: the same convolutions, forward and
forward + backward, fastest of N runs, 2 threads. A benchmarking aid only.

Usage: python conv_shapes.py [runs] [label,label,..]"""
import os
import statistics
import sys
import time

import torch
import torch.nn.functional as F

torch.set_num_threads(2)
SHAPES = [
    ("bench3x3", 4, 64, 48, 160, 64, 3, 1, 1, True),
    ("stem7x7", 4, 3, 96, 320, 64, 7, 2, 3, False),
    ("l1_3x3", 4, 64, 24, 80, 64, 3, 1, 1, True),
    ("l2_3x3s2", 4, 64, 24, 80, 128, 3, 2, 1, True),
    ("l2_1x1s2", 4, 64, 24, 80, 128, 1, 2, 0, True),
    ("l2_3x3", 4, 128, 12, 40, 128, 3, 1, 1, True),
    ("l3_3x3s2", 4, 128, 12, 40, 256, 3, 2, 1, True),
    ("l3_3x3", 4, 256, 6, 20, 256, 3, 1, 1, True),
    ("l4_3x3s2", 4, 256, 6, 20, 512, 3, 2, 1, True),
    ("l4_3x3", 4, 512, 3, 10, 512, 3, 1, 1, True),
    ("l4_1x1s2", 4, 256, 6, 20, 512, 1, 2, 0, True),
    # The encoder at inference, [1,3,192,640].
    ("e_stem", 1, 3, 192, 640, 64, 7, 2, 3, False),
    ("e_l1", 1, 64, 48, 160, 64, 3, 1, 1, True),
    ("e_l2s2", 1, 64, 48, 160, 128, 3, 2, 1, True),
    ("e_l2ds", 1, 64, 48, 160, 128, 1, 2, 0, True),
    ("e_l2", 1, 128, 24, 80, 128, 3, 1, 1, True),
    # The encoders at the training step's B=4 320x192 (depth stem 3 channels, pose stem 6).
    ("t_stem", 4, 3, 192, 320, 64, 7, 2, 3, False),
    ("t_pstem", 4, 6, 192, 320, 64, 7, 2, 3, False),
    ("t1_3x3", 4, 64, 48, 80, 64, 3, 1, 1, True),
    ("t2_3x3s2", 4, 64, 48, 80, 128, 3, 2, 1, True),
    ("t2_1x1s2", 4, 64, 48, 80, 128, 1, 2, 0, True),
    ("t2_3x3", 4, 128, 24, 40, 128, 3, 1, 1, True),
    ("t3_3x3s2", 4, 128, 24, 40, 256, 3, 2, 1, True),
    ("t3_3x3", 4, 256, 12, 20, 256, 3, 1, 1, True),
    ("t4_3x3s2", 4, 256, 12, 20, 512, 3, 2, 1, True),
    ("t4_3x3", 4, 512, 6, 10, 512, 3, 1, 1, True),
    ("d4_0", 1, 512, 6, 20, 256, 3, 1, 1, True),
    ("d4_1", 1, 512, 12, 40, 256, 3, 1, 1, True),
    ("d3_0", 1, 256, 12, 40, 128, 3, 1, 1, True),
    ("d3_1", 1, 256, 24, 80, 128, 3, 1, 1, True),
    ("d2_0", 1, 128, 24, 80, 64, 3, 1, 1, True),
    ("d2_1", 1, 128, 48, 160, 64, 3, 1, 1, True),
    ("d1_0", 1, 64, 48, 160, 32, 3, 1, 1, True),
    ("d1_1", 1, 96, 96, 320, 32, 3, 1, 1, True),
    ("d0_0", 1, 32, 96, 320, 16, 3, 1, 1, True),
    ("d0_1", 1, 16, 192, 640, 16, 3, 1, 1, True),
    ("disp0", 1, 16, 192, 640, 1, 3, 1, 1, True),
]


def median_ms(f, runs):
    f()
    t = []
    for _ in range(runs):
        t0 = time.perf_counter()
        f()
        t.append((time.perf_counter() - t0) * 1e3)
    # The fastest run (this VM's interference only ever adds time), or the median with
    # CONV_MEDIAN set, as benches/tools/conv_shapes.rs.
    return statistics.median(t) if os.environ.get("CONV_MEDIAN") else min(t)


runs = int(sys.argv[1]) if len(sys.argv) > 1 else 20
only = sys.argv[2].split(",") if len(sys.argv) > 2 else None
tf = tb = 0.0
for label, b, c, h, w, co, k, s, p, track in SHAPES:
    if only and label not in only:
        continue
    x = torch.rand(b, c, h, w) * 2 - 1
    wt = (torch.rand(co, c, k, k) * 0.1 - 0.05).requires_grad_()
    xin = x.clone().requires_grad_(track)
    ho, wo = (h + 2 * p - k) // s + 1, (w + 2 * p - k) // s + 1
    gf = 2.0 * b * co * c * k * k * ho * wo / 1e9
    decoder = label.startswith("d")  # reflection padding (Monodepth2's Conv3x3), bias

    def conv(inp):
        if decoder:
            return F.conv2d(F.pad(inp, (p, p, p, p), mode="reflect"), wt, bias)
        return F.conv2d(inp, wt, None, s, p)

    bias = (torch.rand(co) * 0.1).requires_grad_()
    with torch.no_grad():
        fwd = median_ms(lambda: conv(x), runs)

    def step():
        conv(xin).sum().backward()

    bwd = median_ms(step, runs)
    tf += fwd
    tb += bwd
    passes = 3.0 if track else 2.0
    print(f"{label:10} fwd {fwd:7.3} ms {gf / fwd * 1e3:6.1f} GF/s | fwdbwd {bwd:7.3f} ms {passes * gf / bwd * 1e3:6.1f} GF/s")
print(f"total fwd {tf:.2f} ms fwdbwd {tb:.2f} ms")
