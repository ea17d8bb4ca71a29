#!/usr/bin/env bash
# A long run, watched: the synthetic loop and the bundled video looped through the
# pipe, each with JSON lines and a .rrd, and the synthetic loop streamed with --connect to a
# real Rerun gRPC server on 127.0.0.1, for --frames frames (default 100 000; a day at 30
# frames/s is 2.6 million). Prints peak memory at each tenth, the latency p50/p99 of the first
# and last 10 % of frames, file sizes, lost frames, and whether the .rrd verifies.
# An MP4 as long as the run (the bundled clip looped, stream copy) runs too: the path that logs
# the video asset and a frame reference per frame.
#   bash scripts/soak.sh [--frames N] [--runs synthetic,video,mp4,connect]
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins
B="$CARGO_TARGET_DIR/release"
mkdir -p out/soak
[ -f out/plan.json ] || "$B/vsplan" fit datasets/paper/desired -o out/plan.json
python3 scripts/soak.py --bin "$B" --plan out/plan.json --video datasets/paper/current.mp4 --out out/soak "$@"
