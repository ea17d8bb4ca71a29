#!/usr/bin/env bash
# Lockstep over the pipe (the target: p50 <= 2 ms at 512², the transfer included):
# the bundled 512² clip decoded to gray frames, then written to `vsrun --video -` one frame
# at a time, each line read before the next frame. Prints p50/p90/p99.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins
B="$CARGO_TARGET_DIR/release"
mkdir -p out
[ -f out/plan.json ] || "$B/vsplan" fit datasets/paper/desired -o out/plan.json
python3 scripts/pipe_bench.py "$B/vsrun" out/plan.json datasets/paper/current.mp4
