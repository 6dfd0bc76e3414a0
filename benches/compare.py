#!/usr/bin/env python3
"""Alternates a Rust criterion bench with its PyTorch counterpart for several rounds on
this machine and prints a Markdown table: the median over rounds of each round's median,
and the ratio. A benchmarking aid; needs a Python with torch (see docs/benchmarks.md).

Suites: `ops` (benches/sampler_ssim.rs vs benches/pytorch/bench_ops.py), `nets`
(benches/nets.rs vs benches/pytorch/torch_bench.py, which also needs torchvision) and
`train` (benches/training_step.rs vs torch_bench.py's Monodepth2 training step) and
`conv` (benches/conv.rs: 3x3 conv and the ResNet-18 encoder vs torch_bench.py).

Usage: python benches/compare.py [--suite ops|nets|train|conv] [--rounds 3] [--python PATH]
"""
import argparse
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent
PAIRS = [  # (row label, criterion id, pytorch key)
    ("grid_sample forward", "grid_sample/fused_fwd/{s}", "grid_sample/fwd/{s}"),
    ("grid_sample forward + backward (grad coords)", "grid_sample/fused_fwdbwd/{s}", "grid_sample/fwdbwd/{s}"),
    ("SSIM forward + backward", "ssim/fused_fwdbwd/{s}", "ssim/fwdbwd/{s}"),
]
COMPOSED = [("grid_sample fwd+bwd, candle-composed", "grid_sample/composed_fwdbwd/{s}"),
            ("SSIM fwd+bwd, candle-composed", "ssim/composed_fwdbwd/{s}")]
SHAPES = ["4x3x96x320", "1x3x192x640"]
NETS = [  # (row label, criterion id, torch_bench result name)
    ("DepthNet inference", "depthnet_infer/b1_640x192", "depthnet_infer_b1_640x192", "B=1, 640x192"),
    ("DepthNet inference", "depthnet_infer/b4_320x96", "depthnet_infer_b4_320x96", "B=4, 320x96"),
    ("DepthNet + MotionNet (pose) fwd + bwd", "depth_motion_fwdbwd/pose_b4_320x96", "depth_motion_fwdbwd_b4_320x96", "B=4, 320x96"),
]

CONV = [  # (row label, criterion id, torch_bench result name, shape, GFLOP per call)
    ("conv 3x3 64->64 forward", "conv3x3/fwd", "conv3x3_fwd", "[4,64,48,160]", 2 * 64 * 64 * 9 * 48 * 160 * 4 / 1e9),
    ("conv 3x3 64->64 forward + backward", "conv3x3/fwdbwd", "conv3x3_fwdbwd", "[4,64,48,160]",
     3 * 2 * 64 * 64 * 9 * 48 * 160 * 4 / 1e9),
    ("ResNet-18 encoder forward (eval BN)", "encoder/fwd_b1_640x192", "enc_fwd_b1_640x192", "[1,3,192,640]", None),
    ("ResNet-18 encoder forward + backward (train BN)", "encoder/fwdbwd_b4_320x96", "enc_fwdbwd_b4_320x96",
     "[4,3,96,320]", None),
]

TRAIN = [  # (row label, criterion id, torch_bench result name, shape)
    ("training step, baseline (Monodepth2)", "train_step/baseline_b4_320x192_b4_320x192", "train_step_b4_320x192", "B=4, 320x192"),
    ("training step, baseline (Monodepth2)", "train_step/baseline_quickstart_b4_128x64", "train_step_b4_128x64", "B=4, 128x64"),
]
TRAIN_REPAIRS = [("full model", "train_step/full_b4_320x192_b4_320x192", "B=4, 320x192"),
                 ("full model", "train_step/full_quickstart_b4_128x64", "B=4, 128x64")]


def criterion_round(bench="sampler_ssim"):
    subprocess.run(["cargo", "bench", "--bench", bench, "--", "--warm-up-time", "1",
                    "--measurement-time", "3", "--noplot"], cwd=ROOT, check=True,
                   stdout=subprocess.DEVNULL)
    out = {}
    for est in (ROOT / "target" / "criterion").rglob("new/estimates.json"):
        bench = json.loads((est.parent / "benchmark.json").read_text())
        out[bench["full_id"]] = json.loads(est.read_text())["median"]["point_estimate"] / 1e6
    return out


def torch_round(python):
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        subprocess.run([python, str(ROOT / "benches" / "pytorch" / "bench_ops.py"), "--out", f.name],
                       check=True, stdout=subprocess.DEVNULL)
        return json.loads(pathlib.Path(f.name).read_text())


def torch_nets_round(python, rows=NETS):
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        only = ",".join(n[2] for n in rows)
        subprocess.run([python, str(ROOT / "benches" / "pytorch" / "torch_bench.py"), "--only", only, "--runs", "5",
                        "--out", f.name], check=True, stdout=subprocess.DEVNULL)
        res = json.loads(pathlib.Path(f.name).read_text())
        return {"torch": res["torch"], "threads": res["threads"],
                "median_ms": {k: v["median_ms"] for k, v in res["results"].items()}}


def nets(args):
    ours, theirs = [], []
    for r in range(args.rounds):
        print(f"round {r + 1}/{args.rounds}", file=sys.stderr, flush=True)
        ours.append(criterion_round("nets"))
        t = torch_nets_round(args.python)
        theirs.append(t["median_ms"])
    med = lambda rows, key: statistics.median(r[key] for r in rows)
    print(f"torch {t['torch']}, {t['threads']} threads; {args.rounds} alternating rounds; ms, median of round medians\n")
    print("| benchmark | shape | allday | PyTorch | PyTorch / allday |")
    print("|---|---|---:|---:|---:|")
    for label, ck, tk, shape in NETS:
        a, b = med(ours, ck), med(theirs, tk)
        print(f"| {label} | {shape} | {a:.0f} | {b:.0f} | {b / a:.2f}x |")
    full = med(ours, "depth_motion_fwdbwd/full_b4_320x96")
    print(f"\nallday DepthNet + MotionNet with flow and lighting heads, fwd + bwd, B=4 320x96: {full:.0f} ms")


def conv(args):
    ours, theirs = [], []
    for r in range(args.rounds):
        print(f"round {r + 1}/{args.rounds}", file=sys.stderr, flush=True)
        ours.append(criterion_round("conv"))
        theirs.append(torch_nets_round(args.python, CONV)["median_ms"])
    med = lambda rows, key: statistics.median(r[key] for r in rows)
    print(f"{args.rounds} alternating rounds; ms, median of round medians\n")
    print("| benchmark | shape | allday ms | PyTorch ms | allday / PyTorch | allday GFLOP/s | PyTorch GFLOP/s |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for label, ck, tk, shape, gf in CONV:
        a, b = med(ours, ck), med(theirs, tk)
        rate = lambda t: f"{gf / t * 1e3:.0f}" if gf else "-"
        print(f"| {label} | {shape} | {a:.1f} | {b:.1f} | {a / b:.2f} | {rate(a)} | {rate(b)} |")


def train(args):
    ours, theirs = [], []
    for r in range(args.rounds):
        print(f"round {r + 1}/{args.rounds}", file=sys.stderr, flush=True)
        ours.append(criterion_round("training_step"))
        t = torch_nets_round(args.python, TRAIN)
        theirs.append(t["median_ms"])
    med = lambda rows, key: statistics.median(r[key] for r in rows)
    print(f"torch {t['torch']}, {t['threads']} threads; {args.rounds} alternating rounds; ms, median of round medians\n")
    print("| benchmark | shape | allday ms | PyTorch ms | PyTorch / allday | allday samples/s | PyTorch samples/s |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for label, ck, tk, shape in TRAIN:
        a, b = med(ours, ck), med(theirs, tk)
        print(f"| {label} | {shape} | {a:.0f} | {b:.0f} | {b / a:.2f}x | {4000 / a:.2f} | {4000 / b:.2f} |")
    print("\n| allday, all repairs | shape | ms | extra over our baseline |\n|---|---|---:|---:|")
    for (label, ck, shape), (_, bk, _, _) in zip(TRAIN_REPAIRS, TRAIN):
        a, b = med(ours, ck), med(ours, bk)
        print(f"| {label} | {shape} | {a:.0f} | +{100 * (a / b - 1):.0f} % |")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", choices=["ops", "nets", "train", "conv"], default="ops")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--python", default=sys.executable)
    args = ap.parse_args()
    if args.suite == "nets":
        return nets(args)
    if args.suite == "train":
        return train(args)
    if args.suite == "conv":
        return conv(args)
    ours, theirs, meta = [], [], {}
    for r in range(args.rounds):
        print(f"round {r + 1}/{args.rounds}", file=sys.stderr, flush=True)
        ours.append(criterion_round())
        t = torch_round(args.python)
        meta = {"torch": t["torch"], "threads": t["threads"]}
        theirs.append(t["median_ms"])
    med = lambda rows, key: statistics.median(r[key] for r in rows)
    print(f"torch {meta['torch']}, {meta['threads']} threads; {args.rounds} alternating rounds; ms, median of round medians\n")
    print("| benchmark | shape | allday (fused) | PyTorch | PyTorch / allday |")
    print("|---|---|---:|---:|---:|")
    for s in SHAPES:
        for label, ck, tk in PAIRS:
            a, b = med(ours, ck.format(s=s)), med(theirs, tk.format(s=s))
            print(f"| {label} | [{s.replace('x', ',')}] | {a:.2f} | {b:.2f} | {b / a:.2f}x |")
    print("\n| candle-composed reference | shape | ms |\n|---|---|---:|")
    for s in SHAPES:
        for label, ck in COMPOSED:
            print(f"| {label} | [{s.replace('x', ',')}] | {med(ours, ck.format(s=s)):.1f} |")


if __name__ == "__main__":
    main()
