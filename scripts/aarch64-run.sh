#!/usr/bin/env bash
# `adr-mvs run` built for aarch64-unknown-linux-gnu and run under qemu-aarch64 (the NEON
# variant), against the same run on this x86-64 host, on one reference view of a small
# synthetic scene. Fails when any depth or confidence pixel differs by more than TOL.
#
# Needs: rustup target aarch64-unknown-linux-gnu, aarch64-linux-gnu-gcc (Debian
# gcc-aarch64-linux-gnu, libc6-dev-arm64-cross) and qemu-aarch64 (Debian qemu-user); .ci/run
# installs them. Usage: scripts/aarch64-run.sh [WORKDIR]
set -euo pipefail
cd "$(dirname "$0")/.."

# Depth (m) and confidence: the two builds run different vector code (AVX2 + FMA or the
# portable path here, NEON there); float reassociation moves a pixel by well under a
# millimetre (docs/performance.md), a wrong kernel by metres.
TOL="${TOL:-1e-3}"
work="${1:-$(mktemp -d)}"
mkdir -p "$work"

export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER="${CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER:-aarch64-linux-gnu-gcc}"
cargo build --release --quiet -p adr-mvs-host-sim
cargo build --release --quiet -p adr-mvs-host-sim --target aarch64-unknown-linux-gnu
target_dir="${CARGO_TARGET_DIR:-target}"
host="$target_dir/release/adr-mvs"
arm="$target_dir/aarch64-unknown-linux-gnu/release/adr-mvs"

# 256 x 128, 3 views; only the middle view as reference (pair.txt), so QEMU's user mode,
# about 80 times slower than the host, takes about a minute.
rm -rf "$work/data" "$work/x86_64" "$work/aarch64"
"$host" synth --scenes 1 --views 3 --width 256 --height 128 --seed 5 --out "$work/data" >/dev/null
printf '1\n1\n2 0 2\n' >"$work/data/pair.txt"

"$host" run --data "$work/data" --out "$work/x86_64" --no-pictures --threads 2 | tail -n 2
qemu-aarch64 -L /usr/aarch64-linux-gnu "$arm" run --data "$work/data" --out "$work/aarch64" \
    --no-pictures --threads 2 | tail -n 2

python3 - "$work/x86_64" "$work/aarch64" "$TOL" <<'EOF'
"""Compare every PFM of the two output trees pixel by pixel."""
import os
import struct
import sys

def read_pfm(path):
    with open(path, "rb") as f:
        if f.readline().strip() != b"Pf":
            sys.exit(f"{path}: not a one-channel PFM")
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        n = w * h
        return struct.unpack(("<" if scale < 0 else ">") + f"{n}f", f.read(4 * n))

a_root, b_root, tol = sys.argv[1], sys.argv[2], float(sys.argv[3])
compared, worst = 0, 0.0
for root, _, files in os.walk(a_root):
    for name in sorted(files):
        if not name.endswith(".pfm"):
            continue
        a_path = os.path.join(root, name)
        rel = os.path.relpath(a_path, a_root)
        b_path = os.path.join(b_root, rel)
        if not os.path.exists(b_path):
            sys.exit(f"{rel}: written on x86-64, missing on aarch64")
        a, b = read_pfm(a_path), read_pfm(b_path)
        if len(a) != len(b):
            sys.exit(f"{rel}: {len(a)} pixels on x86-64, {len(b)} on aarch64")
        diff = [abs(x - y) for x, y in zip(a, b)]
        if any(d != d for d in diff):
            sys.exit(f"{rel}: a pixel is finite on one machine and not on the other")
        d_max = max(diff)
        changed = sum(1 for d in diff if d > 0)
        print(f"{rel}: max |x86-64 - aarch64| {d_max:.3g}, {changed} of {len(diff)} pixels differ")
        worst = max(worst, d_max)
        compared += 1
if compared == 0:
    sys.exit("no PFM outputs to compare")
if worst > tol:
    sys.exit(f"aarch64 differs from x86-64 by {worst:.3g}, above {tol}")
print(f"aarch64 run matches x86-64: {compared} maps, max difference {worst:.3g} (tolerance {tol})")
EOF
