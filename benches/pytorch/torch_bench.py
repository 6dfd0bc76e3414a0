#!/usr/bin/env python3
"""Monodepth2-style CPU benchmark in PyTorch (own scratch code).

A copy of the project's shared yardstick, extended for the shapes and work of
benches/nets.rs: DepthNet inference at B=4 320x96, and DepthNet + MotionNet (target-first
pair, pose head, both sources) forward + backward at B=4 320x96; and the Monodepth2 training
step at B=4 320x192 and 128x64 for benches/training_step.rs. A benchmarking aid only.

DepthNet = torchvision resnet18 encoder (weights=None) + Monodepth2 depth decoder.
PoseNet  = resnet18 with 6-channel input + Monodepth2 pose decoder.
Loss     = Monodepth2 photometric loss (SSIM+L1, min over sources, automasking,
           edge-aware smoothness 1e-3, 4 scales upsampled to full res).

Usage: python torch_bench.py [--quick] [--only name,name] [--out results.json]
"""
import argparse
import json
import math
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import torchvision

torch.set_num_threads(2)
torch.manual_seed(0)


# --------------------------------------------------------------------------- #
# Networks
# --------------------------------------------------------------------------- #
class ResnetEncoder(nn.Module):
    """resnet18 encoder returning the 5 Monodepth2 feature maps."""

    def __init__(self, num_input_images=1):
        super().__init__()
        self.num_ch_enc = np.array([64, 64, 128, 256, 512])
        enc = torchvision.models.resnet18(weights=None)
        if num_input_images > 1:
            enc.conv1 = nn.Conv2d(3 * num_input_images, 64, kernel_size=7, stride=2,
                                  padding=3, bias=False)
            nn.init.kaiming_normal_(enc.conv1.weight, mode="fan_out", nonlinearity="relu")
        del enc.fc
        self.encoder = enc

    def forward(self, x):
        e = self.encoder
        x = (x - 0.45) / 0.225
        f = []
        x = e.relu(e.bn1(e.conv1(x)))
        f.append(x)
        f.append(e.layer1(e.maxpool(f[-1])))
        f.append(e.layer2(f[-1]))
        f.append(e.layer3(f[-1]))
        f.append(e.layer4(f[-1]))
        return f


class Conv3x3(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1)
        self.conv = nn.Conv2d(cin, cout, 3)

    def forward(self, x):
        return self.conv(self.pad(x))


class ConvBlock(nn.Module):
    def __init__(self, cin, cout):
        super().__init__()
        self.conv = Conv3x3(cin, cout)
        self.nonlin = nn.ELU(inplace=True)

    def forward(self, x):
        return self.nonlin(self.conv(x))


class DepthDecoder(nn.Module):
    def __init__(self, num_ch_enc, scales=range(4)):
        super().__init__()
        self.scales = list(scales)
        self.num_ch_enc = num_ch_enc
        self.num_ch_dec = np.array([16, 32, 64, 128, 256])
        self.upconv0 = nn.ModuleList()
        self.upconv1 = nn.ModuleList()
        for i in range(5):  # index i == level i
            cin = self.num_ch_enc[-1] if i == 4 else self.num_ch_dec[i + 1]
            self.upconv0.append(ConvBlock(int(cin), int(self.num_ch_dec[i])))
            cin = self.num_ch_dec[i] + (self.num_ch_enc[i - 1] if i > 0 else 0)
            self.upconv1.append(ConvBlock(int(cin), int(self.num_ch_dec[i])))
        self.dispconv = nn.ModuleList([Conv3x3(int(self.num_ch_dec[s]), 1) for s in range(4)])
        self.sigmoid = nn.Sigmoid()

    def forward(self, feats):
        out = {}
        x = feats[-1]
        for i in range(4, -1, -1):
            x = self.upconv0[i](x)
            x = [F.interpolate(x, scale_factor=2, mode="nearest")]
            if i > 0:
                x += [feats[i - 1]]
            x = torch.cat(x, 1)
            x = self.upconv1[i](x)
            if i in self.scales:
                out[("disp", i)] = self.sigmoid(self.dispconv[i](x))
        return out


class PoseDecoder(nn.Module):
    """Monodepth2 PoseDecoder(num_ch_enc, num_input_features=1, num_frames_to_predict_for=2)."""

    def __init__(self, num_ch_enc, num_frames_to_predict_for=2):
        super().__init__()
        self.nf = num_frames_to_predict_for
        self.squeeze = nn.Conv2d(int(num_ch_enc[-1]), 256, 1)
        self.pose0 = nn.Conv2d(256, 256, 3, 1, 1)
        self.pose1 = nn.Conv2d(256, 256, 3, 1, 1)
        self.pose2 = nn.Conv2d(256, 6 * self.nf, 1)
        self.relu = nn.ReLU()

    def forward(self, feats):
        x = self.relu(self.squeeze(feats[-1]))
        x = self.relu(self.pose0(x))
        x = self.relu(self.pose1(x))
        x = self.pose2(x)
        x = x.mean(3).mean(2)
        x = 0.01 * x.view(-1, self.nf, 1, 6)
        return x[..., :3], x[..., 3:]


# --------------------------------------------------------------------------- #
# Geometry / loss (Monodepth2 layers.py, re-written)
# --------------------------------------------------------------------------- #
def disp_to_depth(disp, min_depth=0.1, max_depth=100.0):
    min_disp, max_disp = 1 / max_depth, 1 / min_depth
    scaled = min_disp + (max_disp - min_disp) * disp
    return scaled, 1 / scaled


def rot_from_axisangle(vec):
    angle = torch.norm(vec, 2, 2, True)
    axis = vec / (angle + 1e-7)
    ca, sa = torch.cos(angle), torch.sin(angle)
    C = 1 - ca
    x, y, z = axis[..., 0].unsqueeze(1), axis[..., 1].unsqueeze(1), axis[..., 2].unsqueeze(1)
    xs, ys, zs = x * sa, y * sa, z * sa
    xC, yC, zC = x * C, y * C, z * C
    xyC, yzC, zxC = x * yC, y * zC, z * xC
    rot = torch.zeros((vec.shape[0], 4, 4), device=vec.device)
    rot[:, 0, 0] = torch.squeeze(x * xC + ca)
    rot[:, 0, 1] = torch.squeeze(xyC - zs)
    rot[:, 0, 2] = torch.squeeze(zxC + ys)
    rot[:, 1, 0] = torch.squeeze(xyC + zs)
    rot[:, 1, 1] = torch.squeeze(y * yC + ca)
    rot[:, 1, 2] = torch.squeeze(yzC - xs)
    rot[:, 2, 0] = torch.squeeze(zxC - ys)
    rot[:, 2, 1] = torch.squeeze(yzC + xs)
    rot[:, 2, 2] = torch.squeeze(z * zC + ca)
    rot[:, 3, 3] = 1
    return rot


def get_translation_matrix(t):
    T = torch.zeros(t.shape[0], 4, 4, device=t.device)
    t = t.contiguous().view(-1, 3, 1)
    T[:, 0, 0] = 1
    T[:, 1, 1] = 1
    T[:, 2, 2] = 1
    T[:, 3, 3] = 1
    T[:, :3, 3, None] = t
    return T


def transformation_from_parameters(axisangle, translation, invert=False):
    R = rot_from_axisangle(axisangle)
    t = translation.clone()
    if invert:
        R = R.transpose(1, 2)
        t = t * -1
    T = get_translation_matrix(t)
    return torch.matmul(R, T) if invert else torch.matmul(T, R)


class BackprojectDepth(nn.Module):
    def __init__(self, b, h, w):
        super().__init__()
        self.b, self.h, self.w = b, h, w
        ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32),
                                torch.arange(w, dtype=torch.float32), indexing="ij")
        self.register_buffer("ones", torch.ones(b, 1, h * w))
        pix = torch.stack([xs.reshape(-1), ys.reshape(-1)], 0).unsqueeze(0).repeat(b, 1, 1)
        self.register_buffer("pix_coords", torch.cat([pix, self.ones], 1))

    def forward(self, depth, inv_K):
        cam = torch.matmul(inv_K[:, :3, :3], self.pix_coords)
        cam = depth.view(self.b, 1, -1) * cam
        return torch.cat([cam, self.ones], 1)


class Project3D(nn.Module):
    def __init__(self, b, h, w, eps=1e-7):
        super().__init__()
        self.b, self.h, self.w, self.eps = b, h, w, eps

    def forward(self, points, K, T):
        P = torch.matmul(K, T)[:, :3, :]
        cam = torch.matmul(P, points)
        pix = cam[:, :2, :] / (cam[:, 2, :].unsqueeze(1) + self.eps)
        pix = pix.view(self.b, 2, self.h, self.w).permute(0, 2, 3, 1)
        # Monodepth2 normalisation: x / (W-1), y / (H-1), then to [-1, 1]
        pix = pix / torch.tensor([self.w - 1, self.h - 1], dtype=pix.dtype)
        return (pix - 0.5) * 2


class SSIM(nn.Module):
    def __init__(self):
        super().__init__()
        self.pool = nn.AvgPool2d(3, 1)
        self.refl = nn.ReflectionPad2d(1)
        self.C1 = 0.01 ** 2
        self.C2 = 0.03 ** 2

    def forward(self, x, y):
        x = self.refl(x)
        y = self.refl(y)
        mu_x = self.pool(x)
        mu_y = self.pool(y)
        sigma_x = self.pool(x ** 2) - mu_x ** 2
        sigma_y = self.pool(y ** 2) - mu_y ** 2
        sigma_xy = self.pool(x * y) - mu_x * mu_y
        n = (2 * mu_x * mu_y + self.C1) * (2 * sigma_xy + self.C2)
        d = (mu_x ** 2 + mu_y ** 2 + self.C1) * (sigma_x + sigma_y + self.C2)
        return torch.clamp((1 - n / d) / 2, 0, 1)


def get_smooth_loss(disp, img):
    gdx = torch.abs(disp[:, :, :, :-1] - disp[:, :, :, 1:])
    gdy = torch.abs(disp[:, :, :-1, :] - disp[:, :, 1:, :])
    gix = torch.mean(torch.abs(img[:, :, :, :-1] - img[:, :, :, 1:]), 1, keepdim=True)
    giy = torch.mean(torch.abs(img[:, :, :-1, :] - img[:, :, 1:, :]), 1, keepdim=True)
    gdx = gdx * torch.exp(-gix)
    gdy = gdy * torch.exp(-giy)
    return gdx.mean() + gdy.mean()


# Monodepth2 used F.grid_sample with its default of PyTorch 0.4 (corner-aligned);
# its /(W-1) normalisation matches align_corners=True. Timing does not depend on it.
ALIGN_CORNERS = True


class Monodepth2(nn.Module):
    def __init__(self, b, h, w, scales=(0, 1, 2, 3)):
        super().__init__()
        self.b, self.h, self.w = b, h, w
        self.scales = list(scales)
        self.depth_enc = ResnetEncoder(1)
        self.depth_dec = DepthDecoder(self.depth_enc.num_ch_enc, self.scales)
        self.pose_enc = ResnetEncoder(2)
        self.pose_dec = PoseDecoder(self.pose_enc.num_ch_enc, 2)
        self.ssim = SSIM()
        self.backproject = BackprojectDepth(b, h, w)
        self.project = Project3D(b, h, w)
        K = torch.tensor([[0.58, 0, 0.5, 0], [0, 1.92, 0.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
                         dtype=torch.float32)
        K[0, :] *= w
        K[1, :] *= h
        self.register_buffer("K", K.unsqueeze(0).repeat(b, 1, 1))
        self.register_buffer("inv_K", torch.linalg.pinv(K).unsqueeze(0).repeat(b, 1, 1))

    def reproj(self, pred, target):
        l1 = (target - pred).abs().mean(1, True)
        s = self.ssim(pred, target).mean(1, True)
        return 0.85 * s + 0.15 * l1

    def loss(self, colors, inputs=None):
        """colors: dict frame_id -> list of images per scale (scale 0 = full res), the loss
        images; inputs: the networks' (colour-jittered) frames by id, default the same."""
        inputs = inputs if inputs is not None else {f: c[0] for f, c in colors.items()}
        feats = self.depth_enc(inputs[0])
        outputs = self.depth_dec(feats)
        poses = {}
        for f in (-1, 1):
            pin = [inputs[f], inputs[0]] if f < 0 else [inputs[0], inputs[f]]
            aa, tr = self.pose_dec(self.pose_enc(torch.cat(pin, 1)))
            poses[f] = transformation_from_parameters(aa[:, 0], tr[:, 0], invert=(f < 0))
        target = colors[0][0]
        total = 0
        for s in self.scales:
            disp = outputs[("disp", s)]
            disp_up = F.interpolate(disp, [self.h, self.w], mode="bilinear", align_corners=False)
            _, depth = disp_to_depth(disp_up)
            cam = self.backproject(depth, self.inv_K)
            rep, ident = [], []
            for f in (-1, 1):
                pix = self.project(cam, self.K, poses[f])
                warped = F.grid_sample(colors[f][0], pix, mode="bilinear",
                                       padding_mode="border", align_corners=ALIGN_CORNERS)
                rep.append(self.reproj(warped, target))
                ident.append(self.reproj(colors[f][0], target))
            rep = torch.cat(rep, 1)
            ident = torch.cat(ident, 1)
            ident = ident + torch.randn(ident.shape) * 0.00001
            combined = torch.cat([ident, rep], 1)
            to_opt, _ = torch.min(combined, 1)
            loss = to_opt.mean()
            mean_disp = disp.mean(2, True).mean(3, True)
            norm_disp = disp / (mean_disp + 1e-7)
            loss = loss + 1e-3 * get_smooth_loss(norm_disp, colors[0][s]) / (2 ** s)
            total = total + loss
        return total / len(self.scales)


# --------------------------------------------------------------------------- #
# Timing helpers
# --------------------------------------------------------------------------- #
def bench(fn, warmup=3, runs=10, min_time=0.0):
    for _ in range(warmup):
        fn()
    ts = []
    t_start = time.perf_counter()
    while len(ts) < runs or (time.perf_counter() - t_start) < min_time:
        t0 = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t0) * 1e3)
    ts.sort()
    return {"median_ms": statistics.median(ts), "min_ms": ts[0], "max_ms": ts[-1],
            "runs": len(ts)}


def resnet18_conv_macs(h, w, cin=3):
    """Analytic conv MACs of the resnet18 encoder up to layer4 (no fc)."""
    def out(s, k, st, p):
        return (s + 2 * p - k) // st + 1
    macs = 0
    H, W = out(h, 7, 2, 3), out(w, 7, 2, 3)
    macs += cin * 64 * 49 * H * W
    H, W = out(H, 3, 2, 1), out(W, 3, 2, 1)  # maxpool
    c = 64
    for cout, stride in ((64, 1), (128, 2), (256, 2), (512, 2)):
        for blk in range(2):
            st = stride if blk == 0 else 1
            Ho, Wo = out(H, 3, st, 1), out(W, 3, st, 1)
            macs += c * cout * 9 * Ho * Wo
            macs += cout * cout * 9 * Ho * Wo
            if st != 1 or c != cout:
                macs += c * cout * Ho * Wo
            H, W, c = Ho, Wo, cout
    return macs


def training_setup(b, h, w):
    """Monodepth2 in train mode, its Adam (lr 1e-4) and random frames: one training step's inputs."""
    model = Monodepth2(b, h, w).train()
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-4)
    return model, opt, make_colors(b, h, w)


def make_colors(b, h, w):
    colors = {}
    for f in (-1, 0, 1):
        full = torch.rand(b, 3, h, w)
        colors[f] = [full] + [F.interpolate(full, [h // 2 ** s, w // 2 ** s], mode="area")
                              for s in range(1, 4)]
    return colors


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=None)
    ap.add_argument("--only", default="")
    ap.add_argument("--runs", type=int, default=10)
    args = ap.parse_args()
    only = set(x for x in args.only.split(",") if x)
    R = args.runs
    res = {"torch": torch.__version__, "torchvision": torchvision.__version__,
           "threads": torch.get_num_threads(), "results": {}}

    def rec(name, shape, r, gflop=None):
        r["shape"] = shape
        if gflop is not None:
            r["gflop"] = gflop
            r["gflops_per_s"] = gflop / (r["median_ms"] / 1e3)
        res["results"][name] = r
        print(f"{name:32s} {shape:28s} median {r['median_ms']:9.2f} ms  "
              f"(min {r['min_ms']:.2f}, max {r['max_ms']:.2f}, n={r['runs']})"
              + (f"  {r['gflops_per_s']:.1f} GFLOP/s" if gflop else ""), flush=True)

    def want(n):
        return not only or n in only

    # ---- micro: conv2d 3x3 64->64 on [4,64,48,160]
    if want("conv3x3_fwd") or want("conv3x3_fwdbwd"):
        x = torch.randn(4, 64, 48, 160)
        wt = torch.randn(64, 64, 3, 3) * 0.05
        gf = 2 * 64 * 64 * 9 * 48 * 160 * 4 / 1e9
        with torch.no_grad():
            rec("conv3x3_fwd", "[4,64,48,160] 64->64", bench(lambda: F.conv2d(x, wt, padding=1), 5, max(R, 20)), gf)
        xg = x.clone().requires_grad_(True)
        wg = wt.clone().requires_grad_(True)

        def cfb():
            y = F.conv2d(xg, wg, padding=1)
            y.sum().backward()
            xg.grad = None
            wg.grad = None
        rec("conv3x3_fwdbwd", "[4,64,48,160] 64->64", bench(cfb, 5, max(R, 20)), 3 * gf)

    # ---- plain GEMM with the im2col shape of the conv above
    if want("gemm_im2col_equiv"):
        a = torch.randn(64, 576)
        bm = torch.randn(576, 4 * 48 * 160)
        gf = 2 * 64 * 576 * 4 * 48 * 160 / 1e9
        rec("gemm_im2col_equiv", "[64,576]x[576,30720]", bench(lambda: a @ bm, 3, max(R, 20)), gf)

    # ---- micro: grid_sample fwd+bwd (grad wrt grid, as in training; image is data)
    if want("grid_sample_fwdbwd"):
        img = torch.rand(4, 3, 96, 320)
        grid = (torch.rand(4, 96, 320, 2) * 2.2 - 1.1).requires_grad_(True)

        def gs():
            y = F.grid_sample(img, grid, mode="bilinear", padding_mode="border",
                              align_corners=ALIGN_CORNERS)
            y.sum().backward()
            grid.grad = None
        rec("grid_sample_fwdbwd", "img[4,3,96,320] grid[4,96,320,2]", bench(gs, 5, max(R, 20)))

        def gs_f():
            with torch.no_grad():
                F.grid_sample(img, grid, mode="bilinear", padding_mode="border",
                              align_corners=ALIGN_CORNERS)
        rec("grid_sample_fwd", "img[4,3,96,320] grid[4,96,320,2]", bench(gs_f, 5, max(R, 20)))

    # ---- micro: SSIM fwd+bwd
    if want("ssim_fwdbwd"):
        ssim = SSIM()
        a = torch.rand(4, 3, 96, 320, requires_grad=True)
        bimg = torch.rand(4, 3, 96, 320)

        def sf():
            ssim(a, bimg).mean().backward()
            a.grad = None
        rec("ssim_fwdbwd", "[4,3,96,320]", bench(sf, 5, max(R, 20)))

    # ---- encoder forward / fwd+bwd (resnet18, as in the candle crate)
    for (b, h, w, mode) in ((1, 192, 640, "fwd"), (4, 96, 320, "fwd"), (4, 96, 320, "fwdbwd")):
        name = f"enc_{mode}_b{b}_{w}x{h}"
        if not want(name):
            continue
        enc = ResnetEncoder(1)
        x = torch.rand(b, 3, h, w)
        gf = 2 * resnet18_conv_macs(h, w) * b / 1e9
        if mode == "fwd":
            enc.eval()
            with torch.no_grad():
                rec(name, f"[{b},3,{h},{w}] eval BN", bench(lambda: enc(x), 3, R), gf)
        else:
            enc.train()

            def efb():
                f = enc(x)
                f[-1].sum().backward()
                enc.zero_grad(set_to_none=True)
            rec(name, f"[{b},3,{h},{w}] train BN", bench(efb, 3, R), 3 * gf)

    # ---- (a) DepthNet inference
    for (b, h, w) in ((1, 192, 640), (1, 96, 320), (4, 96, 320)):
        name = f"depthnet_infer_b{b}_{w}x{h}"
        if not want(name):
            continue
        enc = ResnetEncoder(1).eval()
        dec = DepthDecoder(enc.num_ch_enc).eval()
        x = torch.rand(b, 3, h, w)
        with torch.no_grad():
            rec(name, f"[{b},3,{h},{w}]", bench(lambda: dec(enc(x)), 3, R))

    # ---- (a') DepthNet + MotionNet (pose head) forward + backward, as benches/nets.rs
    name = "depth_motion_fwdbwd_b4_320x96"
    if want(name):
        b, h, w = 4, 96, 320
        denc, ddec = ResnetEncoder(1).train(), None
        ddec = DepthDecoder(denc.num_ch_enc).train()
        menc = ResnetEncoder(2).train()
        mdec = PoseDecoder(menc.num_ch_enc, 1).train()
        frames = [torch.rand(b, 3, h, w) for _ in range(3)]

        def dm_step():
            out = ddec(denc(frames[1]))
            loss = sum(out[("disp", s)].mean() for s in range(4))
            for src in (frames[0], frames[2]):
                aa, tr = mdec(menc(torch.cat([frames[1], src], 1)))
                loss = loss + aa.sum() + tr.sum()
            loss.backward()
            for m in (denc, ddec, menc, mdec):
                m.zero_grad(set_to_none=True)
        rec(name, f"B={b} {w}x{h} depth+motion fwd+bwd", bench(dm_step, 2, R))

    # ---- (b) full training step
    # Extended for benches/training_step.rs: 320x192 and the quick-start's 128x64, batch 4.
    for (b, h, w, runs) in ((4, 96, 320, R), (1, 192, 640, R), (4, 192, 320, R), (4, 64, 128, R)):
        name = f"train_step_b{b}_{w}x{h}"
        if not want(name):
            continue
        model, opt, colors = training_setup(b, h, w)

        def step():
            loss = model.loss(colors)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            return loss
        rec(name, f"B={b} {w}x{h} depth+pose+loss+Adam", bench(step, 2, runs))

    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1)


if __name__ == "__main__":
    main()
