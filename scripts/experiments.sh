#!/usr/bin/env bash
# The paper's Section VIII experiments, each in both modes: ideal features (the target points
# projected exactly, control at 1 kHz, as the paper simulates) and images in the loop (render
# → detect → control → plant at 30 frames/s). The plan is fitted from the bundled desired
# images (and a 2×2 board's from its rendered images); truth is against the plan's desired poses. Prints one table: truth and measured
# RMS of ‖e_v(u,v)‖ and ‖e_ω‖ over 10–20 s and the frames lost. Results in
# out/experiments/*.jsonl; --save also writes a recording per experiment (.rrd), whose plots
# carry the paper's figure numbers. With --seeds N every noisy experiment runs with noise
# seeds 1..N and its cells give the median over seeds and, in brackets, the worst (a one-tag
# rotation error at K_ω = 0.4 s⁻¹ is dominated by the slowest part of the noise, so one seed
# says little). About 3 minutes on 2 cores per seed.
# Usage: bash scripts/experiments.sh [--save] [--seeds N]
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins >&2
B="$CARGO_TARGET_DIR/release"
O=out/experiments
mkdir -p "$O"
SAVE=0
SEEDS=1
while [ $# -gt 0 ]; do
  case "$1" in
    --save) SAVE=1 ;;
    --seeds) SEEDS="$2"; shift ;;
    *) echo "usage: bash scripts/experiments.sh [--save] [--seeds N]" >&2; exit 2 ;;
  esac
  shift
done
"$B/vsplan" fit datasets/paper/desired -o "$O/plan.json" >&2

# A 2×2 board of the single tag's overall size (0.2 m), its desired images rendered along
# the same trajectory by vsplan dataset, its plan fitted the same way.
BOARD="$O/board"
if [ ! -s "$BOARD/ds/current.mp4" ]; then  # the rendering is kept; the plan is fitted anew
  rm -rf "$BOARD"; mkdir -p "$BOARD"
  "$B/vsplan" board 2x2 --tag-size 0.08888888888889 -o "$BOARD/board.json" >&2
  "$B/vsplan" dataset "$BOARD/ds" --board "$BOARD/board.json" >&2
fi
"$B/vsplan" fit "$BOARD/ds/desired" --board "$BOARD/board.json" -o "$BOARD/plan.json" >&2
PLAN="$O/plan.json"

failed=0
row() {  # name, mode, then vsrun options: one table row from the runs' JSON lines
  local name=$1 mode=$2; shift 2
  local slug; slug="$(echo "$name-$mode" | tr ' ,()*/' '------' | tr -s '-')"
  local mode_args=(--features images --fps 30)
  [[ $mode == ideal ]] && mode_args=(--features ideal --fps 1000 --image-fps 0)
  local n=1 files=()
  [[ " $* " == *" --noise "* ]] && n=$SEEDS
  for seed in $(seq 1 "$n"); do
    local f="$O/$slug-seed$seed"
    local extra=()
    [[ $SAVE == 1 && $seed == 1 ]] && extra=(--save "$O/$slug.rrd")
    # ẑ_1*(0) = 0, ŝ_1(0) = 0 as the paper's simulation starts (vsrun's defaults: the plan's),
    # and its continuous-time law uncorrected for the hold between frames (vsrun's default
    # corrects it, core::hold).
    local code=0
    "$B/vsrun" --plan "$PLAN" --synthetic "${mode_args[@]}" --z1-star0 0 --s1-hat0 0,0,0 --hold none "$@" --seed "$seed" --jsonl "$f.jsonl" "${extra[@]}" 2>"$f.log" || code=$?
    if ((code)); then
      # A run that failed is said, and its row says so; the table goes on with the others.
      echo "experiments: $name ($mode, seed $seed): vsrun exited $code: $(tail -n 1 "$f.log")" >&2
      failed=$((failed + 1))
      rm -f "$f.jsonl"
    fi
    files+=("$f.jsonl")
  done
  python3 - "$name" "$mode" "$*" "${files[@]}" <<'PY'
import json, math, statistics, sys
name, mode, args = sys.argv[1:4]
rms = lambda xs: math.sqrt(sum(x * x for x in xs) / len(xs))
runs, lost, frames = [], 0, 0
for path in sys.argv[4:]:
    try:
        rs = [json.loads(l) for l in open(path)]
    except FileNotFoundError:  # the run failed (said on stderr): its row shows "failed"
        rs = None
    if rs is None:
        runs.append("failed")
        continue
    w = [r for r in rs if r["time_secs"] >= 10 and r["status"] == "tracking"]
    lost += sum(r["status"] != "tracking" for r in rs)
    frames += len(rs)
    if w:
        runs.append((rms([math.hypot(*r["truth"]["e_v"][:2]) for r in w]), math.degrees(rms([math.sqrt(sum(x * x for x in r["truth"]["e_omega"])) for r in w])),
                     rms([math.hypot(*r["e_v"][:2]) for r in w]), math.degrees(rms([math.sqrt(sum(x * x for x in r["e_omega"])) for r in w]))))
    else:
        runs.append(None)
def cell(k, unit):
    if "failed" in runs:
        return "failed"
    xs = [r[k] for r in runs if r is not None]
    if not xs:
        return "–"
    med = statistics.median(xs)
    worst = "" if len(runs) == 1 else (f" ({max(xs):.3f})" if len(xs) == len(runs) else " (lost)")
    return f"{med:.3f}{unit}{worst}"
cells = " | ".join([cell(0, " px"), cell(1, "°"), cell(2, " px"), cell(3, "°")])
mode = "ideal, 1 kHz" if mode == "ideal" else "images, 30 fps"
seeds = f", {len(runs)} seeds" if len(runs) > 1 else ""
print(f"| {name} | {mode}{seeds} | {cells} | {lost} / {frames} | `{args}` |", flush=True)
PY
}

echo "| experiment | mode | ‖e_v(u,v)‖ true | ‖e_ω‖ true | ‖e_v(u,v)‖ measured | ‖e_ω‖ measured | lost | vsrun options |"
echo "|---|---|---|---|---|---|---|---|"
for mode in ideal images; do
  row "noise-free, gains (59) (Figs 5–10)" $mode --gains paper59 --figures noise-free
  row "1 px noise, Butterworth on the residual, gains (60) (Figs 11–16)" $mode --gains paper60 --noise 1 --filter 10 --figures noise
  row "the same, Butterworth on the image coordinates (the paper's literal choice)" $mode --gains paper60 --noise 1 --filter 10 --filter-on image
  row "the same, no filter" $mode --gains paper60 --noise 1
  row "the same, observer on the command (--filter-on command)" $mode --gains paper60 --noise 1 --filter 10 --filter-on command
  row "1 px noise, coarse R* = diag{1,−1,−1}, residual filter (Figs 17–18)" $mode --gains paper60 --noise 1 --filter 10 --coarse-r-star --figures coarse-r-star
  row "the same, observer on the command" $mode --gains paper60 --noise 1 --filter 10 --coarse-r-star --filter-on command
  row "noise-free, coarse R*" $mode --gains paper59 --coarse-r-star
  row "camera-in-hand (Section VII)" $mode --config camera-in-hand --gains in-hand
  PLAN="$BOARD/plan.json"
  row "2×2 board (footnote 1), noise-free, gains (59)" $mode --gains paper59
  row "2×2 board, 1 px noise, residual filter, gains (60)" $mode --gains paper60 --noise 1 --filter 10
  row "2×2 board, 1 px noise, coarse R*, residual filter" $mode --gains paper60 --noise 1 --filter 10 --coarse-r-star
  PLAN="$O/plan.json"
done
if ((failed)); then
  echo "experiments: $failed run(s) failed (their rows say \"failed\"; the reasons are above)" >&2
  exit 1
fi
