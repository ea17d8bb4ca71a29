#!/usr/bin/env bash
# Per-frame time of each stage of vsrun with JSON lines + .rrd, on the benchmark clips of
# scripts/bench.sh (512² plain and 1920×1080 clutter; rendered by vsbench clip, cached in
# $VSERVO_CACHE/bench): the median over REPEAT runs (default 3) of each stage's mean from
# `--stats`. The stages run on three threads (decoder, command's path, writers), so they
# overlap; "sinks" is the command's hand-off to them (with any wait for the Rerun logger).
# The edge fit ("refine") is inside the detector: it is the window search's time less that of
# the same runs with `--no-edge-fit` (libapriltag's corners alone).
# Usage: bash scripts/stage_profile.sh [REPEAT]
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
REPEAT="${1:-3}"
cargo build --release --locked --bin vsrun --bin vsbench >&2
B="$CARGO_TARGET_DIR/release"
C="$VSERVO_CACHE/bench"
mkdir -p "$C"
CLIPS=("512x512 plain" "1920x1080 clutter")
for spec in "${CLIPS[@]}"; do
  set -- $spec
  [ -s "$C/$1-$2.mp4" ] || "$B/vsbench" clip "$C/$1-$2.mp4" --size "$1" --scene "$2" --seconds 20 --fps 30 >&2
  [ -s "$C/plan-$1.json" ] || "$B/vsbench" plan "$C/plan-$1.json" --size "$1" >&2
done
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
for spec in "${CLIPS[@]}"; do
  set -- $spec
  for r in $(seq "$REPEAT"); do
    for mode in fit nofit; do
      extra=(); [ $mode = nofit ] && extra=(--no-edge-fit)
      "$B/vsrun" --plan "$C/plan-$1.json" --video "$C/$1-$2.mp4" --jsonl "$T/cmd.jsonl" --save "$T/run.rrd" \
        --stats "$T/$1-$2.$mode.$r.json" "${extra[@]}" 2>/dev/null
    done
  done
done
python3 - "$T" "$REPEAT" "${CLIPS[@]}" <<'PY'
import json, os, statistics, sys
d, rep, clips = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
load = open("/proc/loadavg").read().split()[:3]
print(f"machine: {os.cpu_count()} cores, {cpu}, load {' '.join(load)}; median of {rep} runs; µs per frame (mean)")
cols = ["decode", "detect (window)", "of it, refine", "measure + control", "hold + limits", "JSON lines", "Rerun", "sinks (hand-off)", "frames/s"]
print("| clip | " + " | ".join(cols) + " |")
print("|---" * (len(cols) + 1) + "|")
for c in clips:
    size, scene = c.split()
    runs = {m: [json.load(open(os.path.join(d, f"{size}-{scene}.{m}.{r}.json"))) for r in range(1, rep + 1)] for m in ["fit", "nofit"]}
    med = lambda m, k: statistics.median(x["profile"][k]["mean_us"] for x in runs[m])
    fit = lambda k: med("fit", k)
    refine = fit("detect_window") - med("nofit", "detect_window")
    row = [fit("decode"), fit("detect_window"), refine, fit("control") - fit("hold_limits"), fit("hold_limits"),
           fit("jsonl"), fit("viz"), fit("handoff")]
    fps = statistics.median(x["frames_per_sec"] for x in runs["fit"])
    print(f"| {size.replace('x', '×')} {scene} | " + " | ".join(f"{v:.0f}" if abs(v) >= 10 else f"{v:.1f}" for v in row) + f" | {fps:.0f} |")
PY
