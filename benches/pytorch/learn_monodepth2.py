#!/usr/bin/env python3
"""Learning-parity yardstick (issue 22): Monodepth2 in PyTorch trained from scratch on
allday's synthetic sequences, evaluated at given step counts with allday's protocol.

The networks and the loss are torch_bench.py's (Monodepth2's ResNet-18 depth and pose
networks, SSIM + L1, minimum reprojection, auto-masking, edge-aware smoothness 1e-3,
4 scales at full resolution, border padding). Training as Monodepth2 does it: Adam
(lr 1e-4, betas 0.9/0.999 — Monodepth2's defaults; allday's preset uses 0.99), batch 4,
samples in a seeded random order per epoch, colour jitter (brightness/contrast/
saturation 0.2, hue 0.1, p = 0.5) on the networks' inputs only, horizontal flip p = 0.5.
Evaluation: the test split's centre frames, depth from scale 0, Abs Rel with ground truth
in (1e-3, 50] m, per-image median scaling, prediction clamped to [1e-3, 100] m; constant
depth beside it; and the pose's ATE (Zhou et al.'s 5-frame snippets, as allday eval) over
the test triplets' (centre, next) pairs, which follow one another. A yardstick only, never in the project's run path.

Usage: python learn_monodepth2.py --data runs/parity/data --steps 150,300,450 --seed 0 --out r.json
"""
import argparse
import json
import os
import sys
import time
import tomllib

import numpy as np
import torch
import torch.nn.functional as F
import torchvision.transforms.functional as TF
from PIL import Image

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import torch_bench as tb  # noqa: E402


def sequences(root):
    return sorted(os.path.join(root, d) for d in os.listdir(root) if os.path.isfile(os.path.join(root, d, "sequence.toml")))


def read_split(seq, name):
    with open(os.path.join(seq, "splits", name)) as f:
        return [line.split() for line in f if line.strip()]


def image(seq, ts):
    a = np.asarray(Image.open(os.path.join(seq, "rgb", f"{ts}.png")).convert("RGB"), dtype=np.float32) / 255.0
    return torch.from_numpy(a).permute(2, 0, 1)


def intrinsics(seq):
    with open(os.path.join(seq, "sequence.toml"), "rb") as f:
        k = tomllib.load(f)["intrinsics"]
    return k


def abs_rel(gt, pred):
    valid = (gt > 1e-3) & (gt <= 50.0)
    g, p = gt[valid].astype(np.float64), pred[valid].astype(np.float64)
    p = np.clip(p * np.median(g) / np.median(p), 1e-3, 100.0)
    return float(np.mean(np.abs(g - p) / g))


def world_from_camera(seq):
    """poses.txt: timestamp, then the 3x4 world-from-camera matrix row-major."""
    poses = {}
    with open(os.path.join(seq, "poses.txt")) as f:
        for line in f:
            if line.strip() and not line.startswith("#"):
                v = line.split()
                m = np.eye(4)
                m[:3, :] = np.array([float(x) for x in v[1:13]]).reshape(3, 4)
                poses[v[0]] = m
    return poses


def snippet_ate(gt, pred):
    """Zhou et al.'s t_ate of one snippet of motions T_{k<-k+1} (as allday-eval's trajectory.rs)."""
    def accumulate(ms):
        p, out = np.eye(4), [np.eye(4)]
        for m in ms:
            p = p @ m
            out.append(p)
        return np.array([q[:3, 3] for q in out])
    g, p = accumulate(gt), accumulate(pred)
    p = p + (g[0] - p[0])
    pp = float((p * p).sum())
    s = float((g * p).sum()) / pp if pp > 0 else 1.0
    return float(np.sqrt(((s * p - g) ** 2).sum())) / len(g)


def evaluate(model, test, motion_tests=None):
    model.eval()
    out = {}
    with torch.no_grad():
        for cond, frames in test.items():
            errs, const = [], []
            for img, gt in frames:
                disp = model.depth_dec(model.depth_enc(img[None]))[("disp", 0)]
                _, depth = tb.disp_to_depth(disp)
                errs.append(abs_rel(gt, depth[0, 0].numpy()))
                const.append(abs_rel(gt, np.ones_like(gt)))
            out[cond] = {"abs_rel": float(np.mean(errs)), "constant": float(np.mean(const)), "frames": len(frames)}
        # ATE over runs of consecutive test pairs (target, next), snippets of 5 frames.
        for cond, pairs in (motion_tests or {}).items():
            pred, gt, ates = [], [], []
            for target, nxt, truth in pairs:
                aa, tr = model.pose_dec(model.pose_enc(torch.cat([target[None], nxt[None]], 1)))
                t_next_from_target = tb.transformation_from_parameters(aa[:, 0], tr[:, 0])[0].double().numpy()
                pred.append(np.linalg.inv(t_next_from_target))
                gt.append(truth)
            for s in range(len(pairs) - 3):
                ates.append(snippet_ate(gt[s:s + 4], pred[s:s + 4]))
            out[cond]["ate_t"] = float(np.mean(ates)) if ates else None
    model.train()
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--steps", default="150,300,450")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    rng = np.random.default_rng(a.seed)
    seqs = sequences(a.data)
    if not seqs:
        sys.exit(f"{a.data}: no sequence (sequence.toml) below it")
    k = intrinsics(seqs[0])
    h, w = k["height"], k["width"]
    train, test, motion_tests = [], {}, {}
    for seq in seqs:
        with open(os.path.join(seq, "sequence.toml"), "rb") as f:
            cond = tomllib.load(f)["condition"]
        train += [[image(seq, ts) for ts in tri] for tri in read_split(seq, "train_stride_1.txt")]
        test[cond] = [(image(seq, tri[1]), np.load(os.path.join(seq, "depth", f"{tri[1]}.npy")).astype(np.float32))
                      for tri in read_split(seq, "test.txt")]
        poses = world_from_camera(seq)
        triplets = read_split(seq, "test.txt")
        # Consecutive test triplets: (target, next, T_{target<-next} from the truth).
        motion_tests[cond] = [(image(seq, tri[1]), image(seq, tri[2]), np.linalg.inv(poses[tri[1]]) @ poses[tri[2]])
                              for tri in triplets]
    model = tb.Monodepth2(a.batch, h, w)
    kk = torch.tensor([[k["fx"], 0, k["cx"], 0], [0, k["fy"], k["cy"], 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=torch.float32)
    model.K.copy_(kk.unsqueeze(0).repeat(a.batch, 1, 1))
    model.inv_K.copy_(torch.linalg.inv(kk).unsqueeze(0).repeat(a.batch, 1, 1))
    model.train()
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    checkpoints = sorted(int(s) for s in a.steps.split(","))
    results, order, step, t0 = [], [], 0, time.time()
    while step < checkpoints[-1]:
        if len(order) < a.batch:
            order = list(rng.permutation(len(train)))
        idx, order = order[: a.batch], order[a.batch:]
        colors, inputs = {}, {}
        flips = rng.random(a.batch) < 0.5
        jitter = rng.random(a.batch) < 0.5
        params = [(rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.2), rng.uniform(0.8, 1.2), rng.uniform(-0.1, 0.1))
                  for _ in range(a.batch)]
        for fi, f in enumerate((-1, 0, 1)):
            raw, aug = [], []
            for b, i in enumerate(idx):
                x = train[i][fi]
                if flips[b]:
                    x = torch.flip(x, [2])
                raw.append(x)
                if jitter[b]:
                    br, co, sa, hu = params[b]
                    x = TF.adjust_hue(TF.adjust_saturation(TF.adjust_contrast(TF.adjust_brightness(x, br), co), sa), hu)
                aug.append(x)
            full = torch.stack(raw)
            colors[f] = [full] + [F.interpolate(full, [h // 2 ** s, w // 2 ** s], mode="area") for s in range(1, 4)]
            inputs[f] = torch.stack(aug)
        loss = model.loss(colors, inputs)
        opt.zero_grad()
        loss.backward()
        opt.step()
        step += 1
        if step in checkpoints:
            r = {"step": step, "train_s": time.time() - t0, "loss": float(loss), **evaluate(model, test, motion_tests)}
            print(json.dumps(r), flush=True)
            results.append(r)
    with open(a.out, "w") as f:
        json.dump({"seed": a.seed, "data": a.data, "results": results}, f, indent=1)


if __name__ == "__main__":
    torch.set_num_threads(2)
    main()
