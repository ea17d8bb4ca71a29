"""A second DDS vendor against vservo's node: Eclipse Cyclone DDS (PyPI `cyclonedds`, its C
library bundled), no ROS layer at all. Subscribes to the DDS topic ROS 2 maps
/servo_node/delta_twist_cmds onto (`rt/servo_node/delta_twist_cmds`, type
`geometry_msgs::msg::dds_::TwistStamped_`) with reliable QoS, reads twists for --seconds and
writes them as JSON (--out). Run inside a private network namespace.
"""
import argparse
import json
import time
from dataclasses import dataclass

from cyclonedds.domain import DomainParticipant
from cyclonedds.topic import Topic
from cyclonedds.sub import DataReader
from cyclonedds.core import Qos, Policy
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import int32, uint32, float64


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
class TwistStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TwistStamped_"):
    header: Header
    twist: Twist


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--topic", default="rt/servo_node/delta_twist_cmds")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    dp = DomainParticipant(0)
    topic = Topic(dp, a.topic, TwistStamped)
    reader = DataReader(dp, topic, qos=Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000),
                                           Policy.History.KeepLast(10)))
    got = []
    end = time.monotonic() + a.seconds
    while time.monotonic() < end:
        for s in reader.take(N=100):
            if not isinstance(s, TwistStamped):
                continue  # the writer's end (an invalid sample carrying only its state)
            got.append({"received": time.time(), "stamp": s.header.stamp.sec + s.header.stamp.nanosec * 1e-9,
                        "frame_id": s.header.frame_id,
                        "v": [s.twist.linear.x, s.twist.linear.y, s.twist.linear.z],
                        "omega": [s.twist.angular.x, s.twist.angular.y, s.twist.angular.z]})
        time.sleep(0.005)
    with open(a.out, "w") as f:
        json.dump({"twists": got}, f)


if __name__ == "__main__":
    main()
