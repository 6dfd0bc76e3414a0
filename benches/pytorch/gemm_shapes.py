"""The GEMM yardstick for the per-shape goal of issue 6, PyTorch side.

torch.mm (2 threads) on the im2col GEMM shapes of the 3x3 conv 64->64 at [4,64,48,160]
(the forward as pixels x channels and channels x pixels, the weight gradient, the input
gradient) and a square 1024^3 reference, in the four operand layouts (NN, NT, TN, TT: a
transposed operand is stored the other way round and viewed through .t()). Prints
GFLOP/s of the median of 15 calls. The Rust counterpart is benches/tools/gemm_shapes.rs.

    python benches/pytorch/gemm_shapes.py
"""
import statistics
import time

import torch

torch.set_num_threads(2)

# name: (M, N, K)
SHAPES = {
    "conv_P64": (30720, 64, 576),
    "conv_64P": (64, 30720, 576),
    "wgrad": (64, 576, 30720),
    "igrad": (30720, 576, 64),
    "sq1024": (1024, 1024, 1024),
}


def gflops(m, n, k, ta, tb):
    a = torch.randn(k, m).t() if ta else torch.randn(m, k)
    b = torch.randn(n, k).t() if tb else torch.randn(k, n)
    c = torch.empty(m, n)
    for _ in range(3):
        torch.mm(a, b, out=c)
    times = []
    for _ in range(15):
        t0 = time.perf_counter()
        torch.mm(a, b, out=c)
        times.append(time.perf_counter() - t0)
    return 2 * m * n * k / statistics.median(times) / 1e9


def main():
    for name, (m, n, k) in SHAPES.items():
        cells = []
        for ta in (False, True):
            for tb in (False, True):
                layout = ("T" if ta else "N") + ("T" if tb else "N")
                cells.append(f"{layout} {gflops(m, n, k, ta, tb):4.0f}")
        print(f"{name:<9}", "  ".join(cells))


if __name__ == "__main__":
    main()
