#!/usr/bin/env bash
# The whole test suite, from a fresh Debian 12 machine: installs what is missing, then
# runs every test (unit, integration, the binaries on the bundled data) in release mode.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo test --release --locked -- --nocapture "$@"
