#!/usr/bin/env bash
# A twin checkpoint or export on the standard test preset, scored as `adr-mvs eval` scores
# everything: the model-card rows of models without a kernel blob (the "w/o DRP" ablation)
# and the twin side of a released model.
#
#   scripts/twin-preset.sh CHECKPOINT_OR_SAFETENSORS OUT [THREADS=2]
#
# Writes OUT/Depths (D_ref per reference view, whole image) and OUT.json (eval's metrics).
set -euo pipefail
model=${1:?usage: scripts/twin-preset.sh CHECKPOINT_OR_SAFETENSORS OUT [THREADS]}
out=${2:?usage: scripts/twin-preset.sh CHECKPOINT_OR_SAFETENSORS OUT [THREADS]}
threads=${3:-2}
root=$(cd "$(dirname "$0")/.." && pwd)
model=$(cd "$(dirname "$model")" && pwd)/$(basename "$model")
mkdir -p "$out"
out=$(cd "$out" && pwd)
cd "$root"
cli=target/release/adr-mvs
cargo build --release -q --bin adr-mvs
[ -d data/test-preset ] || $cli synth --preset test --out data/test-preset >/dev/null
case "$model" in
    *.safetensors) src=(--weights "$model") ;;
    *) src=(--checkpoint "$model") ;;
esac
(cd train && PYTHONPATH=. python3 -m adrmvs.predict --data ../data/test-preset "${src[@]}" \
    --out "$out" --threads "$threads" | tail -1)
$cli eval --pred "$out" --gt data/test-preset --json "$out.json" | tail -3
