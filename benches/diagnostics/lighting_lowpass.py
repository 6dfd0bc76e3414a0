#!/usr/bin/env python3
"""How much of the night's lighting change can a *smooth* C explain? A diagnostic for
issue 22 (numpy and the renderer's truth only, no allday code).

For each test triplet (centre t, next t+1) of a rendered night sequence: the clean next
frame warped into t by the true flow, J'; the true per-pixel change C* = I_t / J' (the
renderer's lighting_image); then the L1 of J' x lowpass(C*) against I_t over the valid
pixels, where lowpass averages C* over k x k blocks (k = 1: C* itself) and upsamples
bilinearly. If a block size near the lighting head's input map (the image / 32) already
loses most of C*'s gain, the head's low-resolution output is what limits it.

usage: lighting_lowpass.py <sequence folder>
"""
import pathlib
import sys

import numpy as np

from lighting_truth import bilinear, png  # the same folder: one PNG reader, one sampler


def lowpass(c, valid, k):
    """Block means of c over valid pixels (k x k blocks), upsampled bilinearly (align_corners=False)."""
    if k == 1:
        return c
    h, w = c.shape
    hb, wb = h // k, w // k
    cv = np.where(valid, c, 0.0)[: hb * k, : wb * k].reshape(hb, k, wb, k).sum(axis=(1, 3))
    n = valid[: hb * k, : wb * k].reshape(hb, k, wb, k).sum(axis=(1, 3))
    blocks = np.where(n > 0, cv / np.maximum(n, 1), 1.0)
    ys = np.clip((np.arange(h) + 0.5) / k - 0.5, 0, hb - 1)
    xs = np.clip((np.arange(w) + 0.5) / k - 0.5, 0, wb - 1)
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    y1, x1 = np.minimum(y0 + 1, hb - 1), np.minimum(x0 + 1, wb - 1)
    wy, wx = (ys - y0)[:, None], (xs - x0)[None, :]
    return ((1 - wy) * ((1 - wx) * blocks[y0][:, x0] + wx * blocks[y0][:, x1])
            + wy * ((1 - wx) * blocks[y1][:, x0] + wx * blocks[y1][:, x1]))


def main():
    root = pathlib.Path(sys.argv[1])
    triplets = [line.split() for line in (root / "splits" / "test.txt").read_text().split("\n") if line.strip()]
    sizes = [1, 2, 4, 8, 16, 32]
    sums = {k: 0.0 for k in sizes}
    ones = 0.0
    for _, t, nxt in triplets:
        target = png(root / "clean" / f"{t}.png")
        next_img = png(root / "clean" / f"{nxt}.png")
        flow = np.load(root / "flow" / f"{t}.npy")  # [H,W,2]
        c_star = np.load(root / "lighting_image" / f"{t}.npy").reshape(target.shape[:2])
        h, w = c_star.shape
        gy, gx = np.mgrid[0:h, 0:w].astype(np.float64)
        x, y = gx + flow[..., 0], gy + flow[..., 1]
        valid = (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1) & np.isfinite(c_star)
        warped = bilinear(next_img, x, y)
        l1 = lambda c: np.abs(warped * c[..., None] - target).mean(axis=2)[valid].mean()
        ones += l1(np.ones_like(c_star))
        c = np.where(valid, c_star, 1.0)
        for k in sizes:
            sums[k] += l1(lowpass(c, valid, k))
    n = len(triplets)
    print(f"{root} ({w}x{h}, {n} test pairs): L1 with C = 1 {ones / n:.5f}")
    for k in sizes:
        gap = (ones - sums[k]) / (ones - sums[1])
        print(f"  C* averaged over {k:2d}x{k:<2d} blocks ({w // k}x{h // k}): L1 {sums[k] / n:.5f}, {100 * gap:.0f} % of C*'s gain")


if __name__ == "__main__":
    main()
