#!/usr/bin/env bash
# The any-scene study: one set of defaults (vsrun's --gains auto, the initial estimates from the
# plan) on scenes nobody tuned it for. The synthetic loop, images in the loop at 30 frames/s,
# on the paper's scene scaled (tag 0.05 m at 0.3 m, 0.2 m at 3.7 m — the paper — and 0.5 m at
# 5 m) and seen by a 640×480 and a 1920×1080 camera, both configurations, each from the
# paper's start scaled (as far off in image terms). Prints per row the truth RMS and worst
# |e_v(u,v)|, |e_ω| over the second half (10–20 s), lost frames, and the largest change of
# the command between frames, the first from rest included, against the acceleration limits
# vsrun derived (m/s², rad/s²). Tags larger in the image than the paper's leave
# a bounded image during a start that far off, whatever the gains (the paper's (59) too), and
# the paper's simulation has no image boundary: the tag is detected up to one image height
# beyond the camera's bounds (vsrun --margin), as a larger sensor would see it. Takes about
# an hour on 2 cores: the 1080p in-hand renders are 4020×3240 with the textured table.
# Usage: bash scripts/gains_study.sh [SIZES [CONFIGS [extra vsrun options]]]
#   SIZES default "640x480 1920x1080", CONFIGS default "fixed-camera camera-in-hand"; e.g.
#   bash scripts/gains_study.sh 640x480 fixed-camera --tau-omega 1
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins >&2
B="$CARGO_TARGET_DIR/release"
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
printf '%-26s %-15s %24s %24s %6s  %s\n' scene configuration "e_v RMS / worst (px)" "e_ω RMS / worst (°)" lost "max accel / limit (m/s², rad/s²)"
SIZES="${1:-640x480 1920x1080}"
CONFIGS="${2:-fixed-camera camera-in-hand}"
EXTRA=("${@:3}")
for scene in "0.3 0.05" "3.7 0.2" "5 0.5"; do
  set -- $scene
  for size in $SIZES; do
    d="$T/$1-$2-$size"
    # One image height: the tag's excursion from the paper's start is the same in image terms.
    margin="${size#*x}"
    "$B/vsbench" scene "$d" --size "$size" --depth "$1" --tag "$2" 2>/dev/null
    for config in $CONFIGS; do
      if ! "$B/vsrun" --plan "$d/plan.json" --synthetic --start-pose "$(cat "$d/start.txt")" --config "$config" --margin "$margin" \
           --jsonl "$d/$config.jsonl" "${EXTRA[@]}" 2> "$d/$config.log"; then
        echo "gains_study: vsrun failed on $d ($config):" >&2; tail -3 "$d/$config.log" >&2; exit 1
      fi
      python3 - "$d/$config.jsonl" "tag $2 m at $1 m, $size" "$config" "$d/$config.log" <<'PY'
import json, math, sys
r = [json.loads(l) for l in open(sys.argv[1])]
h = [x for x in r if x["time_secs"] >= 10 and x.get("truth")]
ev = [math.hypot(*x["truth"]["e_v"][:2]) for x in h]
ew = [math.degrees(math.sqrt(sum(c * c for c in x["truth"]["e_omega"]))) for x in h]
rms = lambda v: math.sqrt(sum(x * x for x in v) / len(v)) if v else float("nan")
lost = sum(x["status"] != "tracking" for x in r)
# From rest (the command before the first frame is zero); a lost tag's zero at once is a stop, not counted.
acc, prev = [0.0, 0.0], ([0.0] * 3, [0.0] * 3)
for q in r:
    if q["status"] == "tracking":
        acc[0] = max(acc[0], math.dist(prev[0], q["v"]) / q["dt_secs"])
        acc[1] = max(acc[1], math.dist(prev[1], q["omega"]) / q["dt_secs"])
    prev = (q["v"], q["omega"])
said = next((l for l in open(sys.argv[4]) if "acceleration limited to" in l), "")
lim = [l.split()[0] if l.split() and l.split()[0] != "none" else "none" for l in (said.split("‖v̇‖ ")[1:2] + said.split("‖ω̇‖ ")[1:2])]
lim = (lim + ["?", "?"])[:2]
print(f"{sys.argv[2]:<26} {sys.argv[3]:<15} {rms(ev):>11.3f} / {max(ev, default=float('nan')):<10.3f} "
      f"{rms(ew):>11.3f} / {max(ew, default=float('nan')):<10.3f} {lost:>6}  {acc[0]:.3f} / {lim[0]}, {acc[1]:.3f} / {lim[1]}")
PY
    done
  done
done
