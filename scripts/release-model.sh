#!/usr/bin/env bash
# Turn a training checkpoint into the committed model files:
#   models/<name>.safetensors            float export, BatchNorm folded (python -m adrmvs.export)
#   models/<name>.{f32,f16,int8}.blob    kernel blobs (quantize convert)
#   tests/golden/<name>*.safetensors     golden vectors of the trained model (make_goldens)
# Usage: scripts/release-model.sh train/runs/edge-s/calibrated.pt [name=edge]
set -euo pipefail
ckpt=${1:?usage: scripts/release-model.sh CHECKPOINT [NAME]}
name=${2:-edge}
root=$(cd "$(dirname "$0")/.." && pwd)
ckpt=$(cd "$(dirname "$ckpt")" && pwd)/$(basename "$ckpt")
cd "$root"
cargo build --release -q --bin adr-mvs --bin quantize
(cd train && PYTHONPATH=. python3 -m adrmvs.export --checkpoint "$ckpt" --out "../models/$name.safetensors")
for dt in f32 f16 int8; do
    target/release/quantize convert --in "models/$name.safetensors" --dtype "$dt" --out "models/$name.$dt.blob"
done
(cd train && PYTHONPATH=. python3 -m adrmvs.make_goldens --out ../tests/golden \
    --cli "$root/target/release/adr-mvs" --weights "../models/$name.safetensors")
ls -l models "tests/golden"
