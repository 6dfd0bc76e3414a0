"""What the photometric loss sees with the renderer's truth (issue 22): L1 between frame t
and frame t+1 unwarped, warped to t with the true flow, and warped then multiplied by the
true lighting change C*_img. Independent of the project's code: numpy and the sequence's
own truth files (docs/synth.md, "Ground truth"). Pixels: where C*_img is defined and the
warp stays inside the image.

usage: python lighting_truth.py SEQUENCE_DIR [frames=50]
  SEQUENCE_DIR holds rgb/, clean/, flow/, lighting_image/ (one condition of a rendered street)
"""
import os
import sys

import numpy as np
from PIL import Image


def png(path):
    a = np.asarray(Image.open(path)).astype(np.float64)
    return a / (65535.0 if a.max() > 255 else 255.0)


def bilinear(img, x, y):
    h, w = img.shape[:2]
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    x0, y0 = np.clip(x0, 0, w - 2), np.clip(y0, 0, h - 2)
    return ((1 - fx) * (1 - fy) * img[y0, x0] + fx * (1 - fy) * img[y0, x0 + 1]
            + (1 - fx) * fy * img[y0 + 1, x0] + fx * fy * img[y0 + 1, x0 + 1])


def main():
    seq = sys.argv[1]
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 50
    stamps = sorted(f[:-4] for f in os.listdir(os.path.join(seq, "flow")) if f.endswith(".npy"))
    pick = stamps[: len(stamps) - 1][:: max(1, (len(stamps) - 1) // n)][:n]
    regions = {"all": None, "bottom quarter": 0.75}
    sums = {(k, r): [0.0, 0] for k in ("clean", "noisy") for r in regions}
    cstar = []
    for t in pick:
        nxt = stamps[stamps.index(t) + 1]
        flow = np.load(os.path.join(seq, "flow", t + ".npy"))
        c = np.load(os.path.join(seq, "lighting_image", t + ".npy"))
        h, w = c.shape
        gy, gx = np.mgrid[0:h, 0:w].astype(np.float64)
        x, y = gx + flow[..., 0], gy + flow[..., 1]
        valid = np.isfinite(c) & (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
        cstar.append(c[valid])
        for kind, folder in (("clean", "clean"), ("noisy", "rgb")):
            it, inext = png(os.path.join(seq, folder, t + ".png")), png(os.path.join(seq, folder, nxt + ".png"))
            warped = bilinear(inext, x, y)
            errs = [np.abs(inext - it).mean(-1), np.abs(warped - it).mean(-1),
                    np.abs(warped * np.nan_to_num(c, nan=1.0)[..., None] - it).mean(-1)]
            for r, top in regions.items():
                m = valid.copy()
                if top is not None:
                    m[: int(top * h)] = False
                s = sums[(kind, r)]
                if not isinstance(s[0], list):
                    s[0] = [0.0, 0.0, 0.0]
                for i, e in enumerate(errs):
                    s[0][i] += e[m].sum()
                s[1] += m.sum()
    c = np.concatenate(cstar)
    print(f"{seq}: {len(pick)} frames; C*_img on valid pixels: median {np.median(c):.3f}, "
          f"5-95 % {np.percentile(c, 5):.3f}-{np.percentile(c, 95):.3f}, std {c.std():.3f}")
    print("| images | pixels | unwarped | true warp | true warp x C* |")
    print("|---|---|---:|---:|---:|")
    for (kind, r), (s, count) in sums.items():
        u, wv, wc = (v / max(count, 1) for v in s)
        print(f"| {kind} | {r} | {u:.4f} | {wv:.4f} | {wc:.4f} |")


if __name__ == "__main__":
    main()
