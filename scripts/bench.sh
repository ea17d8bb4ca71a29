#!/usr/bin/env bash
# Speed of vsrun against decoding alone, on the same frames, in one run:
#   1. renders benchmark clips with vservo's own renderer (vsbench clip; H.264 MP4, 20 s at
#      30 fps, the tag on the bundled dataset's current path): 512² plain and cluttered,
#      1280×720 and 1920×1080 cluttered — cached in $VSERVO_CACHE/bench;
#   2. per clip: frames/s of decoding only (vsbench decode: an OpenCV read loop in Rust), of
#      vsrun with no outputs and of vsrun with JSON lines + .rrd, their ratios to decoding,
#      and vsrun's p50/p99 latency from frame decoded to command (tracking frames and
#      full-frame frames apart), best of REPEAT runs (default 3) for each figure;
#   2b. per clip, the ViSP baseline (scripts/visp_bench.sh: ViSP 3.5's vpVideoReader and
#      vpDetectorAprilTag, tag36h11, quad_decimate 2, its default one thread, on every frame;
#      installs libvisp-dev if missing): its frames/s, its reader's alone, and vsrun with
#      outputs against it (×ViSP), best of REPEAT runs; VSERVO_BENCH_VISP=0 leaves it out;
#   3. a 1080p rosbag2 (MCAP, mono8 Image + CameraInfo; written once by `vsrun --record-bag
#      --record-bag-images` from the 1080p clip, cached): frames/s of reading the bag alone
#      (vsbench decode BAG: storage, CDR, gray) and of `vsrun --bag` with JSON lines + .rrd.
# Speed only: each clip size gets its plan from `vsbench plan` (its camera, the desired corners
# projected exactly).
# Usage: bash scripts/bench.sh [REPEAT]
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
REPEAT="${1:-3}"
cargo build --release --locked --bins >&2
B="$CARGO_TARGET_DIR/release"
C="$VSERVO_CACHE/bench"
mkdir -p "$C"

CLIPS=("512x512 plain" "512x512 clutter" "1280x720 clutter" "1920x1080 clutter")
for spec in "${CLIPS[@]}"; do
  set -- $spec
  f="$C/$1-$2.mp4"
  [ -s "$f" ] || "$B/vsbench" clip "$f" --size "$1" --scene "$2" --seconds 20 --fps 30
  [ -s "$C/plan-$1.json" ] || "$B/vsbench" plan "$C/plan-$1.json" --size "$1"
done

T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
for spec in "${CLIPS[@]}"; do
  set -- $spec
  f="$C/$1-$2.mp4"
  for r in $(seq "$REPEAT"); do
    "$B/vsbench" decode "$f" > "$T/$1-$2.decode.$r.json"
    "$B/vsrun" --plan "$C/plan-$1.json" --video "$f" --stats "$T/$1-$2.bare.$r.json" 2>/dev/null || { echo "bench: vsrun failed on $f (run it by hand to see why)" >&2; exit 1; }
    "$B/vsrun" --plan "$C/plan-$1.json" --video "$f" --jsonl "$T/cmd.jsonl" --save "$T/run.rrd" --stats "$T/$1-$2.full.$r.json" 2>/dev/null || { echo "bench: vsrun failed on $f" >&2; exit 1; }
    if [ "${VSERVO_BENCH_VISP:-1}" != 0 ]; then
      bash scripts/visp_bench.sh "$f" > "$T/$1-$2.visp.$r.json"
      bash scripts/visp_bench.sh "$f" --decode-only > "$T/$1-$2.vispread.$r.json"
    fi
  done
done

# The 1080p clip as a bag (vservo writes it here: a benchmark input, not a test of the reader).
BAG="$C/1920x1080-clutter-bag"
if [ ! -s "$BAG/metadata.yaml" ]; then
  rm -rf "$BAG"
  "$B/vsrun" --plan "$C/plan-1920x1080.json" --video "$C/1920x1080-clutter.mp4" --record-bag "$BAG" --record-bag-images 2>/dev/null
fi
for r in $(seq "$REPEAT"); do
  "$B/vsbench" decode "$BAG" > "$T/bag.decode.$r.json"
  "$B/vsrun" --plan "$C/plan-1920x1080.json" --bag "$BAG" --jsonl "$T/cmd.jsonl" --save "$T/run.rrd" --stats "$T/bag.full.$r.json" 2>/dev/null || { echo "bench: vsrun --bag failed on $BAG" >&2; exit 1; }
done

python3 - "$T" "$REPEAT" "${CLIPS[@]}" <<'PY'
import json, sys, os, platform
d, rep, clips = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
load = lambda n: json.load(open(os.path.join(d, n)))
ms = lambda us: "–" if us is None else f"{us / 1000:.2f}"
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.processor())
print(f"machine: {os.cpu_count()} cores, {cpu}; best of {rep} runs per figure; 600 frames per clip")
print("| clip | decode only | vsrun, no outputs | vsrun, JSONL + .rrd | ratio (no outputs / with outputs) | tag found in window | p50 / p99 decoded→command, window (ms) | p50 / p99, full frame (ms) |")
print("|---|---|---|---|---|---|---|---|")
for c in clips:
    size, scene = c.split()
    k = f"{size}-{scene}"
    dec = max(load(f"{k}.decode.{r}.json")["frames_per_sec"] for r in range(1, rep + 1))
    bare = [load(f"{k}.bare.{r}.json") for r in range(1, rep + 1)]
    full = [load(f"{k}.full.{r}.json") for r in range(1, rep + 1)]
    fb = max(x["frames_per_sec"] for x in bare)
    ff = max(x["frames_per_sec"] for x in full)
    best = max(full, key=lambda x: x["frames_per_sec"])
    lw = min((x["latency_window"]["p99_us"] or 1e18, x) for x in full)[1]["latency_window"]
    lf = best["latency_full"]
    print(f"| {size.replace('x', '×')} {scene} | {dec:.0f} fps | {fb:.0f} fps | {ff:.0f} fps | {fb / dec:.2f}× / {ff / dec:.2f}× | {best['found_by_window']} / {best['frames']} "
          f"| {ms(lw['p50_us'])} / {ms(lw['p99_us'])} | {ms(lf['p50_us'])} / {ms(lf['p99_us'])} ({lf['frames']} frames) |")
bd = max(load(f"bag.decode.{r}.json")["frames_per_sec"] for r in range(1, rep + 1))
bf = max(load(f"bag.full.{r}.json")["frames_per_sec"] for r in range(1, rep + 1))
print()
print(f"1920×1080 rosbag2 (MCAP, mono8): reading the bag alone {bd:.0f} fps; vsrun --bag with JSONL + .rrd {bf:.0f} fps ({bf / bd:.2f}×)")
print()
print("per-frame cost of each stage, µs (vsrun with JSONL + .rrd, best run):")
for c in clips:
    size, scene = c.split()
    k = f"{size}-{scene}"
    best = max((load(f"{k}.full.{r}.json") for r in range(1, rep + 1)), key=lambda x: x["frames_per_sec"])
    p = best["profile"]
    print(f"  {size} {scene}: " + ", ".join(f"{n} {p[n]['mean_us']:.0f}" for n in ["decode", "wait", "detect_window", "detect_full", "control", "handoff", "jsonl", "viz"]))
if os.path.exists(os.path.join(d, clips[0].replace(" ", "-") + ".visp.1.json")):
    print()
    print("against ViSP 3.5 (vpVideoReader + vpDetectorAprilTag on every frame, tag36h11, quad_decimate 2, 1 thread; best of each):")
    print("| clip | decode only | vsrun, JSONL + .rrd | ViSP | ×ViSP | ViSP's reader alone | ViSP's detector, ms a frame | ViSP found the tag |")
    print("|---|---|---|---|---|---|---|---|")
    for c in clips:
        size, scene = c.split()
        k = f"{size}-{scene}"
        dec = max(load(f"{k}.decode.{r}.json")["frames_per_sec"] for r in range(1, rep + 1))
        ff = max(load(f"{k}.full.{r}.json")["frames_per_sec"] for r in range(1, rep + 1))
        vis = max((load(f"{k}.visp.{r}.json") for r in range(1, rep + 1)), key=lambda x: x["fps"])
        vread = max(load(f"{k}.vispread.{r}.json")["fps"] for r in range(1, rep + 1))
        print(f"| {size.replace('x', '×')} {scene} | {dec:.0f} fps | {ff:.0f} fps | {vis['fps']:.1f} fps | {ff / vis['fps']:.1f}× "
              f"| {vread:.0f} fps | {1000 * vis['detect_seconds'] / vis['frames']:.2f} | {vis['detected']} / {vis['frames']} |")
PY
