"""A/B of `examples/conv_shapes` under kernel policies, by turns (a benchmarking aid).

Runs the variants in turn for ROUNDS rounds and prints, per conv shape and variant, the
fastest forward / weight-gradient / input-gradient / forward + backward time (ms) over the
rounds: this VM's interference only ever adds time. Build the example first
(`cargo build --release --example conv_shapes`).

    python3 benches/ab_conv_shapes.py ROUNDS "POLICY;POLICY" [RUNS] [label,label,..]

A policy is `allday::ops::KernelPolicy`'s text form (`direct=off`, `isa=avx2`,
`igrad=pixel`, `tiling=65536/64`, comma-separated; empty or `none` is the default),
handed to the example as its third argument. E.g.
`python3 benches/ab_conv_shapes.py 3 "direct=off;none" 10`.
"""
import collections
import re
import subprocess
import sys

rounds = int(sys.argv[1])
variants = ["" if v.strip() == "none" else v.strip() for v in sys.argv[2].split(";")]
runs = sys.argv[3] if len(sys.argv) > 3 else "10"
labels = ",".join(sys.argv[4:]) or "all"
line_re = re.compile(r"(\S+)\s+fwd\s+([\d.]+) ms.*wgrad\s+([-\d.]+) ms \| igrad\s+([-\d.]+) ms \| fwdbwd\s+([\d.]+)")
best = collections.defaultdict(dict)
for _ in range(rounds):
    for i, v in enumerate(variants):
        out = subprocess.run(["target/release/examples/conv_shapes", runs, labels, v],
                             capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            m = line_re.match(line)
            if m:
                vals = [float(x) for x in m.groups()[1:]]
                old = best[m.group(1)].get(i)
                best[m.group(1)][i] = vals if old is None else [min(a, b) for a, b in zip(old, vals)]
print("label      " + " | ".join(f"v{i} fwd/wg/ig/fb" for i in range(len(variants))))
total = [[0.0] * 4 for _ in variants]
for label, per in best.items():
    print(f"{label:10} " + " | ".join(" ".join(f"{x:6.2f}" for x in per[i]) for i in range(len(variants))))
    for i in range(len(variants)):
        total[i] = [a + b for a, b in zip(total[i], per[i])]
print("total      " + " | ".join(" ".join(f"{x:6.2f}" for x in t) for t in total))
