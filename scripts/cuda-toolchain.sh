#!/usr/bin/env bash
# Installs what `cargo build --features cuda` needs, without a system CUDA toolkit: NVIDIA's
# CUDA 13.0 wheels from the Python package registry (nvcc, the runtime, NVRTC, cuBLAS,
# cuBLASLt, cuRAND, the headers candle's kernels include) into one folder outside the
# repository, plus
#   - unversioned `.so` links beside the wheels' `.so.13` (the linker looks for `-lcublas`
#     as libcublas.so), and
#   - a stub `libcuda.so` (soname libcuda.so.1) for linking only: the driver library is in
#     no wheel, it comes with the GPU's driver. Every function of the stub returns
#     CUDA_ERROR_STUB_LIBRARY (34), so a CUDA build run where the stub is found instead of
#     a driver fails with that error rather than at load time.
# Then it prints the environment to export (also written to FOLDER/env.sh).
#
# usage: scripts/cuda-toolchain.sh [FOLDER]   (default: ${XDG_CACHE_HOME:-~/.cache}/allday-cuda-13.0)
#
# Why 13.0: candle's cudarc knows CUDA up to 13.4, and the PTX that nvcc writes must be no
# newer than what the GPU machine's driver accepts (driver 580 = CUDA 13.0, docs/gpu.md).
# Set ALLDAY_CUDA_WHEELS to install other versions (space-separated pip requirements).
set -euo pipefail

folder=${1:-${XDG_CACHE_HOME:-$HOME/.cache}/allday-cuda-13.0}
wheels=${ALLDAY_CUDA_WHEELS:-"nvidia-cuda-nvcc==13.0.88 nvidia-cuda-runtime==13.0.96 \
nvidia-cuda-crt==13.0.88 nvidia-nvvm==13.0.88 nvidia-cuda-cccl==13.0.85 \
nvidia-cuda-nvrtc==13.0.88 nvidia-curand==10.4.0.35 nvidia-cublas==13.0.2.14"}
cargo_home=${CARGO_HOME:-$HOME/.cargo}

mkdir -p "$folder"
folder=$(cd "$folder" && pwd)
# shellcheck disable=SC2086 # the requirements are one word each
python3 -m pip install --quiet --disable-pip-version-check --no-deps --upgrade \
    --target "$folder/site" $wheels
root="$folder/site/nvidia/cu13"
[ -x "$root/bin/nvcc" ] || { echo "error: no nvcc in $root/bin after the install" >&2; exit 1; }

# Unversioned names for the linker.
for lib in cudart cublas cublasLt curand nvrtc; do
    so=$(cd "$root/lib" && ls "lib$lib.so."* 2>/dev/null | grep -v builtins | head -n1) \
        || { echo "error: lib$lib.so.* missing in $root/lib" >&2; exit 1; }
    ln -sf "$so" "$root/lib/lib$lib.so"
done

# The driver stub: every cu* entry point cudarc's bindings declare.
bindings=$(ls -d "$cargo_home"/registry/src/*/cudarc-0.19.*/src/driver/sys/mod.rs 2>/dev/null | tail -n1 || true)
if [ -z "$bindings" ]; then
    echo "error: cudarc's sources are not in $cargo_home/registry: run \`cargo fetch\` in the repository first" >&2
    exit 1
fi
mkdir -p "$root/lib/stubs"
stub_c="$folder/libcuda-stub.c"
{
    echo "/* Link-time stand-in for the CUDA driver (scripts/cuda-toolchain.sh). */"
    grep -oE '^ +fn cu[A-Za-z0-9_]+\(' "$bindings" | sed -E 's/^ +fn //; s/\($//' | sort -u |
        while read -r name; do echo "int $name(void) { return 34; }"; done
} > "$stub_c"
cc -shared -fPIC -Wl,-soname,libcuda.so.1 -o "$root/lib/stubs/libcuda.so" "$stub_c"
ln -sf libcuda.so "$root/lib/stubs/libcuda.so.1"

cat > "$folder/env.sh" <<ENV
export CUDA_ROOT="$root"
export CUDA_PATH="$root"
export PATH="$root/bin:\$PATH"
export LIBRARY_PATH="$root/lib:$root/lib/stubs\${LIBRARY_PATH:+:\$LIBRARY_PATH}"
export CUDA_COMPUTE_CAP=\${CUDA_COMPUTE_CAP:-90}
export CUDARC_CUDA_VERSION=13000
ENV
echo "# installed in $folder; for the build, source $folder/env.sh or export:"
cat "$folder/env.sh"
echo "# to run a CUDA build here (no GPU: it reports the stub's error), also:"
echo "export LD_LIBRARY_PATH=\"$root/lib:$root/lib/stubs\${LD_LIBRARY_PATH:+:\$LD_LIBRARY_PATH}\""
