#!/usr/bin/env bash
# Build the board example and run it under QEMU (mps2-an500, Cortex-M7). Installs nothing:
# needs the thumbv7em-none-eabihf Rust target and qemu-system-arm (Debian: qemu-system-arm).
# Exits non-zero when a check fails, the program faults or panics, or it runs past the timeout.
set -euo pipefail
cd "$(dirname "$0")"

# The three network tiles take about 8 G instructions each: about a minute each under QEMU on the
# 2-core VM.
TIMEOUT_S="${TIMEOUT_S:-900}"
# Fewest passed checks a good run may report: every line `Report::check`/`within` records in a
# passing run of `checks::CHECKS` (firmware/src/checks.rs): camera validation 7, homography 3
# (source views), depth to normal 4 (maps), weight dot products 3 (dtypes), operator chain 3 x
# 10 (blob parse, 7 stages, arena run, corrupted copy), arena sizing 3, network tile 3 x 6
# (blob, D_ref, stage depths, stage ranges, confidence, arena; f16, int8, mixed) = 68. A tally below it means
# checks were dropped or stopped early; raise it when a check is added.
MIN_PASSED=68
# Most emulated instructions one network tile may take: the board's benchmark. The checks
# compare values only, so a speed change built for the host's vectors once made the tile 25 %
# slower here unnoticed (docs/firmware.md, "A regression caught late"). 8.31 G on 2026-12-22
# with rustc 1.95; the limit leaves 8 % for toolchain drift. Raise it only with a reason in
# docs/firmware.md.
MAX_TILE_INSTRUCTIONS="${MAX_TILE_INSTRUCTIONS:-9000000000}"
ELF="${CARGO_TARGET_DIR:-target}/thumbv7em-none-eabihf/release/adr-mvs-firmware"

if ! command -v qemu-system-arm >/dev/null 2>&1; then
    echo "run.sh: qemu-system-arm not found (Debian: apt-get install qemu-system-arm)" >&2
    exit 2
fi

cargo build --release --quiet

# Flash (code + read-only data) and RAM use of the image.
if command -v arm-none-eabi-size >/dev/null 2>&1; then
    arm-none-eabi-size -A "$ELF" | grep -E '^(section|\.vector_table|\.text|\.rodata|\.data|\.bss|\.uninit|\.psram) '
elif command -v llvm-size >/dev/null 2>&1; then
    llvm-size -A "$ELF" | grep -E '^(section|\.vector_table|\.text|\.rodata|\.data|\.bss|\.uninit|\.psram) '
fi

log="$(mktemp)"
trap 'rm -f "$log"' EXIT
set +e
# -icount shift=0: virtual time advances 1 ns per instruction, so the firmware's SysTick
# clock counts instructions (src/clock.rs).
timeout "$TIMEOUT_S" qemu-system-arm -cpu cortex-m7 -machine mps2-an500 -nographic -icount shift=0 \
    -semihosting-config enable=on,target=native -kernel "$ELF" </dev/null | tee "$log"
status="${PIPESTATUS[0]}"
set -e

if [ "$status" -eq 124 ]; then
    echo "run.sh: no exit within ${TIMEOUT_S}s (hang)" >&2
    exit 124
fi
if [ "$status" -ne 0 ]; then
    echo "run.sh: firmware exited with status $status" >&2
    exit "$status"
fi
# A clean exit must also have printed the tally with no failures and at least MIN_PASSED passes.
tally="$(grep -E '^[0-9]+ passed, 0 failed$' "$log" | tail -n 1 || true)"
if [ -z "$tally" ]; then
    echo "run.sh: no '<N> passed, 0 failed' line" >&2
    exit 1
fi
passed="${tally%% *}"
if [ "$passed" -lt "$MIN_PASSED" ]; then
    echo "run.sh: only $passed checks passed, want at least $MIN_PASSED" >&2
    exit 1
fi
# Every network tile within the instruction budget (QEMU -icount counts; load does not move them).
tiles=0
while read -r n; do
    tiles=$((tiles + 1))
    if [ "$n" -gt "$MAX_TILE_INSTRUCTIONS" ]; then
        echo "run.sh: a network tile took $n instructions, above MAX_TILE_INSTRUCTIONS=$MAX_TILE_INSTRUCTIONS" >&2
        exit 1
    fi
done < <(grep -oE 'instructions for the tile: [0-9]+' "$log" | grep -oE '[0-9]+$')
if [ "$tiles" -eq 0 ]; then
    echo "run.sh: no 'instructions for the tile' line" >&2
    exit 1
fi
echo "run.sh: $tiles network tiles within $MAX_TILE_INSTRUCTIONS instructions each"
