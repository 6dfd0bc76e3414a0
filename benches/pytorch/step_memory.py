"""Peak resident memory of PyTorch's Monodepth2 training step (torch_bench.py's model,
loss and Adam): RSS before the first step and the high-water mark after the last, in MB.
A benchmarking aid; counterpart of `cargo run --release --example step_memory`.

Usage: python benches/pytorch/step_memory.py [W H B STEPS]
"""
import json
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import torch  # noqa: E402
import torch_bench as tb  # noqa: E402


def status_mb(key):
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key):
            return int(line.split()[1]) / 1024
    raise SystemExit(f"no {key} in /proc/self/status")


def main():
    w, h, b, steps = (int(v) for v in (sys.argv[1:] + ["320", "192", "4", "5"][len(sys.argv) - 1:])[:4])
    torch.set_num_threads(2)
    model, opt, colors = tb.training_setup(b, h, w)
    before = status_mb("VmRSS:")
    start = time.perf_counter()
    for _ in range(steps):
        loss = model.loss(colors)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
    ms = (time.perf_counter() - start) * 1e3 / steps
    print(json.dumps({"shape": f"B={b} {w}x{h}", "steps": steps, "rss_before_mb": round(before),
                      "peak_rss_mb": round(status_mb("VmHWM:")), "step_ms": round(ms)}))


if __name__ == "__main__":
    main()
