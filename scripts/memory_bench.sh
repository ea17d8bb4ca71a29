#!/usr/bin/env bash
# Peak memory of `vsrun --video X --save out.rrd` against the video file's size: the bundled
# 512² clip (601 frames) re-encoded by ffmpeg at about 1 MB and, with sensor-like noise and
# fine quantisation, at about 100 MB — the same frames, the same run, only the bytes differ.
# Twice: H.264 without B-frames (the recording holds the samples as a Rerun VideoStream) and
# with B-frames (which the viewer's stream cannot take: the asset while the file is at most
# 4 MiB, JPEG images beyond). Prints, per clip, its size, what the recording holds, peak RSS
# (GNU time's maximum resident set size) and the run's frames/s; then the growth from the
# small to the large clip. Clips cached in $VSERVO_CACHE/memory.
# Usage: bash scripts/memory_bench.sh
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bin vsrun --bin vsplan >&2
B="$CARGO_TARGET_DIR/release"
C="$VSERVO_CACHE/memory"
mkdir -p "$C" out
[ -f out/plan.json ] || "$B/vsplan" fit datasets/paper/desired -o out/plan.json >&2
SRC=datasets/paper/current.mp4
enc() { [ -s "$C/$1.mp4" ] || ffmpeg -v error -y -i "$SRC" "${@:2}" -pix_fmt yuv420p "$C/$1.mp4"; }
enc small-nob -c:v libx264 -bf 0 -b:v 400k
enc large-nob -vf noise=alls=6:allf=t -c:v libx264 -preset ultrafast -bf 0 -qp 6
enc small-b -c:v libx264 -bf 2 -b:v 400k
enc large-b -vf noise=alls=6:allf=t -c:v libx264 -preset ultrafast -bf 2 -qp 6
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), load $(cut -d' ' -f1-3 /proc/loadavg)"
printf '| clip | file (MB) | recording holds | peak RSS (MB) | frames/s |\n|---|---|---|---|---|\n'
declare -A RSS
for k in small-nob large-nob small-b large-b; do
  f="$C/$k.mp4"
  /usr/bin/time -f '%M' -o "$T/rss" "$B/vsrun" --plan out/plan.json --video "$f" --save "$T/run.rrd" --stats "$T/stats.json" 2>/dev/null
  RSS[$k]=$(cat "$T/rss")
  holds=$(rerun rrd print "$T/run.rrd" | awk '/ - \/world\/camera\/image - /' | grep -o 'VideoStream:sample\|AssetVideo:blob\|EncodedImage:blob' | sort | uniq -c | awk '{printf "%s%s", sep, $2; sep=", "}')
  fps=$(python3 -c "import json,sys; print(f\"{json.load(open(sys.argv[1]))['frames_per_sec']:.0f}\")" "$T/stats.json")
  size=$(stat -c %s "$f")
  printf '| %s | %.1f | %s | %.1f | %s |\n' "$k" "$(echo "$size / 1000000" | bc -l)" "${holds:-nothing}" "$(echo "${RSS[$k]} / 1024" | bc -l)" "$fps"
done
for p in nob b; do
  printf 'growth small → large, %s: %+.1f MB\n' "$( [ $p = nob ] && echo 'no B-frames (VideoStream)' || echo 'B-frames (asset → images)')" \
    "$(echo "(${RSS[large-$p]} - ${RSS[small-$p]}) / 1024" | bc -l)"
done
