#!/usr/bin/env bash
# A UR5e-like arm on MuJoCo in the loop with vservo, both of the paper's configurations:
# (a) a fixed camera on a stand watching the tag on the flange, (b) the camera on the flange
# and the tag on the table. Teaching by showing (the arm along a smooth joint-space path, its
# frames streamed into `vsplan record -`, then `vsplan fit`), then the loop from another start
# (MuJoCo's frame -> `vsrun --video -` -> the command in the base or tool frame -> joint
# velocities by damped least squares -> MuJoCo steps one frame period). Prints a table per
# configuration and saves a Rerun recording of each loop under out/robot/.
#
#   bash scripts/robot.sh [--scene fixed|in-hand|both] [--seconds 20] [--fps 30] [...]
#
# Installs what it needs on a fresh Debian 12 machine: vservo's own set-up, Mesa's EGL for
# off-screen rendering, and MuJoCo 3 (PyPI, "mujoco<4") in a virtual environment.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
missing=()
for p in libegl1 libegl-mesa0 libgl1-mesa-dri; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "robot: installing ${missing[*]}" >&2
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi
RVENV="$VSERVO_CACHE/robot-venv"
if ! "$RVENV/bin/python" -c "import mujoco, numpy" 2>/dev/null; then
  echo "robot: installing MuJoCo into $RVENV" >&2
  rm -rf "$RVENV"
  python3 -m venv "$RVENV"
  "$RVENV/bin/pip" install -q --disable-pip-version-check "mujoco<4" numpy
fi
cargo build --release --locked --bins
export MUJOCO_GL=egl
exec "$RVENV/bin/python" scripts/robot/vsrobot.py --bin "$CARGO_TARGET_DIR/release" --out out/robot "$@"
