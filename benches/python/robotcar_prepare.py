"""The yardstick for `cargo bench --bench robotcar_prepare`: the same preparation
and LiDAR ground-truth steps written straightforwardly with numpy, scipy, Pillow and
colour-demosaicing (the libraries the RobotCar SDK's own Python uses), on the same
synthetic recording.

    python benches/python/robotcar_prepare.py target/robotcar-bench [--images 20] [--frames 16]

Prints JSON: median seconds per prepared image (1280x960 Bayer PNG -> demosaic ->
undistort -> crop bottom 20 % -> resize) and per ground-truth frame (+/-10 s of lms_front
scans, VO poses interpolated, projected at 640x384 and full resolution, nearest per pixel).
A benchmarking aid only: nothing in the project depends on it.
"""

import argparse
import json
import os
import statistics
import time

import numpy as np
from PIL import Image
from colour_demosaicing import demosaicing_CFA_Bayer_bilinear
from scipy.ndimage import map_coordinates
from scipy.spatial.transform import Rotation, Slerp

W, H = 1280, 960


def prepare(path, lut_u, lut_v, out_w, out_h):
    raw = np.asarray(Image.open(path))
    rgb = demosaicing_CFA_Bayer_bilinear(raw, "GBRG")
    und = np.stack([map_coordinates(rgb[:, :, c], [lut_v, lut_u], order=1, mode="constant", cval=0).reshape(H, W) for c in range(3)], axis=2)
    crop = und[: int(round(H * 0.8))]
    img = Image.fromarray(np.clip(np.round(crop), 0, 255).astype(np.uint8))
    return np.asarray(img.resize((out_w, out_h), Image.BOX))


def se3(x, y, z, roll, pitch, yaw):
    r = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = [x, y, z]
    return m


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--images", type=int, default=20)
    ap.add_argument("--frames", type=int, default=16)
    args = ap.parse_args()
    root = os.path.join(args.dir, "traversal")
    lut = np.fromfile(os.path.join(args.dir, "synthetic_distortion_lut.bin"), dtype="<f8").reshape(2, -1)
    lut_u, lut_v = lut[0], lut[1]
    fx, fy, cx, cy = map(float, open(os.path.join(args.dir, "model.txt")).read().split())
    frames = [int(l.split()[0]) for l in open(os.path.join(root, "stereo.timestamps")) if l.strip()]

    result = {}
    for out_w, out_h in [(640, 384), (320, 192)]:
        times = []
        for t in frames[: args.images]:
            s = time.perf_counter()
            prepare(os.path.join(root, "stereo/left", f"{t}.png"), lut_u, lut_v, out_w, out_h)
            times.append(time.perf_counter() - s)
        result[f"prepare_1280x960_to_{out_w}x{out_h}_s"] = statistics.median(times)

    # Poses: VO chained once; scans get linearly interpolated translation and slerped rotation.
    vo = np.loadtxt(os.path.join(root, "vo/vo.csv"), delimiter=",", skiprows=1)
    times_vo = [int(vo[0, 1])] + [int(s) for s in vo[:, 0]]
    poses = [np.eye(4)]
    for row in vo:
        poses.append(poses[-1] @ se3(*row[2:8]))
    poses = np.array(poses)
    slerp = Slerp(np.array(times_vo, dtype=np.float64), Rotation.from_matrix(poses[:, :3, :3]))
    scan_times = np.array([int(l.split()[0]) for l in open(os.path.join(root, "lms_front.timestamps")) if l.strip()])
    e_laser = se3(1.7589, 0.2268, 1.0411, -0.0437, -1.4572, 0.0356)
    c_img = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 0], [0, 0, 0, 1]], dtype=np.float64)

    def pose_at(t):
        m = np.eye(4)
        m[:3, :3] = slerp([float(t)]).as_matrix()[0]
        m[:3, 3] = [np.interp(t, times_vo, poses[:, k, 3]) for k in range(3)]
        return m

    def rasterise(pts, k, w, h):
        z = pts[2]
        keep = z > 0
        u = k[0] * pts[0, keep] / z[keep] + k[2]
        v = k[1] * pts[1, keep] / z[keep] + k[3]
        z = z[keep]
        inside = (u >= -0.5) & (u < w - 0.5) & (v >= -0.5) & (v < h - 0.5)
        col = np.floor(u[inside] + 0.5).astype(np.int64)
        row = np.floor(v[inside] + 0.5).astype(np.int64)
        depth = np.full(h * w, np.inf)
        np.minimum.at(depth, row * w + col, z[inside])
        depth[~np.isfinite(depth)] = 0
        return depth.reshape(h, w).astype(np.float32)

    crop_h = int(round(H * 0.8))
    net_k = (fx * 640 / W, fy * 384 / crop_h, (cx + 0.5) * 640 / W - 0.5, (cy + 0.5) * 384 / crop_h - 0.5)
    times = []
    for t0 in frames[100 : 100 + args.frames]:
        s = time.perf_counter()
        inv0 = np.linalg.inv(pose_at(t0))
        window = scan_times[(scan_times >= t0 - 10_000_000) & (scan_times <= t0 + 10_000_000)]
        window = window[(window >= times_vo[0]) & (window <= times_vo[-1])]
        clouds = []
        for t in window:
            scan = np.fromfile(os.path.join(root, "lms_front", f"{t}.bin"), dtype="<f8").reshape(-1, 3)
            p = np.vstack([scan[:, 0], scan[:, 1], np.zeros(len(scan)), np.ones(len(scan))])
            clouds.append(c_img @ inv0 @ pose_at(t) @ e_laser @ p)
        pts = np.hstack(clouds)
        rasterise(pts, net_k, 640, 384)
        rasterise(pts, (fx, fy, cx, cy), W, crop_h)
        times.append(time.perf_counter() - s)
    result["lidar_ground_truth_per_frame_s"] = statistics.median(times)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
