"""A stand-in for christianrauch/apriltag_ros on Eclipse Cyclone DDS (PyPI `cyclonedds`, no
ROS layer): publishes apriltag_msgs/msg/AprilTagDetectionArray as that node does, on DDS
topic `rt/apriltag/detections`, type `apriltag_msgs::msg::dds_::AprilTagDetectionArray_`
(christianrauch/apriltag_msgs: AprilTagDetectionArray.msg `std_msgs/Header header`,
`AprilTagDetection[] detections`; AprilTagDetection.msg `string family`, `int32 id`, `int32
hamming`, `float32 goodness`, `float32 decision_margin`, `Point centre`, `Point[4] corners`,
`float64[9] homography`; Point.msg `float64 x`, `float64 y`), reliable, keep-last 1.

The corners are computed, not detected: the plan's tag (its size, family and id) projected
through the camera poses of --truth (one JSON object a frame, `x_f` and `rotation`: the
target's pose in the camera, m = R s + x_f) with the plan's pinhole camera, into libapriltag's
order and pixel convention, as apriltag_ros copies them from libapriltag's `det->p`: p[i] is the
tag point (tx, ty) = (-1, 1), (1, 1), (1, -1), (-1, -1) times half the side, libapriltag's tag y
being the target frame's -y, and pixel centres at half-integers (vservo's are at integers).
Each message also carries a tag of another id and one of another family (with the plan's id),
at other places, as a detector seeing more than one tag does.

--others-only publishes those two alone (no plan's tag); --nan K (repeatable) gives the
plan's tag a NaN corner in message K. Lockstep by default (message k, then vservo's record
of it on /vservo/record, then k + 1); --rate free-runs instead. Twists are read back from
/servo_node/delta_twist_cmds. What was published and received goes to --out as JSON.
Run it only inside a private network namespace.
"""
import argparse
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cyclone_listener import Header, Time, TwistStamped  # noqa: E402


@dataclass
class Point(IdlStruct, typename="apriltag_msgs::msg::dds_::Point_"):
    x: float64
    y: float64


@dataclass
class AprilTagDetection(IdlStruct, typename="apriltag_msgs::msg::dds_::AprilTagDetection_"):
    family: str
    id: int32
    hamming: int32
    goodness: float32
    decision_margin: float32
    centre: Point
    corners: array[Point, 4]
    homography: array[float64, 9]


@dataclass
class AprilTagDetectionArray(IdlStruct, typename="apriltag_msgs::msg::dds_::AprilTagDetectionArray_"):
    header: Header
    detections: sequence[AprilTagDetection]


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


# libapriltag's tag coordinates of p[0..3].
LIBRARY_ORDER = [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)]


def project(cam, rot, x_f, s):
    m = [sum(rot[r][c] * s[c] for c in range(3)) + x_f[r] for r in range(3)]
    return (cam["fu_px"] * m[0] / m[2] + cam["u0_px"], cam["fv_px"] * m[1] / m[2] + cam["v0_px"])


def detection(family, tag_id, corners_px):
    """A detection as apriltag_ros fills it: corners in libapriltag's convention (half-integer
    pixel centres); the centre their diagonals' mean, no homography (not read by vservo)."""
    pts = [Point(x=u + 0.5, y=v + 0.5) for u, v in corners_px]
    c = Point(x=sum(p.x for p in pts) / 4, y=sum(p.y for p in pts) / 4)
    return AprilTagDetection(family=family, id=tag_id, hamming=0, goodness=0.0, decision_margin=60.0,
                             centre=c, corners=pts, homography=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0])


def finite(x):
    """JSON has no NaN: a NaN corner is written as null."""
    return x if math.isfinite(x) else None


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plan", required=True)
    ap.add_argument("--truth", required=True, help="poses a frame (x_f, rotation), JSON lines")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--stamp0", type=float, default=1.7e9)
    ap.add_argument("--others-only", action="store_true")
    ap.add_argument("--nan", type=int, action="append", default=[])
    ap.add_argument("--rate", type=float, default=0.0, help="free-run at this rate (Hz) instead of lockstep")
    ap.add_argument("--topic", default="rt/apriltag/detections")
    ap.add_argument("--frame-id", default="camera_optical_frame")
    ap.add_argument("--discovery", type=float, default=20.0)
    ap.add_argument("--stop-pid", type=int, default=0)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    plan = json.load(open(a.plan))
    cam, tag = plan["camera"], plan["tag"]
    h = tag["size_m"] / 2
    poses = [json.loads(line) for line in open(a.truth) if line.strip()]
    other_family = "tagStandard41h12" if tag["family"] == "tag36h11" else "tag36h11"

    xcdr1 = Policy.DataRepresentation(use_cdrv0_representation=True)
    reliable = Policy.Reliability.Reliable(max_blocking_time=100_000_000)
    dp = DomainParticipant(0)
    writer = DataWriter(dp, Topic(dp, a.topic, AprilTagDetectionArray),
                        qos=Qos(reliable, Policy.Durability.Volatile, Policy.History.KeepLast(1), xcdr1))
    records = DataReader(dp, Topic(dp, "rt/vservo/record", String),
                         qos=Qos(reliable, Policy.History.KeepLast(100)))
    twists_r = DataReader(dp, Topic(dp, "rt/servo_node/delta_twist_cmds", TwistStamped),
                          qos=Qos(reliable, Policy.History.KeepLast(100)))
    until = time.monotonic() + a.discovery
    while writer.get_publication_matched_status().current_count == 0 and time.monotonic() < until:
        time.sleep(0.05)
    matched = writer.get_publication_matched_status().current_count > 0
    time.sleep(0.3)

    got_records, twists, published = [], [], []

    def drain():
        for s in records.take(N=100):
            if isinstance(s, String):
                got_records.append(json.loads(s.data))
        for s in twists_r.take(N=100):
            if isinstance(s, TwistStamped):
                twists.append({"v": [s.twist.linear.x, s.twist.linear.y, s.twist.linear.z],
                               "omega": [s.twist.angular.x, s.twist.angular.y, s.twist.angular.z]})

    for k in range(a.frames):
        pose = poses[k % len(poses)]
        rot, x_f = pose["rotation"], pose["x_f"]
        lib = [project(cam, rot, x_f, (h * tx, -h * ty, 0.0)) for tx, ty in LIBRARY_ORDER]
        # The paper's s_1..s_4 (core::target) projected, for the test to hold vservo's against.
        s_order = [project(cam, rot, x_f, s) for s in [(h, -h, 0.0), (h, h, 0.0), (-h, h, 0.0), (-h, -h, 0.0)]]
        if k in a.nan:
            lib[2] = (math.nan, lib[2][1])
        dets = []
        if not a.others_only:
            dets.append(detection(tag["family"], tag["id"], lib))
        # Another id of the family, and the plan's id of another family, elsewhere.
        dets.insert(0, detection(tag["family"], tag["id"] + 1, [(u + 80.0, v + 40.0) for u, v in lib]))
        dets.append(detection(other_family, tag["id"], [(u - 60.0, v + 30.0) for u, v in lib]))
        ns = round(a.stamp0 * 1e9) + round(k * 1e9 / a.fps)
        header = Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=a.frame_id)
        before = len(got_records)
        writer.write(AprilTagDetectionArray(header=header, detections=dets))
        published.append({"k": k, "stamp_ns": ns, "s": s_order,
                          "detections": [{"family": d.family, "id": d.id, "corners": [[finite(p.x), finite(p.y)] for p in d.corners]}
                                         for d in dets]})
        if a.rate > 0:
            end = time.monotonic() + 1.0 / a.rate
            while time.monotonic() < end:
                drain()
                time.sleep(0.002)
        else:
            end = time.monotonic() + 3.0
            while len(got_records) <= before and time.monotonic() < end:
                drain()
                time.sleep(0.001)
    time.sleep(0.3)
    drain()
    if a.stop_pid:
        try:
            os.kill(a.stop_pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
    end = time.monotonic() + 1.5
    while time.monotonic() < end:
        drain()
        time.sleep(0.01)
    with open(a.out, "w") as f:
        json.dump({"matched": matched, "published": published, "records": len(got_records), "twists": twists}, f)
    return 0 if matched else 3


if __name__ == "__main__":
    sys.exit(main())
