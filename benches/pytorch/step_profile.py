"""Where PyTorch's Monodepth2 training step (torch_bench.py's) spends its time: the
forward, backward and Adam phases, and torch.profiler's self CPU time per op, summed.
A profiling aid; compare with the phases of our step (`examples/step_memory`).

Usage: python benches/pytorch/step_profile.py [W H B STEPS]
"""
import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import torch  # noqa: E402
import torch_bench as tb  # noqa: E402


def main():
    w, h, b, steps = (int(v) for v in (sys.argv[1:] + ["320", "192", "4", "3"][len(sys.argv) - 1:])[:4])
    torch.set_num_threads(2)
    model, opt, colors = tb.training_setup(b, h, w)
    phases = {"forward": 0.0, "backward": 0.0, "adam": 0.0}

    def step(timed):
        t0 = time.perf_counter()
        loss = model.loss(colors)
        t1 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t2 = time.perf_counter()
        opt.step()
        t3 = time.perf_counter()
        if timed:
            for k, v in zip(phases, (t1 - t0, t2 - t1, t3 - t2)):
                phases[k] += v * 1e3 / steps

    step(False)
    for _ in range(steps):
        step(True)
    print(" ".join(f"{k} {v:.0f} ms" for k, v in phases.items()))
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            step(False)
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=40))


if __name__ == "__main__":
    main()
