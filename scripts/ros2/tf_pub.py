"""A TF publisher on Eclipse Cyclone DDS (PyPI `cyclonedds`, no ROS layer): what a robot's
robot_state_publisher puts on `/tf_static` and `/tf`, as tf2_msgs/msg/TFMessage
(`geometry_msgs/TransformStamped[] transforms`; TransformStamped: `std_msgs/Header header`,
`string child_frame_id`, `geometry_msgs/Transform transform`; Transform: `Vector3
translation`, `Quaternion rotation`), DDS topics `rt/tf_static` (reliable, transient local,
keep-last 1: tf2_ros's StaticBroadcasterQoS) and `rt/tf` (reliable, volatile, keep-last 100).

--static PARENT:CHILD:rx,ry,rz,x,y,z (repeatable) goes on /tf_static once, after --delay;
--moving PARENT:CHILD:POSE_A:POSE_B:SECS goes on /tf at 50 Hz, POSE_A until SECS after the
start, POSE_B after (a tool that moves once). Poses are rotation vectors (rad) and metres.
Run it only inside a private network namespace.
"""
import argparse
import math
import os
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float64, sequence
from cyclonedds.pub import DataWriter
from cyclonedds.topic import Topic

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cyclone_listener import Header, Time, Vector3  # noqa: E402


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


def transform(parent, child, pose):
    rx, ry, rz, x, y, z = pose
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    s = math.sin(angle / 2) / angle if angle > 0 else 0.5
    q = Quaternion(x=rx * s, y=ry * s, z=rz * s, w=math.cos(angle / 2))
    now = time.time()
    stamp = Time(sec=int(now), nanosec=int((now % 1) * 1e9))
    return TransformStamped(header=Header(stamp=stamp, frame_id=parent), child_frame_id=child,
                            transform=Transform(translation=Vector3(x=x, y=y, z=z), rotation=q))


def pose(text):
    v = [float(x) for x in text.split(",")]
    assert len(v) == 6, text
    return v


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--static", action="append", default=[])
    ap.add_argument("--moving", action="append", default=[])
    ap.add_argument("--delay", type=float, default=0.0, help="publish nothing for this long first")
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    xcdr1 = Policy.DataRepresentation(use_cdrv0_representation=True)
    dp = DomainParticipant(0)
    static_w = DataWriter(dp, Topic(dp, "rt/tf_static", TFMessage),
                          qos=Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000),
                                  Policy.Durability.TransientLocal, Policy.History.KeepLast(1), xcdr1))
    tf_w = DataWriter(dp, Topic(dp, "rt/tf", TFMessage),
                      qos=Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000),
                              Policy.Durability.Volatile, Policy.History.KeepLast(100), xcdr1))
    t0 = time.monotonic()
    time.sleep(a.delay)
    statics = []
    for s in a.static:
        parent, child, p = s.split(":")
        statics.append(transform(parent, child, pose(p)))
    if statics:
        static_w.write(TFMessage(transforms=statics))
    moving = []
    for m in a.moving:
        parent, child, pa, pb, secs = m.split(":")
        moving.append((parent, child, pose(pa), pose(pb), float(secs)))
    while time.monotonic() - t0 < a.seconds:
        if moving:
            now = time.monotonic() - t0
            tf_w.write(TFMessage(transforms=[transform(p, c, pa if now < secs else pb)
                                             for p, c, pa, pb, secs in moving]))
        time.sleep(0.02)


if __name__ == "__main__":
    main()
