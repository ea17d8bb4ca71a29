#!/usr/bin/env bash
# The whole test suite, from a fresh Debian 12 machine: installs what is missing, then
# runs every test (unit, integration, the binaries on the bundled data) in release mode,
# then the math core alone (no OpenCV, AprilTag or Rerun), then checks the formatting.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
LOG="$(mktemp)"
# Every test binary runs even when one fails; the exit status is the first failure's.
status=0
cargo test --release --locked --no-fail-fast -- --nocapture "$@" 2>&1 | tee "$LOG" || status=$?
# The core on its own: the library's unit tests and the tests that need no C library, built
# with the default features off (only nalgebra, serde and friends are compiled for it).
core=0
cargo test --release --locked --no-default-features --lib --test core_example --test closed_loop_ideal --test layers -- "$@" 2>&1 | tee -a "$LOG" || core=$?
((status)) || status=$core
# One formatting, kept (rustfmt.toml).
if cargo fmt --check >/dev/null 2>&1; then
  echo "test result: ok. 1 passed; 0 failed; (cargo fmt --check)" | tee -a "$LOG"
else
  echo "cargo fmt --check: these files are not formatted:" >&2
  cargo fmt --check -- -l >&2 || true
  echo "test result: FAILED. 0 passed; 1 failed; (cargo fmt --check)" | tee -a "$LOG"
  ((status)) || status=1
fi
# One closing line for the whole suite (cargo's last line is the doc-tests').
awk '/^test result:/ { for (i = 1; i <= NF; i++) { if ($(i+1) ~ /^passed/) p += $i; if ($(i+1) ~ /^failed/) f += $i } }
     END { printf "%d passed, %d failed\n", p, f }' "$LOG"
rm -f "$LOG"
exit "$status"
