"""Where PyTorch's time goes in the ResNet-18 encoder's forward + backward (train batch norm,
[4,3,96,320], loss = sum of the last feature map, no gradient for the image), as
`benches/conv.rs`'s `encoder/fwdbwd_b4_320x96` times it: the median of 10 timed runs, then
torch.profiler's table over 5 more (self CPU time per op; divide by 5 for one run).
A benchmarking aid, never a dependency.

    python benches/pytorch/encoder_profile.py
"""
import time

import torch
import torchvision
from torch.profiler import ProfilerActivity, profile

torch.manual_seed(0)
m = torchvision.models.resnet18()
m.train()
x = torch.rand(4, 3, 96, 320)


def encoder(x):
    x = m.maxpool(m.relu(m.bn1(m.conv1(x))))
    return m.layer4(m.layer3(m.layer2(m.layer1(x))))


for _ in range(3):
    encoder(x).sum().backward()
times = []
for _ in range(10):
    t0 = time.perf_counter()
    encoder(x).sum().backward()
    times.append(time.perf_counter() - t0)
times.sort()
print(f"median {times[5] * 1e3:.1f} ms, {torch.get_num_threads()} threads")
with profile(activities=[ProfilerActivity.CPU]) as prof:
    for _ in range(5):
        encoder(x).sum().backward()
print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=20))
