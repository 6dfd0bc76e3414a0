#!/usr/bin/env bash
# Learning parity with PyTorch's Monodepth2 (issue 22): the baseline preset and
# benches/pytorch/learn_monodepth2.py trained from scratch on the same synthetic sequences
# for the same steps, two seeds each, alternating, and evaluated at the same step counts.
# Our run is set to match Monodepth2 where the preset differs: border padding and no
# in-bounds mask (`loss.in_bounds_mask = false`), Adam betas (0.9, 0.999).
#
# Usage: benches/parity.sh DATA_ROOT OUT_DIR PYTHON [STEPS] [SEEDS]
#   DATA_ROOT: a folder of sequences (e.g. the quick-start's runs/quickstart/data)
#   PYTHON: an interpreter with torch, torchvision, numpy and pillow
#   STEPS: comma-separated step counts to evaluate at, multiples of the first
#          (default 150,300,450)
#   SEEDS: space-separated seeds (default "0 1")
set -euo pipefail
data=$1 out=$2 python=$3 steps=${4:-150,300,450} seeds=${5:-0 1}
here=$(cd "$(dirname "$0")" && pwd)
bin=${ALLDAY_BIN:-target/release/allday}
last=${steps##*,} first=${steps%%,*}
mkdir -p "$out"
for seed in $seeds; do
  dir="$out/ours-seed$seed"
  cat > "$out/ours-seed$seed.toml" <<TOML
preset = "baseline"
seed = $seed
[data]
path = "$data"
width = 128
height = 64
batch_size = 4
[loss]
in_bounds_mask = false
[optim]
betas = [0.9, 0.999]
epochs = 1000
decay_epoch = 1000
[run]
dir = "$dir"
max_steps = $last
checkpoint_every = $first
keep_last = 20
TOML
  start=$(date +%s)
  "$bin" train --config "$out/ours-seed$seed.toml" > "$out/ours-seed$seed.log" 2>&1
  echo "ours seed $seed: $(( $(date +%s) - start )) s" | tee -a "$out/times.txt"
  for s in ${steps//,/ }; do
    "$bin" eval --checkpoint "$dir/checkpoints/$(printf 'step-%08d' "$s")" --out "$out/ours-seed$seed-step$s.md" > /dev/null
  done
  start=$(date +%s)
  "$python" "$here/pytorch/learn_monodepth2.py" --data "$data" --steps "$steps" --seed "$seed" \
    --out "$out/torch-seed$seed.json" > "$out/torch-seed$seed.log" 2>&1
  echo "torch seed $seed: $(( $(date +%s) - start )) s" | tee -a "$out/times.txt"
done
"$python" - "$out" "$steps" "$seeds" <<'PY'
import json, sys
out, steps, seeds = sys.argv[1], [int(s) for s in sys.argv[2].split(",")], sys.argv[3].split()
print("| step | seed | ours day | PyTorch day | ours night | PyTorch night | constant day | constant night | ATE ours day / night (m) | ATE PyTorch day / night (m) |")
print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
for seed in seeds:
    torch = {r["step"]: r for r in json.load(open(f"{out}/torch-seed{seed}.json"))["results"]}
    for s in steps:
        ours = json.load(open(f"{out}/ours-seed{seed}-step{s}.json"))
        o = {c: ours["model"][c]["depth"]["tau=50 m, tau'=100 m"]["abs_rel"] for c in ("day", "night")}
        k = {c: ours["constant_depth"][c]["depth"]["tau=50 m, tau'=100 m"]["abs_rel"] for c in ("day", "night")}
        a = {c: ((ours["model"][c].get("heads") or {}).get("ate") or {}).get("t_mean", float("nan")) for c in ("day", "night")}
        t = torch[s]
        ta = {c: t[c].get("ate_t") or float("nan") for c in ("day", "night")}
        print(f"| {s} | {seed} | {o['day']:.3f} | {t['day']['abs_rel']:.3f} | {o['night']:.3f} | {t['night']['abs_rel']:.3f} "
              f"| {k['day']:.3f} | {k['night']:.3f} | {a['day']:.3f} / {a['night']:.3f} | {ta['day']:.3f} / {ta['night']:.3f} |")
PY
