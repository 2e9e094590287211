#!/usr/bin/env bash
# The C API end to end: the committed header is what cbindgen generates, the staticlib builds
# for the host and for thumbv7em-none-eabihf, and examples/c/tile_loop.c, compiled with the
# system C compiler against the header, runs a small synthetic view tile by tile with the
# blend band and must give the depth `adr-mvs run` writes for it (within TOL metres).
#
# Needs: cc, python3, cbindgen (`cargo install cbindgen --locked`; .ci/run installs it) and
# the thumbv7em-none-eabihf Rust target. Usage: scripts/c-example.sh [WORKDIR]
set -euo pipefail
cd "$(dirname "$0")/.."

TOL="${TOL:-1e-4}"
work="${1:-$(mktemp -d)}"
mkdir -p "$work"
target_dir="${CARGO_TARGET_DIR:-target}"

echo "-- header: capi/include/adr_mvs.h is cbindgen's output"
cbindgen --quiet --config capi/cbindgen.toml --crate adr-mvs-capi --output "$work/adr_mvs.h" capi
if ! diff -u capi/include/adr_mvs.h "$work/adr_mvs.h"; then
    echo "c-example.sh: the committed header is stale; regenerate it with" >&2
    echo "  cbindgen --config capi/cbindgen.toml --crate adr-mvs-capi --output capi/include/adr_mvs.h capi" >&2
    exit 1
fi

echo "-- staticlib for the host and for thumbv7em-none-eabihf (no_std, panic = abort)"
cargo build --release --quiet -p adr-mvs-capi -p adr-mvs-host-sim
cargo build --release --quiet -p adr-mvs-capi --example export_scene
cargo build --release --quiet -p adr-mvs-capi --target thumbv7em-none-eabihf --no-default-features
ls -l "$target_dir/release/libadr_mvs.a" "$target_dir/thumbv7em-none-eabihf/release/libadr_mvs.a"
# Every function of the header is a global function of the bare-metal library
# (binutils-arm-none-eabi; objdump rather than nm, whose LLVM plugin trips over the LTO
# sections).
if command -v arm-none-eabi-objdump >/dev/null 2>&1; then
    defined="$(arm-none-eabi-objdump -t "$target_dir/thumbv7em-none-eabihf/release/libadr_mvs.a" 2>/dev/null |
        grep -E ' g +F ' | awk '{print $NF}')"
    for f in $(grep -oE '\badr_[a-z_]+\(' capi/include/adr_mvs.h | tr -d '(' | sort -u); do
        if ! grep -qx "$f" <<<"$defined"; then
            echo "c-example.sh: $f is not defined in the thumbv7em staticlib" >&2
            exit 1
        fi
    done
    echo "thumbv7em staticlib defines every function of the header"
fi

echo "-- examples/c/tile_loop.c with ${CC:-cc}"
"${CC:-cc}" -std=c11 -O2 -Wall -Wextra -Werror -pedantic -I capi/include \
    examples/c/tile_loop.c "$target_dir/release/libadr_mvs.a" -lm -lpthread -ldl \
    -o "$work/tile_loop"

echo "-- a 256x128 synthetic view: the C loop against adr-mvs run"
host="$target_dir/release/adr-mvs"
rm -rf "$work/data" "$work/host" "$work/scene"
"$host" synth --scenes 1 --views 3 --width 256 --height 128 --seed 5 --out "$work/data" >/dev/null
printf '1\n1\n2 0 2\n' >"$work/data/pair.txt"
"$host" run --data "$work/data" --out "$work/host" --no-pictures 2>/dev/null | tail -n 1
"$target_dir/release/examples/export_scene" "$work/data" 0 "$work/scene"
"$work/tile_loop" models/edge.f32.blob "$work/scene" "$work/c_depth.pfm"

python3 - "$work/host/Depths/scene000/1/000000.pfm" "$work/c_depth.pfm" "$TOL" <<'PY'
"""Compare the two depth maps pixel by pixel."""
import struct
import sys

def read_pfm(path):
    with open(path, "rb") as f:
        if f.readline().strip() != b"Pf":
            sys.exit(f"{path}: not a one-channel PFM")
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        return (w, h), struct.unpack(("<" if scale < 0 else ">") + f"{w * h}f", f.read(4 * w * h))

(size_a, a), (size_b, b) = read_pfm(sys.argv[1]), read_pfm(sys.argv[2])
tol = float(sys.argv[3])
if size_a != size_b:
    sys.exit(f"sizes differ: adr-mvs run {size_a}, C {size_b}")
diff = [abs(x - y) for x, y in zip(a, b)]
if any(d != d for d in diff):
    sys.exit("a pixel is finite in one map and not in the other")
worst = max(diff)
same = sum(1 for d in diff if d == 0)
print(f"C tile loop against adr-mvs run: {size_a[0]}x{size_a[1]} px, max |difference| {worst:.3g} m, "
      f"{same} of {len(diff)} pixels identical (tolerance {tol})")
if worst > tol:
    sys.exit(f"the C loop's depth differs from adr-mvs run by {worst:.3g} m")
PY
