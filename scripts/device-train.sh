#!/usr/bin/env bash
# Train the PyTorch twin on a GPU machine in one command. That machine has PyTorch but no
# Rust toolchain and no network.
#
#   scripts/device-train.sh --out DIR [--bin PATH] [--name NAME] [--config edge|paper]
#                           [--init CKPT | --resume RUN_DIR] [--steps N] [--minutes M]
#                           [--crop H W] [--scenes N] [--size W H] [--threads T]
#                           [--device auto|cuda|cpu] [--lr LR]
#
# 1. Synthesise the training scenes with a copied release `adr-mvs` binary into a temporary
#    folder. The binary defaults to target/release/adr-mvs. Seed 1, as in train/README.md;
#    `--scenes` defaults to 64, `--size` to the binary's 768 x 384.
# 2. Train with `python3 -m adrmvs.train` on `--device` (default `auto`: the GPU if PyTorch
#    sees one). Three starts are possible:
#    - from scratch;
#    - from `--init CKPT`, which takes the weights and a fresh optimiser;
#    - resuming `--resume RUN_DIR`, an earlier output of this script, copied into DIR first.
#    Training stops with a checkpoint after `--minutes` (default 6) or at `--steps` (default
#    100000, so the time decides). The same command on the same DIR resumes.
# 3. Leave DIR/NAME/last.pt and DIR/NAME/log.jsonl. Intermediate checkpoints are removed, and
#    the script fails if any file left is 16 MiB or more.
#
# The defaults fit a 9-minute device command: synthesis takes a minute or two on 16 cores,
# training 6 minutes, and start and save the rest. Without a GPU, a tiny run checks the
# whole path on the CPU, for example:
#   scripts/device-train.sh --out /tmp/dt --device cpu --scenes 2 --size 256 128 \
#       --crop 64 128 --steps 3 --minutes 2
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)

out="" bin="$root/target/release/adr-mvs" name="device" config="edge" init="" resume=""
steps=100000 minutes=6 crop_h=128 crop_w=256 scenes=64 size_w="" size_h="" threads=""
device="auto" lr="1e-3"
while [ $# -gt 0 ]; do
    case "$1" in
        --out) out="$2"; shift 2 ;;
        --bin) bin="$2"; shift 2 ;;
        --name) name="$2"; shift 2 ;;
        --config) config="$2"; shift 2 ;;
        --init) init="$2"; shift 2 ;;
        --resume) resume="$2"; shift 2 ;;
        --steps) steps="$2"; shift 2 ;;
        --minutes) minutes="$2"; shift 2 ;;
        --crop) crop_h="$2"; crop_w="$3"; shift 3 ;;
        --scenes) scenes="$2"; shift 2 ;;
        --size) size_w="$2"; size_h="$3"; shift 3 ;;
        --threads) threads="$2"; shift 2 ;;
        --device) device="$2"; shift 2 ;;
        --lr) lr="$2"; shift 2 ;;
        *) echo "device-train.sh: unknown argument $1" >&2; exit 2 ;;
    esac
done
if [ -z "$out" ]; then
    echo "device-train.sh: --out DIR is required" >&2
    exit 2
fi
if [ -n "$init" ] && [ -n "$resume" ]; then
    echo "device-train.sh: give --init or --resume, not both" >&2
    exit 2
fi
if [ ! -x "$bin" ]; then
    echo "device-train.sh: no adr-mvs binary at $bin (build it with cargo build --release, then copy it along)" >&2
    exit 2
fi
threads=${threads:-$(nproc)}
mkdir -p "$out"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

start=$(date +%s)
echo "== synthesising $scenes training scenes ($(date -u +%H:%M:%S))"
size_args=()
if [ -n "$size_w" ]; then size_args=(--width "$size_w" --height "$size_h"); fi
"$bin" synth --out "$work/synth-train" --scenes "$scenes" --seed 1 "${size_args[@]}" >/dev/null
echo "   done in $(( $(date +%s) - start )) s"

if [ -n "$resume" ]; then
    mkdir -p "$out/$name"
    cp "$resume"/last.pt "$resume"/log.jsonl "$out/$name/"
fi
init_args=()
if [ -n "$init" ]; then init_args=(--init "$init"); fi

echo "== training $config on $device for at most $minutes min ($(date -u +%H:%M:%S))"
(
    cd train
    python3 -c "import torch; print('   torch', torch.__version__, 'cuda', torch.cuda.is_available(), torch.cuda.get_device_name(0) if torch.cuda.is_available() else '')"
    # Checkpoints only at the end (or when the time is up): no intermediate files to prune
    # mid-run.
    python3 -m adrmvs.train --data "$work/synth-train" --name "$name" --runs-root "$out" \
        --config "$config" --steps "$steps" --crop "$crop_h" "$crop_w" --lr "$lr" \
        --ckpt-every 1000000 --val-every 1000000 --threads "$threads" --device "$device" \
        --max-minutes "$minutes" "${init_args[@]}"
)

rm -f "$out/$name"/ckpt_*.pt
limit=$((16 * 1024 * 1024))
status=0
for f in "$out/$name"/*; do
    bytes=$(stat -c %s "$f")
    echo "   $(basename "$f"): $bytes bytes"
    if [ "$bytes" -ge "$limit" ]; then
        echo "device-train.sh: $f is 16 MiB or more" >&2
        status=1
    fi
done
python3 - "$out/$name/log.jsonl" <<'PY'
import json, sys
recs = [json.loads(l) for l in open(sys.argv[1])]
steps = [r for r in recs if "loss" in r]
dev = next((r.get("device") for r in reversed(recs) if "device" in r), "?")
if steps:
    last = steps[-1]
    print(f"   device {dev}: step {last['step']}, loss {last['loss']:.3f}, "
          f"{last['elapsed_s']:.0f} s of training in this piece")
PY
echo "== done in $(( $(date +%s) - start )) s: $out/$name"
exit $status
