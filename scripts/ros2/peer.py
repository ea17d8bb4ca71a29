"""A stock ROS 2 peer for vservo (rclpy): a camera node publishing frames of a YUV4MPEG2
file as sensor_msgs/Image (+ CameraInfo), and a consumer of vservo's twists and records.

Lockstep by default: frame k is published, then the peer waits for the twist and the record
of frame k before publishing k + 1 (so no frame is dropped and the run can be compared with
`vsrun --video -` on the same frames). `--rate` free-runs at a fixed rate instead.
Writes what it saw as JSON (--out): per twist its frame_id, stamp, values and the time from
the image's publication to the twist's arrival; the records; the service answers; the
publisher's node name and QoS as the ROS graph reports them.

Run it only inside a private network namespace (DDS discovery multicasts on every interface).
"""
import argparse
import json
import os
import signal
import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, DurabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Image, CameraInfo, CompressedImage
from geometry_msgs.msg import TwistStamped
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger


def y4m_frames(path):
    """(width, height, [(time or None, bytes)]) of a mono/4:2:0 YUV4MPEG2 file: the luma."""
    with open(path, "rb") as f:
        data = f.read()
    nl = data.index(b"\n")
    fields = data[:nl].split()
    w = int([x for x in fields if x.startswith(b"W")][0][1:])
    h = int([x for x in fields if x.startswith(b"H")][0][1:])
    c = [x for x in fields if x.startswith(b"C")]
    cs = c[0][1:].decode() if c else "420jpeg"
    plane = w * h
    size = plane if cs.startswith("mono") else plane + 2 * ((w + 1) // 2) * ((h + 1) // 2)
    frames, i = [], nl + 1
    while i < len(data):
        e = data.index(b"\n", i)
        frames.append(data[e + 1:e + 1 + plane])
        i = e + 1 + size
    return w, h, frames


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--y4m", required=True)
    ap.add_argument("--camera", required=True, help="vservo camera JSON (a plan's 'camera')")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--encoding", choices=["mono8", "rgb8", "bgr8", "yuv422", "32FC1"], default="mono8",
                    help="yuv422, 32FC1: encodings vservo does not read, to see it said")
    ap.add_argument("--bad", action="append", default=[],
                    help="KIND@K: frame K replaced by a message vservo cannot read: 32FC1, yuv422_yuy2, "
                         "short_step, short_data, zero_height, huge (a claimed 60000x60000 frame)")
    ap.add_argument("--compressed", default="", help="publish the image files of this folder (sorted) as "
                    "sensor_msgs/CompressedImage instead (their format from --format)")
    ap.add_argument("--format", default="jpeg", help="CompressedImage.format with --compressed")
    ap.add_argument("--frame-id", default="camera_optical_frame")
    ap.add_argument("--focal-scale", type=float, default=1.0, help="CameraInfo's K with the focal lengths scaled")
    ap.add_argument("--qos", choices=["sensor", "reliable"], default="sensor")
    ap.add_argument("--image-topic", default="/camera/image_raw")
    ap.add_argument("--twist-topic", default="/servo_node/delta_twist_cmds")
    ap.add_argument("--record-topic", default="/vservo/record")
    ap.add_argument("--frames", type=int, default=0, help="publish this many frames (0: all)")
    ap.add_argument("--loops", type=int, default=1, help="publish the file's frames this many times over")
    ap.add_argument("--rate", type=float, default=0.0, help="free-run at this rate (Hz) instead of lockstep")
    ap.add_argument("--stall", default="", help="K:SECS: stop publishing for SECS seconds after frame K")
    ap.add_argument("--disable-at", type=int, default=-1, help="call set_enabled false before frame K")
    ap.add_argument("--enable-at", type=int, default=-1, help="call set_enabled true before frame K")
    ap.add_argument("--restart-at", type=int, default=-1, help="call restart before frame K")
    ap.add_argument("--stamp0", type=float, default=1.7e9, help="stamp of frame 0 (s)")
    ap.add_argument("--discovery", type=float, default=20.0, help="wait this long for vservo's endpoints")
    ap.add_argument("--stop-pid", type=int, default=0,
                    help="after the last frame, send this process (vsrun) SIGTERM and collect its final twists")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    w, h, frames = y4m_frames(a.y4m)
    if a.compressed:
        names = sorted(os.listdir(a.compressed))
        frames = [open(os.path.join(a.compressed, n), "rb").read() for n in names]
        if a.image_topic == "/camera/image_raw":
            a.image_topic = "/camera/image_raw/compressed"
    bad = {}
    for b in a.bad:
        kind, at = b.split("@")
        first, _, last = at.partition("-")
        for k in range(int(first), int(last or first) + 1):
            bad[k] = kind
    if a.frames:
        frames = frames[:a.frames]
    frames = frames * max(1, a.loops)
    with open(a.camera) as f:
        cam = json.load(f)
    cam = cam.get("camera", cam)

    rclpy.init()
    node = Node("camera")
    qos = qos_profile_sensor_data if a.qos == "sensor" else QoSProfile(
        depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
        durability=DurabilityPolicy.VOLATILE)
    image_pub = node.create_publisher(CompressedImage if a.compressed else Image, a.image_topic, qos)
    base_topic = a.image_topic[:-len("/compressed")] if a.compressed else a.image_topic
    info_topic = base_topic.rsplit("/", 1)[0] + "/camera_info"
    info_pub = node.create_publisher(CameraInfo, info_topic, qos)
    twists, records = [], []
    sent_at = {}

    def on_twist(m):
        twists.append({"frame_id": m.header.frame_id, "stamp": m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                       "received": time.time(), "received_mono": time.monotonic(),
                       "v": [m.twist.linear.x, m.twist.linear.y, m.twist.linear.z],
                       "omega": [m.twist.angular.x, m.twist.angular.y, m.twist.angular.z]})

    def on_record(m):
        records.append(json.loads(m.data))

    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    node.create_subscription(TwistStamped, a.twist_topic, on_twist, reliable)
    node.create_subscription(String, a.record_topic, on_record, reliable)
    set_enabled = node.create_client(SetBool, "/vservo/set_enabled")
    restart = node.create_client(Trigger, "/vservo/restart")

    deadline = time.monotonic() + a.discovery
    while time.monotonic() < deadline and (image_pub.get_subscription_count() == 0
                                           or node.count_publishers(a.twist_topic) == 0):
        rclpy.spin_once(node, timeout_sec=0.05)
    if image_pub.get_subscription_count() == 0:
        sys.exit(f"peer: nobody subscribed to {a.image_topic} within {a.discovery} s")
    # Let the reliable readers match too before the first frame.
    t_end = time.monotonic() + 0.5
    while time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    graph = [{"node": i.node_name, "namespace": i.node_namespace,
              "reliability": i.qos_profile.reliability.name, "type": i.topic_type}
             for i in node.get_publishers_info_by_topic(a.twist_topic)]

    def call(client, req):
        if not client.wait_for_service(timeout_sec=10.0):
            return {"error": "service not available"}
        fut = client.call_async(req)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=5.0)
        r = fut.result()
        return {"success": r.success, "message": r.message} if r else {"error": "no answer"}

    services = []
    stall_k, stall_s = (int(a.stall.split(":")[0]), float(a.stall.split(":")[1])) if a.stall else (-1, 0.0)
    info = CameraInfo()
    info.width, info.height = w, h
    info.distortion_model = "plumb_bob"
    info.d = [0.0] * 5
    fu, fv = cam["fu_px"] * a.focal_scale, cam["fv_px"] * a.focal_scale
    info.k = [fu, 0.0, cam["u0_px"], 0.0, fv, cam["v0_px"], 0.0, 0.0, 1.0]
    info.p = [cam["fu_px"], 0.0, cam["u0_px"], 0.0, 0.0, cam["fv_px"], cam["v0_px"], 0.0, 0.0, 0.0, 1.0, 0.0]
    latency = []
    next_at = time.monotonic()
    for k, luma in enumerate(frames):
        if k == a.disable_at:
            services.append({"frame": k, "call": "set_enabled false", **call(set_enabled, SetBool.Request(data=False))})
        if k == a.enable_at:
            services.append({"frame": k, "call": "set_enabled true", **call(set_enabled, SetBool.Request(data=True))})
        if k == a.restart_at:
            services.append({"frame": k, "call": "restart", **call(restart, Trigger.Request())})
        # Integer nanoseconds: a float of 1.7e9 s has only 0.24 us of resolution.
        ns = int(a.stamp0) * 1_000_000_000 + round(k * 1e9 / a.fps)
        sec, nsec = divmod(ns, 1_000_000_000)
        m = CompressedImage() if a.compressed else Image()
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        m.header.frame_id = a.frame_id
        if a.compressed:
            m.format, m.data = a.format, luma
        else:
            m.height, m.width, m.is_bigendian = h, w, 0
        kind = bad.get(k)
        if a.compressed:
            pass
        elif kind == "32FC1":
            m.encoding, m.step, m.data = "32FC1", 4 * w, bytes(4 * w * h)
        elif kind == "yuv422_yuy2":
            m.encoding, m.step, m.data = "yuv422_yuy2", 2 * w, bytes(2 * w * h)
        elif kind == "short_step":
            m.encoding, m.step, m.data = "mono8", w // 2, luma
        elif kind == "short_data":
            m.encoding, m.step, m.data = "mono8", w, luma[: len(luma) // 2]
        elif kind == "zero_height":
            m.encoding, m.step, m.height, m.data = "mono8", w, 0, b""
        elif kind == "huge":
            m.encoding, m.step, m.width, m.height, m.data = "mono8", 60000, 60000, 60000, luma[:1000]
        elif kind:
            sys.exit(f"peer: unknown --bad kind {kind}")
        elif a.encoding == "32FC1":
            m.encoding, m.step, m.data = "32FC1", 4 * w, bytes(4 * w * h)
        elif a.encoding == "mono8":
            m.encoding, m.step, m.data = "mono8", w, luma
        elif a.encoding == "yuv422":
            m.encoding, m.step = "yuv422", 2 * w
            m.data = bytes(b for p in luma for b in (128, p))
        else:
            m.encoding, m.step = a.encoding, 3 * w
            m.data = bytes(b for p in luma for b in (p, p, p))
        info.header = m.header
        n_before = len(records)
        info_pub.publish(info)
        t0 = time.monotonic()
        image_pub.publish(m)
        if a.rate > 0:
            next_at += 1.0 / a.rate
            while time.monotonic() < next_at:
                rclpy.spin_once(node, timeout_sec=max(0.0, next_at - time.monotonic()))
        else:
            until = t0 + 5.0
            while len(records) == n_before and time.monotonic() < until:
                rclpy.spin_once(node, timeout_sec=0.01)
            if len(twists) and len(records) > n_before:
                latency.append((twists[-1]["received_mono"] - t0) * 1e3)
        if k == stall_k:
            t_end = time.monotonic() + stall_s
            while time.monotonic() < t_end:
                rclpy.spin_once(node, timeout_sec=0.05)
            next_at = time.monotonic()
    if a.rate > 0:
        # Free-running: the last frames may still be on their way through vservo (briefer
        # than vservo's stall limit, 0.25 s, so that the end is not taken for a stall).
        t_end = time.monotonic() + 0.15
        while time.monotonic() < t_end:
            rclpy.spin_once(node, timeout_sec=0.05)
    if a.stop_pid:
        try:
            os.kill(a.stop_pid, signal.SIGTERM)
        except ProcessLookupError:
            pass  # vservo ended by itself (a fault it reported)
    # The last twists (and the zero at vservo's end) may still be on their way.
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    with open(a.out, "w") as f:
        json.dump({"published": len(frames), "twists": twists, "records": records, "services": services,
                   "graph": graph, "latency_ms": latency}, f)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
