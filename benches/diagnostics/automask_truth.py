"""Which pixels the auto-mask gives to the warp when the geometry is the truth (issue 22):
per row band, the share of pixels whose best warped source (t-1 or t+1, warped with the
true depth and poses; out of the image = infinite, as the in-bounds mask makes it) beats
the best unwarped source, under the training loss's per-pixel error (0.85 SSIM 3x3 +
0.15 L1). Independent of the project's code: numpy and the sequence's truth files.

usage: python automask_truth.py SEQUENCE_DIR [images=rgb|clean] [frames=40]
"""
import os
import sys

import numpy as np

from lighting_truth import bilinear, png


def read_intrinsics(seq):
    k = {}
    section = None
    for line in open(os.path.join(seq, "sequence.toml")):
        line = line.strip()
        if line.startswith("["):
            section = line
        elif section == "[intrinsics]" and "=" in line:
            key, value = (s.strip() for s in line.split("=", 1))
            k[key] = float(value)
    return np.array([[k["fx"], 0, k["cx"]], [0, k["fy"], k["cy"]], [0, 0, 1.0]])


def read_poses(seq):
    poses = {}
    for line in open(os.path.join(seq, "poses.txt")):
        if line.startswith("#") or not line.strip():
            continue
        v = line.split()
        m = np.eye(4)
        m[:3, :4] = np.array([float(x) for x in v[1:13]]).reshape(3, 4)
        poses[v[0]] = m
    return poses


def pool3(a):
    p = np.pad(a, ((1, 1), (1, 1), (0, 0)), mode="reflect")
    h, w = a.shape[:2]
    return sum(p[i:i + h, j:j + w] for i in range(3) for j in range(3)) / 9.0


def photometric(x, y):
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    mx, my = pool3(x), pool3(y)
    sx, sy = pool3(x * x) - mx * mx, pool3(y * y) - my * my
    sxy = pool3(x * y) - mx * my
    ssim = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sx + sy + c2))
    dssim = np.clip((1 - ssim) / 2, 0, 1).mean(-1)
    return 0.85 * dssim + 0.15 * np.abs(x - y).mean(-1)


def main():
    seq = sys.argv[1]
    folder = sys.argv[2] if len(sys.argv) > 2 else "rgb"
    n = int(sys.argv[3]) if len(sys.argv) > 3 else 40
    k = read_intrinsics(seq)
    kinv = np.linalg.inv(k)
    poses = read_poses(seq)
    stamps = sorted(f[:-4] for f in os.listdir(os.path.join(seq, "depth")) if f.endswith(".npy"))
    inner = stamps[1:-1]
    pick = inner[:: max(1, len(inner) // n)][:n]
    bands = 8
    wins = np.zeros(bands)
    count = np.zeros(bands)
    for t in pick:
        i = stamps.index(t)
        depth = np.load(os.path.join(seq, "depth", t + ".npy")).astype(np.float64)
        h, w = depth.shape
        target = png(os.path.join(seq, folder, t + ".png"))
        gy, gx = np.mgrid[0:h, 0:w].astype(np.float64)
        rays = np.stack([gx, gy, np.ones_like(gx)], -1) @ kinv.T
        points = np.concatenate([rays * depth[..., None], np.ones((h, w, 1))], -1)
        warped, identity = [], []
        for s in (stamps[i - 1], stamps[i + 1]):
            source = png(os.path.join(seq, folder, s + ".png"))
            t_st = np.linalg.inv(poses[s]) @ poses[t]
            ps = points @ t_st.T
            uv = ps[..., :3] @ k.T
            x, y = uv[..., 0] / uv[..., 2], uv[..., 1] / uv[..., 2]
            inside = (uv[..., 2] > 0) & (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
            e = photometric(bilinear(source, x, y), target)
            warped.append(np.where(inside, e, np.inf))
            identity.append(photometric(source, target))
        win = np.minimum(*warped) < np.minimum(*identity)
        finite = depth > 0
        for b in range(bands):
            r0, r1 = b * h // bands, (b + 1) * h // bands
            wins[b] += (win & finite)[r0:r1].sum()
            count[b] += finite[r0:r1].sum()
    print(f"{seq} ({folder}, {len(pick)} frames): share of pixels where the true warp wins the auto-mask")
    for b in range(bands):
        print(f"  rows {b * h // bands:3d}-{(b + 1) * h // bands - 1:3d}: {wins[b] / max(count[b], 1):.2f}")


if __name__ == "__main__":
    main()
