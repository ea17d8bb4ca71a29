#!/usr/bin/env bash
# The corner study: what breaks sub-pixel corners on images that are not area-sampled renders.
# tag36h11 and tagStandard41h12 rendered at random poses (tilt up to 40°, 640×480, f 700 px)
# and degraded one way at a time — blur, a PSF off the pixel, bilinear texture sampling (a tag
# PNG magnified), JPEG, a Bayer sensor, shot/read noise, vignetting, ink spread, bent paper, a
# lit or dark surround, tags of 20–80 px — and, per case, the corner RMS of libapriltag 3.3's
# corners, of vservo's edge fits and of what vservo uses (its per-tag choice), against the
# printed corners' projections. Deterministic (seeded).
#   bash scripts/corners_study.sh [POSES]   (default 24 poses per case; ~1 min per family)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins >&2
for family in tag36h11 tagStandard41h12; do
  "$CARGO_TARGET_DIR/release/vsbench" study --family "$family" --poses "${1:-24}"
  echo
done
