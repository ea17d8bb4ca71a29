#!/usr/bin/env bash
# The paper's Section VIII experiments with images in the loop (render → detect → control →
# plant), each one documented command, on the plan fitted from the bundled desired images.
# Prints each run's summary line (measured and true errors; final and RMS over the run)
# and the 10–20 s RMS from its JSON lines. Results in out/experiments/*.jsonl (and .rrd
# with --save). About 2 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins
B="$CARGO_TARGET_DIR/release"
O=out/experiments
mkdir -p "$O"
SAVE=0
[[ "${1:-}" == "--save" ]] && SAVE=1
"$B/vsplan" fit datasets/paper/desired -o "$O/plan.json"

window() {  # 10–20 s RMS of |e_v(u,v)| and |e_ω|, measured and true, from a JSONL file
  python3 - "$1" <<'PY'
import json, math, sys
rs = [json.loads(l) for l in open(sys.argv[1])]
w = [r for r in rs if r["time_secs"] >= 10 and r["status"] == "tracking"]
lost = sum(r["status"] != "tracking" for r in rs)
if not w:
    print(f"  10–20 s: no tracked frames ({lost} of {len(rs)} lost)"); sys.exit()
rms = lambda xs: math.sqrt(sum(x * x for x in xs) / len(xs))
ev = rms([math.hypot(*r["e_v"][:2]) for r in w]); ew = math.degrees(rms([math.sqrt(sum(x * x for x in r["e_omega"])) for r in w]))
tv = rms([math.hypot(*r["truth"]["e_v"][:2]) for r in w]); tw = math.degrees(rms([math.sqrt(sum(x * x for x in r["truth"]["e_omega"])) for r in w]))
print(f"  10–20 s RMS: |e_v(u,v)| {ev:.3f} px (true {tv:.3f}), |e_ω| {ew:.3f}° (true {tw:.3f}°); {lost} of {len(rs)} frames lost")
PY
}

run() {  # name, then vsrun options
  local name=$1; shift
  echo "== $name: vsrun --synthetic $*"
  local extra=()
  [[ $SAVE == 1 ]] && extra=(--save "$O/$name.rrd")
  "$B/vsrun" --plan "$O/plan.json" --synthetic "$@" --jsonl "$O/$name.jsonl" "${extra[@]}" || true
  window "$O/$name.jsonl"
}

run noise-free-59 --gains paper59
run noise-1px-butterworth-60 --gains paper60 --noise 1 --filter 10
# The same without the image boundary (the paper simulates ideal features): detect on a
# sensor 256 px larger on every side.
run noise-1px-butterworth-60-margin256 --gains paper60 --noise 1 --filter 10 --margin 256
run coarse-r-star --gains paper59 --coarse-r-star
run camera-in-hand --config camera-in-hand
