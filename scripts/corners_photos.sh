#!/usr/bin/env bash
# Corners on real photographs, checked without truth (by default ../shared/photos beside the
# repository: three CC BY-SA 2.0 photos of tag36h11 tags from AprilTag's own tests, read in
# place, never committed here; any photos given as arguments too): for every tag, the homography of its four
# corners predicts where its border's inner edges are (the ring's boundary with each inner
# cell of the other shade); the image's mid-level crossings along their normals say where
# they are. Prints per photo the RMS of those offsets for libapriltag's corners and for
# vservo's, and which corners vservo used.
#   bash scripts/corners_photos.sh [IMAGES...]   (default: ../shared/photos/*.jpg)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins >&2
PHOTOS="${VSERVO_PHOTOS:-../shared/photos}"
if ! (($#)); then
  shopt -s nullglob
  set -- "$PHOTOS"/*.jpg
  if ! (($#)); then
    echo "corners_photos: no photographs in $PHOTOS (AprilTag's test photos; set VSERVO_PHOTOS or name images)" >&2
    exit 2
  fi
fi
python3 scripts/corners_photos.py --bin "$CARGO_TARGET_DIR/release" "$@"
