#!/usr/bin/env bash
# A/B of the training step under kernel policies, by turns (a benchmarking aid):
# `examples/step_memory baseline 320 192 4 4 POLICY` per variant per round, printing each
# run's step time (ms). Build the example first (`cargo build --release --example step_memory`).
# A policy is `allday::ops::KernelPolicy`'s text form (`direct=off`, `grads=candle`, ...;
# `none` is the default).
#
#   bash benches/ab_step.sh ROUNDS "direct=off" "none" ...
set -euo pipefail
rounds=$1
shift
for _ in $(seq "$rounds"); do
  for v in "$@"; do
    p=$v; [ "$p" = none ] && p=""
    t=$(target/release/examples/step_memory baseline 320 192 4 4 "$p" 2>/dev/null | grep -o '"step_ms": [0-9]*' | grep -o '[0-9]*$')
    echo "$v $t"
  done
done
