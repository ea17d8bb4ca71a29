#!/usr/bin/env bash
# Corners on real photographs, checked without truth (datasets/photos: three CC BY-SA photos
# of tag36h11 tags from AprilTag's own tests): for every tag, the homography of its four
# corners predicts where its border's inner edges are (the ring's boundary with each inner
# cell of the other shade); the image's mid-level crossings along their normals say where
# they are. Prints per photo the RMS of those offsets for libapriltag's corners and for
# vservo's, and which corners vservo used.
#   bash scripts/corners_photos.sh [IMAGES...]   (default: datasets/photos/*.jpg)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins >&2
if (($#)); then set -- "$@"; else set -- datasets/photos/*.jpg; fi
python3 scripts/corners_photos.py --bin "$CARGO_TARGET_DIR/release" "$@"
