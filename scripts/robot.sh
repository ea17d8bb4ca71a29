#!/usr/bin/env bash
# A UR5e-like arm on MuJoCo in the loop with vservo, both of the paper's configurations:
# (a) a fixed camera on a stand watching the tag on the flange, (b) the camera on the flange
# and the tag on the table. Teaching by showing (the arm along a smooth joint-space path, its
# frames streamed into `vsplan record -`, then `vsplan fit`), then the loop from another start
# (MuJoCo's frame -> `vsrun --video -` -> the command in the base or tool frame -> joint
# velocities by damped least squares -> MuJoCo steps one frame period). Prints a table per
# configuration and saves a Rerun recording of each loop under out/robot/.
#
#   bash scripts/robot.sh [--scene fixed|in-hand|both] [--seconds 20] [--fps 30] [--ros2] [...]
#
# --ros2: the loop over ROS 2 (an rclpy node publishes Image + CameraInfo, vservo's node
# answers with TwistStamped), inside a private network namespace; the same table.
#
# Installs what it needs on a fresh Debian 12 machine (scripts/setup.sh: Mesa's EGL for
# off-screen rendering, MuJoCo 3 from PyPI in a virtual environment) and builds vservo.
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/setup.sh
cargo build --release --locked --bins
export MUJOCO_GL=egl
run=("$VSERVO_ROBOT_PYTHON" scripts/robot/vsrobot.py --bin "$CARGO_TARGET_DIR/release" --out out/robot "$@")
for a in "$@"; do
  if [ "$a" = "--ros2" ]; then
    # DDS discovery multicasts on every interface: vservo's node and the arm's rclpy node meet
    # in a private network namespace where only loopback exists.
    in_netns "${run[@]}"
    exit
  fi
done
exec "${run[@]}"
