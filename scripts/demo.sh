#!/usr/bin/env bash
# The main job on the bundled data, from a fresh Debian 12 machine: installs what is
# missing, builds, fits the plan from the bundled desired images, and runs the controller
# on the bundled current video and on the synthetic closed loop. Results in out/:
#   out/plan.json, out/plan.rrd, out/video.jsonl, out/video.rrd, out/synthetic.jsonl, out/synthetic.rrd
# and vsplan, vsrun installed on the PATH (~/.cargo/bin).
# Open a recording with:  rerun out/video.rrd   (the Rerun CLI is in ~/.cache/vservo/venv/bin)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins
# vsplan and vsrun on the PATH (~/.cargo/bin): the build above, copied (nothing is compiled again).
cargo install --path . --locked --force --quiet --bin vsplan --bin vsrun
B="$CARGO_TARGET_DIR/release"
mkdir -p out
"$B/vsplan" fit datasets/paper/desired -o out/plan.json --save out/plan.rrd
"$B/vsrun" --plan out/plan.json --video datasets/paper/current.mp4 --jsonl out/video.jsonl --save out/video.rrd
"$B/vsrun" --plan out/plan.json --synthetic --jsonl out/synthetic.jsonl --save out/synthetic.rrd
echo "demo: done; open a recording with: $VSERVO_CACHE/venv/bin/rerun out/video.rrd"
