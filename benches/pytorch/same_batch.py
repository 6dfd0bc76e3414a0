#!/usr/bin/env python3
"""PyTorch's half of the learning-parity check on one real batch (issue 22,
docs/results.md §5), against `cargo run --release --example same_batch`.

  export-init SEED OUT
      torch_bench.py's Monodepth2 initialised as learn_monodepth2.py initialises it for
      SEED, written as an allday checkpoint folder (depth.safetensors, motion.safetensors,
      our parameter names; the pose decoder's second frame dropped), for `--set
      model.init=OUT` or the example.
  compare WEIGHTS SEQUENCE_DIR OURS_DIR [STEPS]
      Loads an allday checkpoint folder into the same Monodepth2, takes the first 4
      training triplets of SEQUENCE_DIR (no augmentation), computes the loss and gradients
      in training mode (border padding, no in-bounds mask, smoothness 1e-3), compares them
      with the example's files in OURS_DIR, then runs STEPS Adam steps (lr 1e-4, betas
      0.9/0.999) on the batch, printing each step's loss.

Needs torch, torchvision, numpy, pillow and safetensors. A yardstick only.
"""
import os
import sys
import tomllib

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image
from safetensors.numpy import load_file, save_file

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import step_fixture as sf  # noqa: E402
import torch_bench as tb  # noqa: E402


def our_name(torch_name):
    """torch_bench's parameter path -> (network, our checkpoint name), or None to skip."""
    if torch_name.endswith("num_batches_tracked") or torch_name.split(".")[0] not in (
            "depth_enc", "depth_dec", "pose_enc", "pose_dec"):
        return None
    key = sf.monodepth2_key(torch_name)
    net = "depth" if torch_name.startswith("depth") else "motion"
    return net, ("pose." + key if net == "motion" and key.startswith("net.") else key)


def tensors(model):
    return [(n, p) for n, p in list(model.named_parameters()) + list(model.named_buffers()) if our_name(n)]


def export_init(seed, out):
    torch.manual_seed(seed)
    model = tb.Monodepth2(4, 64, 128)
    files = {"depth": {}, "motion": {}}
    for name, p in tensors(model):
        net, key = our_name(name)
        v = p.detach().numpy().astype(np.float32)
        if key.startswith("pose.net.3"):
            v = v[:6]  # Monodepth2 predicts two frames' poses and uses the first
        files[net][key] = np.ascontiguousarray(v)
    os.makedirs(out, exist_ok=True)
    for net, t in files.items():
        save_file(t, os.path.join(out, f"{net}.safetensors"))
    print(f"wrote {out}: {len(files['depth'])} depth and {len(files['motion'])} motion tensors")


def compare(weights, seq, ours, steps):
    with open(os.path.join(seq, "sequence.toml"), "rb") as f:
        k = tomllib.load(f)["intrinsics"]
    h, w = int(k["height"]), int(k["width"])
    lines = [line.split() for line in open(os.path.join(seq, "splits", "train_stride_1.txt")) if line.strip()][:4]
    model = tb.Monodepth2(len(lines), h, w)
    files = {net: load_file(os.path.join(weights, f"{net}.safetensors")) for net in ("depth", "motion")}
    with torch.no_grad():
        for name, p in tensors(model):
            net, key = our_name(name)
            v = torch.from_numpy(files[net][key].astype(np.float32))
            if v.shape != p.shape:
                p.zero_()
                p[: v.shape[0]].copy_(v)
            else:
                p.copy_(v)
    kk = torch.tensor([[k["fx"], 0, k["cx"], 0], [0, k["fy"], k["cy"], 0], [0, 0, 1, 0], [0, 0, 0, 1]],
                      dtype=torch.float32)
    model.K.copy_(kk.unsqueeze(0).repeat(len(lines), 1, 1))
    model.inv_K.copy_(torch.linalg.inv(kk).unsqueeze(0).repeat(len(lines), 1, 1))

    def image(ts):
        a = np.asarray(Image.open(os.path.join(seq, "rgb", ts + ".png")).convert("RGB"), dtype=np.float32) / 255.0
        return torch.from_numpy(a).permute(2, 0, 1)

    frames = {f: torch.stack([image(t[i]) for t in lines]) for i, f in enumerate((-1, 0, 1))}
    colors = {f: [x] + [F.interpolate(x, [h // 2 ** s, w // 2 ** s], mode="area") for s in range(1, 4)]
              for f, x in frames.items()}
    model.train()
    loss = model.loss(colors)
    loss.backward()
    print(f"loss: ours {float(np.load(os.path.join(ours, 'loss.npy'))[0]):.7f}, PyTorch {loss.item():.7f}")
    params = dict(tensors(model))
    for name, p in params.items():
        net, key = our_name(name)
        path = os.path.join(ours, f"grad.{net}.{key}.npy")
        if os.path.isfile(path):
            o = np.load(path)
            g = p.grad.numpy()[: o.shape[0]]
            print(f"{net}.{key}: largest difference {np.abs(o - g).max() / np.abs(g).max():.1e} of the largest gradient")
    opt = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=1e-4, betas=(0.9, 0.999))
    for i in range(steps):
        loss = model.loss(colors)
        opt.zero_grad()
        loss.backward()
        opt.step()
        print(f"step {i} loss {loss.item():.6f}")


if __name__ == "__main__":
    torch.set_num_threads(2)
    if len(sys.argv) >= 4 and sys.argv[1] == "export-init":
        export_init(int(sys.argv[2]), sys.argv[3])
    elif len(sys.argv) >= 5 and sys.argv[1] == "compare":
        compare(sys.argv[2], sys.argv[3], sys.argv[4], int(sys.argv[5]) if len(sys.argv) > 5 else 20)
    else:
        sys.exit(__doc__)
