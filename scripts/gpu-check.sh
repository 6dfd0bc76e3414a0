#!/usr/bin/env bash
# The GPU check (issue 23), under 5 minutes on one GPU. It builds nothing: the binaries
# come from `scripts/check-cuda.sh` on a CPU machine, which packs them into
# target/gpu-bundle.tar.xz (carry that file to the GPU machine). It
#   1. records the GPU, its driver and the CUDA libraries the machine has;
#   2. runs the op tests on CUDA (tests/gpu.rs: every op against the CPU, with gradients);
#   3. runs the gradient check and the timings (benches/tools/gpu_check.rs);
#   4. trains 6 steps of the quick-start preset on CUDA with the `allday` binary, on a
#      small street rendered there, and evaluates the checkpoint on CUDA;
# and writes everything to $OUT/gpu-check.md (docs/gpu-check.md where OUT is unset), to be
# copied into docs/benchmarks.md.
#
# usage: scripts/gpu-check.sh [BUNDLE]   (default target/gpu-bundle.tar.xz; a folder works too)
set -uo pipefail
cd "$(dirname "$0")/.."
bundle=${1:-target/gpu-bundle.tar.xz}
out=${OUT:-docs}
report="$out/gpu-check.md"
work=$(mktemp -d)
mkdir -p "$out"
if [ -f "$bundle" ]; then
    mkdir -p "$work/bin" && tar -xJf "$bundle" -C "$work/bin" && bundle="$work/bin"
fi
for f in allday gpu_check ops_on_cuda; do
    [ -x "$bundle/$f" ] || { echo "error: $bundle/$f missing: run scripts/check-cuda.sh on a CPU machine first" >&2; exit 1; }
done

# The CUDA libraries the binaries link (cuBLAS, cuBLASLt, cuRAND, NVRTC, the runtime):
# from the system, else from the Python wheels that PyTorch brought.
libdirs=""
for lib in libcublas.so.13 libcublasLt.so.13 libcurand.so.10 libnvrtc.so.13 libcudart.so.13; do
    if ! ldconfig -p | grep -q "$lib"; then
        dir=$(find /opt /usr/local /usr/lib -name "$lib" -printf '%h\n' 2>/dev/null | head -n1)
        [ -n "$dir" ] && libdirs="$libdirs:$dir"
    fi
done
libdirs=${libdirs#:}
export LD_LIBRARY_PATH="$libdirs${LD_LIBRARY_PATH:+${libdirs:+:}$LD_LIBRARY_PATH}"

{
    echo "## GPU check ($(date -u +%Y-%m-%d), scripts/gpu-check.sh)"
    echo
    echo '```'
    nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv 2>&1
    nvidia-smi 2>&1 | grep -m1 "CUDA Version"
    echo "libraries: LD_LIBRARY_PATH=$LD_LIBRARY_PATH"
    ldd "$bundle/allday" | grep -E "cuda|cublas|curand|nvrtc|not found"
    echo '```'
    echo
} > "$report"

status=0
echo "### Op tests on CUDA (tests/gpu.rs)" >> "$report"
echo '```' >> "$report"
timeout 120 "$bundle/ops_on_cuda" --test-threads 1 2>&1 | tail -n 20 >> "$report" || status=1
echo '```' >> "$report"
echo >> "$report"

timeout 150 "$bundle/gpu_check" "$work/figures.md" > "$work/gpu_check.log" 2>&1 || status=1
if [ -s "$work/figures.md" ]; then cat "$work/figures.md" >> "$report"; else
    { echo '```'; tail -n 20 "$work/gpu_check.log"; echo '```'; } >> "$report"; fi
echo >> "$report"

echo "### allday train / eval --device cuda (6 steps, quick-start preset)" >> "$report"
echo '```' >> "$report"
{
    "$bundle/allday" synth --out "$work/data/day" --condition day --frames 160 --width 128 --height 64 &&
    "$bundle/allday" synth --out "$work/data/night" --condition night --frames 160 --width 128 --height 64 &&
    "$bundle/allday" train --preset quickstart --device cuda --data "$work/data" --dir "$work/run" \
        --max-steps 6 --minutes 0 --set run.checkpoint_every=6 &&
    "$bundle/allday" eval --device cuda --checkpoint "$work/run/checkpoints/step-00000006" --out "$work/eval.md" &&
    head -n 20 "$work/eval.md"
} >> "$report" 2>&1 || status=1
echo '```' >> "$report"
cat "$report"
exit $status
