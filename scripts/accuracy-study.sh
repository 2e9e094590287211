#!/usr/bin/env bash
# The accuracy figures of docs/accuracy.md, "The network": the committed model in the kernel
# on the standard test preset (tiled, default configuration), the kernel against the PyTorch
# twin on the same images (both whole-image), and f16 / int8 weights against f32 (tiled).
#
#   scripts/accuracy-study.sh [OUT=out/accuracy] [THREADS=2]
#
# Needs the release binaries (built here) and, for the twin, python3 with train/requirements.txt.
# The twin comparison and the quantisation runs use scene 0 of the preset (3 reference views)
# to keep the run short on a small machine; the kernel's preset run uses all 24 views.
set -euo pipefail
out=${1:-out/accuracy}
threads=${2:-2}
root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
cli=target/release/adr-mvs
cargo build --release -q --bin adr-mvs
mkdir -p "$out"
out=$(cd "$out" && pwd)
[ -d data/test-preset ] || $cli synth --preset test --out data/test-preset >/dev/null
[ -d data/test-scene0 ] || $cli synth --preset test --scenes 1 --out data/test-scene0 >/dev/null

echo "== kernel, f32, tiled (default), test preset"
$cli run --data data/test-preset --out "$out/kernel-preset" --threads "$threads" --no-pictures \
    --json "$out/kernel-preset.json" | tail -3

echo "== kernel f32 whole-image vs twin, scene 0"
$cli run --data data/test-scene0 --out "$out/kernel-whole" --whole-image --threads 1 \
    --no-pictures --json "$out/kernel-whole.json" | tail -3
(cd train && PYTHONPATH=. python3 -m adrmvs.predict --data ../data/test-scene0 \
    --weights ../models/edge.safetensors --out "$out/twin" --threads 1)
$cli eval --pred "$out/twin" --gt data/test-scene0 --json "$out/twin.json" | tail -2

echo "== weights f32 / f16 / int8, tiled, scene 0"
for dt in f32 f16 int8; do
    $cli run --data data/test-scene0 --out "$out/tiled-$dt" --weights "models/edge.$dt.blob" \
        --threads "$threads" --no-pictures --json "$out/tiled-$dt.json" | tail -2
done

python3 - "$out" <<'EOF'
import json, os, sys
import numpy as np
out = sys.argv[1]
def pfm(p):
    with open(p, "rb") as f:
        f.readline(); w, h = map(int, f.readline().split()); s = float(f.readline())
        return np.frombuffer(f.read(), "<f4" if s < 0 else ">f4").reshape(h, w)
def maps(d):
    r = {}
    for dp, _, fs in os.walk(os.path.join(out, d, "Depths")):
        for f in fs:
            if f.endswith(".pfm"):
                r[os.path.relpath(os.path.join(dp, f), os.path.join(out, d))] = pfm(os.path.join(dp, f))
    return r
def diff(a, b):
    A, B = maps(a), maps(b)
    d = [np.abs(A[k].astype(np.float64) - B[k]) for k in A]
    return float(np.mean([x.mean() for x in d])), float(max(x.max() for x in d))
j = {n: json.load(open(os.path.join(out, n + ".json"))) for n in
     ["kernel-preset", "kernel-whole", "twin", "tiled-f32", "tiled-f16", "tiled-int8"]}
print("\n| run | images | MAE (m) | < 0.6 m (%) | < 3-interval (%) |")
print("|---|---:|---:|---:|---:|")
for n, v in j.items():
    print(f"| {n} | {v['images_scored']} | {v['mae_m']:.4f} | {100 * v['within_0_6m']:.2f} "
          f"| {100 * v['within_3_interval']:.2f} |")
m, x = diff("kernel-whole", "twin")
print(f"\nkernel (whole image) - twin: MAE {100 * (j['kernel-whole']['mae_m'] - j['twin']['mae_m']):+.4f} cm, "
      f"mean |diff| {100 * m:.4f} cm, max |diff| {x:.4f} m")
for dt in ["f16", "int8"]:
    m, x = diff(f"tiled-{dt}", "tiled-f32")
    print(f"{dt} - f32 (tiled): MAE {100 * (j[f'tiled-{dt}']['mae_m'] - j['tiled-f32']['mae_m']):+.4f} cm, "
          f"mean |diff| {100 * m:.4f} cm, max |diff| {x:.4f} m")
print(f"\narena per worker (tiled): {j['kernel-preset']['arena_bytes']} bytes; "
      f"preset wall {j['kernel-preset']['wall_s']:.1f} s at {j['kernel-preset']['threads']} threads")
EOF
