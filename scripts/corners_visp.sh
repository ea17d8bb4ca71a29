#!/usr/bin/env bash
# ViSP's AprilTag benchmark as a development set (Debian visp-images-data, installed here if
# missing, 75 MB): per family, vservo's and libapriltag's corner RMS against the corners
# projected from the poses in cMo_*.txt with ViSP's test camera and tag sizes (the
# corners_*.txt beside them are libapriltag's own detections, not truth).
#   bash scripts/corners_visp.sh
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
D=/usr/share/visp-images-data/ViSP-images/AprilTag/benchmark/640x480
if [ ! -d "$D" ]; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "corners_visp: installing visp-images-data" >&2
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends visp-images-data >/dev/null
fi
cargo build --release --locked --bins >&2
python3 scripts/corners_visp.py --bin "$CARGO_TARGET_DIR/release" --data "$D"
