#!/usr/bin/env bash
# The whole test suite, from a fresh Debian 12 machine: installs what is missing, then
# runs every test (unit, integration, the binaries on the bundled data) in release mode.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
LOG="$(mktemp)"
# Every test binary runs even when one fails; the exit status is cargo's.
status=0
cargo test --release --locked --no-fail-fast -- --nocapture "$@" 2>&1 | tee "$LOG" || status=$?
# One closing line for the whole suite (cargo's last line is the doc-tests').
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     END { printf "%d passed, %d failed\n", p, f }' "$LOG"
rm -f "$LOG"
exit "$status"
