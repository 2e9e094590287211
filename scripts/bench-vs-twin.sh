#!/usr/bin/env bash
# Kernel vs PyTorch twin on one tile, same weights, same inputs, one table.
#
#   scripts/bench-vs-twin.sh [--threads T] [--config edge|paper] [--size N] [--repeat R]
#                            [--seed S]
#
# 1. a seeded export of the config (train/adrmvs/export.py, BatchNorm folded) and its f32
#    kernel blob (`quantize convert`), in a temporary folder;
# 2. the tile's inputs, N x N (default 128) full resolution, 3 views, written once as a
#    safetensors file both sides read (bench_twin.py inputs);
# 3. the kernel's `forward` on them (tests/benches/forward_tile.rs comparison mode;
#    single-threaded) and the twin's forward at T threads (default 1) and, for context, at
#    2 threads; medians of R timed runs (default 3) after one warm-up;
# 4. one table (config, tile, s/tile, ratio, GMAC/s) and the max abs difference of the two
#    D_ref maps, which must agree (they share the weights) for the comparison to be of equal
#    work: the script fails if it exceeds 1e-2 m.
set -euo pipefail

threads=1
config=edge
size=128
repeat=3
seed=0
while [ $# -gt 0 ]; do
    case "$1" in
        --threads) threads="$2"; shift 2 ;;
        --config) config="$2"; shift 2 ;;
        --size) size="$2"; shift 2 ;;
        --repeat) repeat="$2"; shift 2 ;;
        --seed) seed="$2"; shift 2 ;;
        -h|--help) sed -n 2,17p "$0"; exit 0 ;;
        *) echo "unknown argument: $1" >&2; exit 2 ;;
    esac
done
case "$config" in edge|paper) ;; *) echo "--config edge|paper" >&2; exit 2 ;; esac

root="$(cd "$(dirname "$0")/.." && pwd)"
tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
py() { (cd "$root/train" && PYTHONPATH=. python3 -m "$@"); }

echo "== weights: seeded $config export (seed $seed) and f32 blob in $tmp" >&2
py adrmvs.export --config "$config" --seed "$seed" --out "$tmp/weights.safetensors" >/dev/null
(cd "$root" && cargo build --release -q -p adr-mvs-quantize --bin quantize)
"$root/target/release/quantize" convert --in "$tmp/weights.safetensors" --dtype f32 \
    --out "$tmp/weights.blob" >/dev/null

echo "== inputs: ${size}x${size}, 3 views" >&2
py adrmvs.bench_twin inputs --out "$tmp/inputs.safetensors" --height "$size" --width "$size" \
    --views 3 --seed "$seed" >/dev/null

echo "== kernel (single-threaded)" >&2
(cd "$root" && FORWARD_TILE_BLOB="$tmp/weights.blob" FORWARD_TILE_INPUTS="$tmp/inputs.safetensors" \
    FORWARD_TILE_REPEAT="$repeat" FORWARD_TILE_DEPTH_OUT="$tmp/kernel.f32" \
    cargo bench -q -p adr-mvs-tests --bench forward_tile) | tail -n 1 >"$tmp/kernel.json"
cat "$tmp/kernel.json" >&2

twins=()
for t in $(printf '%s\n' "$threads" 2 | awk '!seen[$0]++'); do
    echo "== twin, $t thread(s)" >&2
    py adrmvs.bench_twin time --weights "$tmp/weights.safetensors" \
        --inputs "$tmp/inputs.safetensors" --threads "$t" --repeat "$repeat" \
        --depth-out "$tmp/twin.f32" >"$tmp/twin$t.json"
    cat "$tmp/twin$t.json" >&2
    twins+=("$tmp/twin$t.json")
done

echo "== load: $(cut -d' ' -f1-3 /proc/loadavg) on $(nproc) cores" >&2
py adrmvs.bench_twin table --weights "$tmp/weights.safetensors" --config "$config" \
    --kernel "$tmp/kernel.json" --twin "${twins[@]}" \
    --kernel-depth "$tmp/kernel.f32" --twin-depth "$tmp/twin.f32" | tee "$tmp/table.md"
diff="$(sed -n 's/.*max abs diff kernel vs twin: \([^ ]*\) m.*/\1/p' "$tmp/table.md")"
python3 -c "import sys; sys.exit(0 if float('$diff') <= 1e-2 else 1)" \
    || { echo "D_ref differs by $diff m (> 1e-2): not the same work" >&2; exit 1; }
