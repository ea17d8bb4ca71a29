#!/usr/bin/env bash
# Regenerates datasets/ with vservo's own renderer (deterministic: same files every run).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bin vsplan
V="$CARGO_TARGET_DIR/release/vsplan"
rm -rf datasets/paper datasets/large
"$V" dataset datasets/paper --scale 1 --fps 30 --duration 20
"$V" dataset datasets/large --scale 4 --fps 10 --duration 20
du -sh datasets/*
