#!/usr/bin/env bash
# The lens figures: Θ_d (vsplan fit's samples), R̄ and e_v(u, v) (vsrun on the H.264
# current clip) against ground truth, for the paper's scenario rendered (1) with no lens,
# (2) through the paper camera with k1 = −0.3, k2 = 0.12 and the lens given to vservo,
# (3) the same images with the lens ignored (a pinhole camera file). Medians and 90th
# percentiles. Datasets cached in $VSERVO_CACHE/lens (rendering through the lens: ~1 min).
# Usage: bash scripts/lens.sh [FPS] [DURATION]   (default 30 fps, 20 s)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
FPS="${1:-30}"; DUR="${2:-20}"
cargo build --release --locked --bins >&2
B="$CARGO_TARGET_DIR/release"
C="$VSERVO_CACHE/lens/${FPS}fps-${DUR}s"
mkdir -p "$C"
[ -f "$C/nolens/current.mp4" ] || "$B/vsplan" dataset "$C/nolens" --fps "$FPS" --duration "$DUR" >&2
[ -f "$C/lens/current.mp4" ] || "$B/vsplan" dataset "$C/lens" --fps "$FPS" --duration "$DUR" --distortion=-0.3,0.12,0,0 >&2
figures() {  # name, dataset, then vsplan fit options
  local name=$1 ds=$2; shift 2
  "$B/vsplan" fit "$ds/desired" -o "$C/$name.plan.json" "$@" >/dev/null
  "$B/vsrun" --plan "$C/$name.plan.json" --video "$ds/current.mp4" --jsonl "$C/$name.jsonl" 2>/dev/null
  python3 scripts/lens_figures.py "$ds" "$C/$name.plan.json" "$C/$name.jsonl" | python3 -c "
import json, sys; f = json.load(sys.stdin)
print(f'| $name | {f[\"theta_d_deg\"][0]:.3f}° ({f[\"theta_d_deg\"][1]:.3f}°) | {f[\"rotation_bar_deg\"][0]:.3f}° ({f[\"rotation_bar_deg\"][1]:.3f}°) | {f[\"e_v_px\"][0]:.4f} px ({f[\"e_v_px\"][1]:.4f} px) |')"
}
echo "| images, camera given to vservo | Θ_d median (p90) | R̄ median (p90) | e_v(u,v) median (p90) |"
echo "|---|---|---|---|"
figures "no lens" "$C/nolens"
figures "lens, given" "$C/lens"
figures "lens, ignored" "$C/lens" --camera "$C/nolens/camera.json"
