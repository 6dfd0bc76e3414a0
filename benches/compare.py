#!/usr/bin/env python3
"""Alternates the Rust criterion bench (benches/sampler_ssim.rs) and its PyTorch
counterpart (benches/pytorch/bench_ops.py) for several rounds on this machine and prints
a Markdown table: the median over rounds of each round's median, and the ratio.
A benchmarking aid; needs a Python with torch (see docs/benchmarks.md).

Usage: python benches/compare.py [--rounds 3] [--python PATH_TO_TORCH_PYTHON]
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


def criterion_round():
    subprocess.run(["cargo", "bench", "--bench", "sampler_ssim", "--", "--warm-up-time", "1",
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--python", default=sys.executable)
    args = ap.parse_args()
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
