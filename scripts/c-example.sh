#!/usr/bin/env bash
# The C API end to end: the committed header is what cbindgen generates, the staticlib builds
# for the host and for thumbv7em-none-eabihf, and examples/c/tile_loop.c, compiled with the
# system C compiler against the header, runs a small synthetic view tile by tile with the
# blend band and must give the depth `adr-mvs run` writes for it (within TOL metres).
#
# Then the same loop (examples/c/view_loop.c) cross-compiled with arm-none-eabi-gcc, linked
# with the bare-metal staticlib into a QEMU mps2-an500 image (examples/c/board/), runs a
# 64x32 view on the emulated Cortex-M7 and must give `adr-mvs run`'s depth on the portable
# path (the one the board compiles).
#
# Needs: cc, python3, cbindgen (`cargo install cbindgen --locked`), the thumbv7em-none-eabihf
# Rust target, arm-none-eabi-gcc with newlib (Debian gcc-arm-none-eabi
# libnewlib-arm-none-eabi) and qemu-system-arm; .ci/run installs them.
# Usage: scripts/c-example.sh [WORKDIR]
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
    examples/c/tile_loop.c examples/c/view_loop.c "$target_dir/release/libadr_mvs.a" -lm -lpthread -ldl \
    -o "$work/tile_loop"

echo "-- a 256x128 synthetic view: the C loop against adr-mvs run"
host="$target_dir/release/adr-mvs"
rm -rf "$work/data" "$work/host" "$work/host16" "$work/scene"
"$host" synth --scenes 1 --views 3 --width 256 --height 128 --seed 5 --out "$work/data" >/dev/null
printf '1\n1\n2 0 2\n' >"$work/data/pair.txt"
# The C loop's tiles (tile_loop.c: core 48, halo 24, overlap 12, sources +384) with the FPN
# in each tile, as adr_run_tile runs it, and the blob's f32 U-Net volumes, as the C API does.
"$host" run --data "$work/data" --out "$work/host" --no-pictures --tile-core 48 --halo 24 \
    --overlap 12 --source-extra 384 --features per-tile --volumes f32 2>/dev/null | tail -n 1
"$target_dir/release/examples/export_scene" "$work/data" 0 "$work/scene"
"$work/tile_loop" models/edge.f32.blob "$work/scene" "$work/c_depth.pfm"

compare() {
python3 - "$@" <<'PY'
"""Compare a PFM (bottom row first) with a PFM or a raw top-row-first f32 map."""
import struct
import sys

def read_pfm(path):
    with open(path, "rb") as f:
        if f.readline().strip() != b"Pf":
            sys.exit(f"{path}: not a one-channel PFM")
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        return (w, h), struct.unpack(("<" if scale < 0 else ">") + f"{w * h}f", f.read(4 * w * h))

def read_raw_top_first(path, size):
    w, h = size
    with open(path, "rb") as f:
        v = struct.unpack(f"<{w * h}f", f.read())
    return size, [x for y in range(h - 1, -1, -1) for x in v[y * w:(y + 1) * w]]

label = sys.argv[4]
size_a, a = read_pfm(sys.argv[1])
if sys.argv[2].endswith(".pfm"):
    size_b, b = read_pfm(sys.argv[2])
else:
    size_b, b = read_raw_top_first(sys.argv[2], size_a)
tol = float(sys.argv[3])
if size_a != size_b:
    sys.exit(f"sizes differ: adr-mvs run {size_a}, C {size_b}")
diff = [abs(x - y) for x, y in zip(a, b)]
if any(d != d for d in diff):
    sys.exit("a pixel is finite in one map and not in the other")
worst = max(diff)
same = sum(1 for d in diff if d == 0)
print(f"{label} against adr-mvs run: {size_a[0]}x{size_a[1]} px, max |difference| {worst:.3g} m, "
      f"{same} of {len(diff)} pixels identical (tolerance {tol})")
if worst > tol:
    sys.exit(f"{label}: the depth differs from adr-mvs run by {worst:.3g} m")
PY
}
compare "$work/host/Depths/scene000/1/000000.pfm" "$work/c_depth.pfm" "$TOL" "C tile loop (host)"

echo "-- the same with f16 U-Net volumes (ADR_VOLUMES_F16) against adr-mvs run --volumes f16"
"$host" run --data "$work/data" --out "$work/host16" --no-pictures --tile-core 48 --halo 24 \
    --overlap 12 --source-extra 384 --features per-tile --volumes f16 2>/dev/null | tail -n 1
"$work/tile_loop" models/edge.f32.blob "$work/scene" "$work/c_depth16.pfm" f16
compare "$work/host16/Depths/scene000/1/000000.pfm" "$work/c_depth16.pfm" "$TOL" \
    "C tile loop, f16 volumes (host)"

echo "-- the same loop on QEMU mps2-an500 (Cortex-M7): arm-none-eabi-gcc + the bare-metal staticlib"
board="$work/board"
rm -rf "$board"
mkdir -p "$board"
"$host" synth --scenes 1 --views 3 --width 64 --height 32 --seed 5 --out "$board/data" >/dev/null 2>&1
printf '1\n1\n2 0 2\n' >"$board/data/pair.txt"
"$target_dir/release/examples/export_scene" "$board/data" 0 "$board/scene" 2>/dev/null
python3 examples/c/board/scene_header.py "$board/scene/scene.txt" "$board/scene.h"
arm-none-eabi-gcc -mcpu=cortex-m7 -mthumb -mfloat-abi=hard -mfpu=fpv5-sp-d16 -O2 -std=c11 \
    -Wall -Wextra -Werror -ffreestanding -nostartfiles --specs=nosys.specs -Wl,-z,noexecstack \
    -T examples/c/board/board.ld -I capi/include -I examples/c -I examples/c/board -I "$board" \
    -DOUT_PATH="\"$board/board_depth.f32\"" -DBLOB_FILE="\"$PWD/models/edge.f32.blob\"" \
    -DIMAGES_FILE="\"$board/scene/images.f32\"" \
    -DMONO_DEPTH_FILE="\"$board/scene/mono_depth.f32\"" \
    -DMONO_NORMAL_FILE="\"$board/scene/mono_normal.f32\"" \
    examples/c/board/startup.c examples/c/board/board_main.c examples/c/view_loop.c \
    examples/c/board/inputs.S "$target_dir/thumbv7em-none-eabihf/release/libadr_mvs.a" -lgcc \
    -o "$board/board.elf"
arm-none-eabi-size "$board/board.elf"
timeout 300 qemu-system-arm -cpu cortex-m7 -machine mps2-an500 -nographic \
    -semihosting-config enable=on,target=native -kernel "$board/board.elf" </dev/null
ADR_MVS_ISA=portable "$host" run --data "$board/data" --out "$board/host" --no-pictures \
    --tile-core 16 --halo 8 --overlap 4 --source-extra 64 --features per-tile --volumes f32 \
    2>/dev/null | tail -n 1
compare "$board/host/Depths/scene000/1/000000.pfm" "$board/board_depth.f32" "$TOL" \
    "C tile loop on the Cortex-M7"
