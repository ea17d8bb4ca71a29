#!/usr/bin/env bash
# vservo's ROS 2 node under a camera's load: an rclpy camera node (Fast DDS) publishes frames
# at 30 Hz for 60 s (a 20 s clip of vservo's renderer, three times over) at 640×480 and
# 1920×1080, raw (sensor_msgs/Image mono8) and compressed (sensor_msgs/CompressedImage, the
# clip's frames as JPEG files from ffmpeg at -q:v 3, on /camera/image_raw/compressed); vsrun
# --ros2-image processes them and publishes its twists, which the same rclpy node reads back. Prints per size: frames published, frames processed, frames vsrun
# dropped because a newer one was there first (want of speed), frames that never arrived,
# the twists' age on arrival (now − header.stamp) and vsrun's own image received → command.
# Then, per size and kind, a lockstep pass (one frame at a time: published, then wait for its
# twist) gives image published → twist received, the whole path's latency, over 300 frames.
# Everything runs inside a private network namespace (DDS discovery multicasts).
# Usage: bash scripts/ros2_bench.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
SECONDS_RUN="${1:-60}"
cargo build --release --locked --bins >&2
B="$CARGO_TARGET_DIR/release"
C="$VSERVO_CACHE/bench"
mkdir -p "$C"
T="$(mktemp -d)"
trap 'rm -rf "$T"' EXIT
printf '%-21s %9s %9s %8s %9s %22s %26s\n' size published processed dropped "not sent" "twist age p50/max (ms)" "received→command p50/p99 (ms)"
for size in 640x480 1920x1080; do
 for kind in raw compressed; do
  f="$C/$size-clutter20.mp4"
  [ -s "$f" ] || "$B/vsbench" clip "$f" --size "$size" --scene clutter --seconds 20 --fps 30 >&2
  [ -s "$C/plan-$size.json" ] || "$B/vsbench" plan "$C/plan-$size.json" --size "$size" >&2
  ffmpeg -v error -y -i "$f" -pix_fmt gray -f yuv4mpegpipe -strict -1 "$T/frames.y4m"
  loops=$(( (SECONDS_RUN + 19) / 20 ))
  frames=$(( SECONDS_RUN * 30 ))
  topic=/camera/image_raw
  extra=()
  if [ "$kind" = compressed ]; then
    rm -rf "$T/jpeg"; mkdir -p "$T/jpeg"
    ffmpeg -v error -y -i "$f" -q:v 3 "$T/jpeg/f%04d.jpg"
    topic=/camera/image_raw/compressed
    extra=(--compressed "$T/jpeg" --format jpeg)
  fi
  in_netns bash -c '"$1" --plan "$2" --ros2-image "$6" --ros2-servo none --ros2-wait 30 --stats "$3/stats.json" 2> "$3/vsrun.err" & pid=$!
    "$4" scripts/ros2/peer.py --y4m "$3/frames.y4m" --camera "$2" --rate 30 --loops "$5" --frames 0 --out "$3/peer.json" --stop-pid $pid "${@:7}"
    wait $pid' bash "$B/vsrun" "$C/plan-$size.json" "$T" "$VSERVO_ROS_PYTHON" "$loops" "$topic" "${extra[@]}"
  python3 - "$T" "$size $kind" "$frames" <<'PY'
import json, sys
t, size, frames = sys.argv[1], sys.argv[2], int(sys.argv[3])
peer = json.load(open(f"{t}/peer.json"))
stats = json.load(open(f"{t}/stats.json"))
pub = peer["published"]
processed = stats["frames"] - stats.get("stalls", 0)
dropped = stats["dropped"]
ages = sorted((x["received"] - x["stamp"]) * 1e3 for x in peer["twists"])
sys.path.insert(0, "scripts")
from vstools import percentile as pct
print(f"{size:<21} {pub:>9} {processed:>9} {dropped:>8} {pub - processed - dropped:>9} "
      f"{pct(ages, 0.5):>10.2f} / {pct(ages, 1.0):<9.2f} {stats['latency_window']['p50_us'] / 1e3:>11.2f} / {stats['latency_window']['p99_us'] / 1e3:<8.2f}")
PY
  tail -1 "$T/vsrun.err" >&2
  in_netns bash -c '"$1" --plan "$2" --ros2-image "$6" --ros2-servo none --ros2-wait 30 2> "$3/lock.err" & pid=$!
    "$4" scripts/ros2/peer.py --y4m "$3/frames.y4m" --camera "$2" --frames 300 --out "$3/lock.json" --stop-pid $pid "${@:7}"
    wait $pid' bash "$B/vsrun" "$C/plan-$size.json" "$T" "$VSERVO_ROS_PYTHON" 1 "$topic" "${extra[@]}"
  python3 - "$T" "$size $kind" >> "$T/lockstep.txt" <<'PY'
import json, sys
sys.path.insert(0, "scripts")
from vstools import percentile as pct
lat = sorted(json.load(open(f"{sys.argv[1]}/lock.json"))["latency_ms"])
print(f"{sys.argv[2]:<21} {len(lat):>7} {pct(lat, 0.5):>9.2f} {pct(lat, 0.99):>9.2f} {pct(lat, 1.0):>9.2f}")
PY
 done
done
printf '\nlockstep: image published → twist received (ms)\n%-21s %7s %9s %9s %9s\n' size frames p50 p99 max
cat "$T/lockstep.txt"
