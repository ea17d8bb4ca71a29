#!/usr/bin/env bash
# ViSP's frames/s on a clip, the baseline of scripts/bench.sh: a ViSP user's tracking loop
# (scripts/visp/visp_track.cpp) — ViSP's own video reader (vpVideoReader, which in Debian's
# ViSP 3.5 reads through OpenCV's VideoCapture and converts to gray with vpImageConvert) and
# vpDetectorAprilTag (tag36h11, quad_decimate 2, ViSP's default thread count — 1 — no pose)
# on every frame.
# Installs Debian 12's libvisp-dev (ViSP 3.5.0 with its -dev dependencies: OpenCV, Eigen, GSL,
# Coin, ImageMagick headers…, about 140 packages) with apt if `pkg-config visp` does not find
# it, and compiles the program with g++ into $VSERVO_CACHE/visp (cached; rebuilt when the
# source changes).
# ViSP runs with OMP_WAIT_POLICY=passive unless the caller sets it: vpImageConvert's OpenMP
# threads otherwise spin for a core, and on a loaded machine that makes ViSP's reader 6–7×
# slower; the passive policy only ever helps ViSP, so the baseline is the stricter one.
# Usage: bash scripts/visp_bench.sh CLIP.mp4 [--threads N] [--decode-only]
#   prints one JSON line: {frames, seconds, fps, detected, decode_seconds, detect_seconds, …}
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 1 ] || { sed -n '2,15p' "$0" >&2; exit 2; }
if ! pkg-config --exists visp 2>/dev/null; then
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  echo "visp_bench: installing libvisp-dev (ViSP 3.5)" >&2
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends libvisp-dev >/dev/null
fi
SRC=scripts/visp/visp_track.cpp
OUT="${VSERVO_CACHE:-$HOME/.cache/vservo}/visp"
BIN="$OUT/visp_track-$(sha256sum "$SRC" | cut -c1-12)"
if [ ! -x "$BIN" ]; then
  mkdir -p "$OUT"
  rm -f "$OUT"/visp_track-*
  echo "visp_bench: compiling $SRC against ViSP $(pkg-config --modversion visp)" >&2
  # shellcheck disable=SC2046  # pkg-config's flags are several words
  g++ -O2 -o "$BIN.tmp" "$SRC" $(pkg-config --cflags --libs visp)
  mv "$BIN.tmp" "$BIN"
fi
OMP_WAIT_POLICY="${OMP_WAIT_POLICY:-passive}" exec "$BIN" "$@"
