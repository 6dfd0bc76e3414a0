#!/usr/bin/env python3
"""Reference values of one Monodepth2 training step (issue 22: does our baseline compute
Monodepth2's loss and gradients, composed end to end?), written as the fixture of
tests/monodepth2_step.rs.

The networks and the loss are torch_bench.py's re-written Monodepth2 (ResNet-18 depth
encoder + decoder, 2-frame ResNet-18 pose encoder + decoder; SSIM + L1, minimum
reprojection with auto-masking, edge-aware smoothness 1e-3 on the mean-normalised
disparity / 2^s, 4 scales upsampled to full resolution, border padding, no in-bounds
mask), in float64, with batch norm in evaluation mode (the fill rule's running
statistics). In training mode batch norm over a batch of 2 makes the pose network
ill-conditioned with these parameters: a pose component moves by up to 50 % between
PyTorch's own float32 and float64 runs, so that mode cannot be compared to 1e-4 (its batch
statistics are held by the batch-norm op's own fixtures). The Rust side's float32 is held to
the float64 reference.

Two variants: `masked` (auto-masking, as Monodepth2) and `unmasked` (the minimum over the
reprojections alone: the identity candidates pushed out of reach). The masked variant has
pixels at the border clamp's kink whose side float32 rounding decides (a handful of pixels,
a few 1e-3 of a decoder gradient); the unmasked one has none on these frames. The parameters are filled
by the fill rule of the shared network fixtures (fixtures/nets/manifest.json), keyed by
Monodepth2's state_dict names; the frames by the closed form `frame` below; the
auto-masking noise is off (the Rust side's is 1e-5 and decides no minimum on these frames).

usage: python step_fixture.py OUT_DIR      (torch, torchvision, numpy)
"""
import json
import math
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import torch_bench as tb  # noqa: E402

B, H, W = 2, 64, 128


def frame(f, b):
    """Frame f (-1, 0, 1) of batch item b: smooth texture that moves with f, in (0, 1)."""
    y, x = np.mgrid[0:H, 0:W].astype(np.float64)
    c = np.arange(3, dtype=np.float64)[:, None, None]
    shift = 1.5 * f * (1 + b)
    v = (0.5 + 0.25 * np.sin(0.21 * (x + shift) + 0.7 * c) * np.cos(0.17 * y + 0.3 * b)
         + 0.15 * np.sin(0.013 * (x + shift) * (y + 3.0) + c + 0.2 * f))
    return v.astype(np.float32)


def monodepth2_key(name):
    """torch_bench's module path -> Monodepth2's state_dict key (and which network)."""
    net, rest = name.split(".", 1)
    if net in ("depth_enc", "pose_enc"):
        return rest  # encoder.conv1.weight, ...
    if net == "depth_dec":
        kind, i, tail = rest.split(".", 2)
        i = int(i)
        index = {"upconv0": 2 * (4 - i), "upconv1": 2 * (4 - i) + 1}.get(kind)
        if kind == "dispconv":
            index = 10 + i
        return f"decoder.{index}.{tail}"
    if net == "pose_dec":
        kind, tail = rest.split(".", 1)
        return f"net.{ {'squeeze': 0, 'pose0': 1, 'pose1': 2, 'pose2': 3}[kind]}.{tail}"
    raise KeyError(name)


def fill(name, t):
    key = monodepth2_key(name)
    phase = (sum(key.encode()) % 997) / 97
    s = np.sin(0.37 * np.arange(t.numel(), dtype=np.float64) + phase)
    if key.endswith("running_mean"):
        v = 0.1 * s
    elif key.endswith("running_var"):
        v = 0.75 + 0.25 * s
    elif t.dim() == 1 and ("bn" in key or "downsample.1" in key):
        v = (1 + 0.1 * s) if key.endswith("weight") else 0.1 * s
    elif key.endswith("bias"):
        v = 0.1 * s
    else:
        fan_in = t.numel() / t.shape[0]
        v = s * 2.0 / math.sqrt(fan_in)
    with torch.no_grad():
        t.copy_(torch.from_numpy(v.reshape(t.shape)).to(t.dtype))


def gradients(model):
    """The parameters whose gradients the fixture keeps, by the Rust side's names."""
    return {
        "depth.encoder.conv1.weight": model.depth_enc.encoder.conv1.weight,
        "depth.encoder.bn1.weight": model.depth_enc.encoder.bn1.weight,
        "depth.encoder.layer4.1.bn2.bias": model.depth_enc.encoder.layer4[1].bn2.bias,
        "depth.decoder.10.conv.weight": model.depth_dec.dispconv[0].conv.weight,
        "depth.decoder.13.conv.weight": model.depth_dec.dispconv[3].conv.weight,
        "depth.decoder.9.conv.conv.bias": model.depth_dec.upconv1[0].conv.conv.bias,
        "motion.encoder.conv1.weight": model.pose_enc.encoder.conv1.weight,
        "motion.encoder.bn1.bias": model.pose_enc.encoder.bn1.bias,
        "motion.pose.net.3.weight": model.pose_dec.pose2.weight,
        "motion.pose.net.3.bias": model.pose_dec.pose2.bias,
        "motion.pose.net.0.bias": model.pose_dec.squeeze.bias,
    }


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    torch.manual_seed(0)
    torch.set_default_dtype(torch.float64)
    model = tb.Monodepth2(B, H, W)
    for name, p in list(model.named_parameters()) + list(model.named_buffers()):
        if name.endswith("num_batches_tracked") or name in ("K", "inv_K") or "backproject" in name:
            continue
        fill(name, p)
    model.double().eval()
    frames = {f: torch.from_numpy(np.stack([frame(f, b) for b in range(B)])).double() for f in (-1, 0, 1)}
    colors = {f: [x] + [torch.nn.functional.interpolate(x, [H // 2 ** s, W // 2 ** s], mode="area")
                        for s in range(1, 4)] for f, x in frames.items()}
    arrays = {}
    for variant, identity_offset in (("masked", 0.0), ("unmasked", 1e6)):
        model.zero_grad()
        # torch_bench adds randn * 1e-5 to the identity errors: none (masked), or +10 (unmasked).
        torch.randn = lambda *shape, off=identity_offset, **kw: torch.full(shape[0] if len(shape) == 1 else shape, off)
        loss = model.loss(colors)
        loss.backward()
        arrays[f"{variant}.loss"] = loss.detach().reshape(1)
        for name, p in gradients(model).items():
            arrays[f"{variant}.grad.{name}"] = p.grad.clone()
    with torch.no_grad():
        arrays["disp_0"] = model.depth_dec(model.depth_enc(frames[0]))[("disp", 0)]
        axisangle, translation = model.pose_dec(model.pose_enc(torch.cat([frames[0], frames[1]], 1)))
        arrays["pose_next"] = torch.cat([axisangle[:, 0, 0], translation[:, 0, 0]], 1)
    manifest = {}
    for name, a in arrays.items():
        a = a.detach().numpy().astype(np.float32)
        np.save(os.path.join(out, name + ".npy"), a)
        manifest[name] = list(a.shape)
    with open(os.path.join(out, "manifest.json"), "w") as f:
        json.dump({"torch": torch.__version__, "batch": B, "height": H, "width": W, "arrays": manifest}, f, indent=1)
    print(f"losses {arrays['masked.loss'].item():.6f} (masked), {arrays['unmasked.loss'].item():.6f}; "
          f"wrote {len(arrays)} arrays to {out}")


if __name__ == "__main__":
    torch.set_num_threads(2)
    main()
