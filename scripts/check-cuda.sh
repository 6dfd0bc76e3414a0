#!/usr/bin/env bash
# Builds the `cuda` feature on a machine without a GPU or a system CUDA toolkit, with the
# toolchain of scripts/cuda-toolchain.sh (installed first where it is missing): the release
# binary and the test binaries that scripts/gpu-check.sh runs on a GPU machine. Then runs
# the CUDA build here, where no GPU is, and checks that `--device cuda` fails with a clear
# error instead of at load time.
#
# usage: scripts/check-cuda.sh [TOOLCHAIN_FOLDER]   (default as in cuda-toolchain.sh)
# Builds into target/cuda (kept apart from the CPU build); the time it took on 2 cores from
# scratch is in docs/gpu.md.
set -euo pipefail
cd "$(dirname "$0")/.."
folder=${1:-${XDG_CACHE_HOME:-$HOME/.cache}/allday-cuda-13.0}
cargo fetch --quiet
[ -f "$folder/env.sh" ] || scripts/cuda-toolchain.sh "$folder" > /dev/null
# shellcheck disable=SC1091
source "$folder/env.sh"

start=$(date +%s)
cargo build --release --features cuda --target-dir target/cuda --bin allday --example gpu_check
tests=$(cargo test --release --features cuda --target-dir target/cuda --test gpu --no-run 2>&1 | tee /dev/stderr |
    grep -oE 'target/cuda/release/deps/gpu-[0-9a-f]+' | head -n1)
[ -n "$tests" ] || { echo "check-cuda: no test binary for tests/gpu.rs" >&2; exit 1; }
echo "check-cuda: built in $(( $(date +%s) - start )) s"

# What scripts/gpu-check.sh runs on the GPU machine: the three binaries, stripped and
# packed (about 200 MB, most of it candle's PTX, which compresses to about 26 MB; a GPU
# machine's copy of the working tree takes 64 MiB). Carry target/gpu-bundle.tar.xz there.
bundle=target/gpu-bundle
rm -rf "$bundle" && mkdir -p "$bundle"
cp target/cuda/release/allday target/cuda/release/examples/gpu_check "$bundle/"
cp "$tests" "$bundle/ops_on_cuda"
strip "$bundle"/*
tar -cf - -C "$bundle" . | xz -T0 -6 > "$bundle.tar.xz"
du -sh "$bundle" "$bundle.tar.xz"

# Without a GPU the stub driver answers: the binary must start and say so.
export LD_LIBRARY_PATH="$CUDA_ROOT/lib:$CUDA_ROOT/lib/stubs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
out=$(target/cuda/release/allday eval --device cuda --checkpoint /nonexistent 2>&1 || true)
echo "$out"
echo "$out" | grep -q "CUDA device 0" || { echo "check-cuda: expected a CUDA device error" >&2; exit 1; }
echo "check-cuda: ok"
