#!/usr/bin/env bash
# The whole-frame search at 1080p at the peer's pace (the target: p50 <= 10 ms, max <= 33 ms):
# scripts/bench.sh's 1920×1080 cluttered clip (rendered by it, or here if missing) decoded to
# gray, played in lockstep over the pipe to vsrun, every frame searched in full (--no-track),
# then tracking with the tag covered 10 frames every 90. Prints p50/p99/max per run.
# Usage: bash scripts/fullframe_bench.sh [SIZE] [-- extra vsrun flags]   (SIZE default 1920x1080)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
SIZE="${1:-1920x1080}"
shift || true
[ "${1:-}" = "--" ] && shift
cargo build --release --locked --bins >&2
B="$CARGO_TARGET_DIR/release"
C="$VSERVO_CACHE/bench"
mkdir -p "$C"
f="$C/$SIZE-clutter.mp4"
[ -s "$f" ] || "$B/vsbench" clip "$f" --size "$SIZE" --scene clutter --seconds 20 --fps 30
[ -s "$C/plan-$SIZE.json" ] || "$B/vsbench" plan "$C/plan-$SIZE.json" --size "$SIZE"
cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
echo "machine: $(nproc) cores, $cpu; $(date +%F)"
python3 scripts/fullframe_bench.py "$B/vsrun" "$C/plan-$SIZE.json" "$f" "$@"
