#!/usr/bin/env bash
# A/B of the training step under environment settings, by turns (a benchmarking aid):
# `examples/step_memory baseline 320 192 4 4` per variant per round, printing each run's
# step time (ms). Build the example first (`cargo build --release --example step_memory`).
#
#   bash benches/ab_step.sh ROUNDS "ENV=a" "ENV=b" ...
set -euo pipefail
rounds=$1
shift
for _ in $(seq "$rounds"); do
  for v in "$@"; do
    t=$(env "$v" target/release/examples/step_memory baseline 320 192 4 4 2>/dev/null | grep -o '"step_ms": [0-9]*' | grep -o '[0-9]*$')
    echo "$v $t"
  done
done
