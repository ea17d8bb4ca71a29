#!/usr/bin/env bash
# Lockstep over the pipe (the target: p50 <= 2 ms at 512², the transfer included):
# the bundled 512² clip decoded to gray frames, then written to `vsrun --video -` one frame
# at a time, each line read before the next frame. Prints p50/p90/p99. Then a plant on a
# clock of 1000 frames/s at 256² and 512² (vsbench's plain clips and plans, cached in
# $VSERVO_CACHE/bench): the frames answered within their 1 ms period, p50/p99.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins
B="$CARGO_TARGET_DIR/release"
mkdir -p out
[ -f out/plan.json ] || "$B/vsplan" fit datasets/paper/desired -o out/plan.json
python3 scripts/pipe_bench.py "$B/vsrun" out/plan.json datasets/paper/current.mp4
C="$VSERVO_CACHE/bench"
mkdir -p "$C"
for s in 256x256 512x512; do
  [ -s "$C/$s-plain.mp4" ] || "$B/vsbench" clip "$C/$s-plain.mp4" --size "$s" --scene plain --seconds 20 --fps 30
  [ -s "$C/plan-$s.json" ] || "$B/vsbench" plan "$C/plan-$s.json" --size "$s"
  python3 scripts/pipe_bench.py "$B/vsrun" "$C/plan-$s.json" "$C/$s-plain.mp4" --plant-fps 1000
done
