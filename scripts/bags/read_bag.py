#!/usr/bin/env python3
"""Reads a rosbag2 with rosbags, the bag tests' independent reader, and prints it as one JSON object.

BAG is a rosbag2 folder (with metadata.yaml) or a single .mcap or .db3 file. Messages are
decoded with the bag's own message definitions where it has them, else with rosbags' ROS 2
Humble types. The object printed:

  {"storage": "mcap"|"sqlite3", "start_time_ns": first log time, "duration_ns": last − first
   log time, "message_count": n, "topics": {name: {"type": ..., "count": ...}},
   "messages": [{"topic", "log_time_ns", "type", ...decoded fields}, ...]}

with the decoded fields of geometry_msgs/msg/TwistStamped (stamp [sec, nanosec], frame_id,
linear, angular), std_msgs/msg/String (data), sensor_msgs/msg/Image (stamp, frame_id, width,
height, encoding, is_bigendian, step, sha256 of data), sensor_msgs/msg/CompressedImage (stamp,
frame_id, format, sha256 of data) and sensor_msgs/msg/CameraInfo (stamp, frame_id, width,
height, k, d, distortion_model); any other type gives only its type.

Exits 1 with the exception on stderr when rosbags cannot read the bag, or when the messages
read disagree with the counts the bag's metadata gives.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

from rosbags.highlevel import AnyReader
from rosbags.rosbag2.storage_mcap import McapReader
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader
from rosbags.typesys import Stores, get_typestore


def stamp(header) -> list[int]:
    return [header.stamp.sec, header.stamp.nanosec]


def xyz(vector) -> list[float]:
    return [vector.x, vector.y, vector.z]


def decode(msgtype: str, msg) -> dict:
    """The fields of a message that the tests look at."""
    if msgtype == "geometry_msgs/msg/TwistStamped":
        return {"stamp": stamp(msg.header), "frame_id": msg.header.frame_id,
                "linear": xyz(msg.twist.linear), "angular": xyz(msg.twist.angular)}
    if msgtype == "std_msgs/msg/String":
        return {"data": msg.data}
    if msgtype == "sensor_msgs/msg/Image":
        return {"stamp": stamp(msg.header), "frame_id": msg.header.frame_id, "width": msg.width,
                "height": msg.height, "encoding": msg.encoding, "is_bigendian": msg.is_bigendian,
                "step": msg.step, "sha256": hashlib.sha256(msg.data.tobytes()).hexdigest()}
    if msgtype == "sensor_msgs/msg/CompressedImage":
        return {"stamp": stamp(msg.header), "frame_id": msg.header.frame_id, "format": msg.format,
                "sha256": hashlib.sha256(msg.data.tobytes()).hexdigest()}
    if msgtype == "sensor_msgs/msg/CameraInfo":
        return {"stamp": stamp(msg.header), "frame_id": msg.header.frame_id, "width": msg.width,
                "height": msg.height, "k": msg.k.tolist(), "d": msg.d.tolist(),
                "distortion_model": msg.distortion_model}
    return {}


def storage_of(reader: AnyReader) -> str:
    """mcap or sqlite3: the storage plugin rosbags opened the bag's files with."""
    (bag,) = reader.readers
    storage = bag.storage  # a folder's DirectoryReader, or the storage reader of a lone file
    first = storage.storages[0] if hasattr(storage, "storages") else storage
    return {McapReader: "mcap", Sqlite3Reader: "sqlite3"}[type(first)]


def read(path: Path, with_messages: bool) -> dict:
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        count = reader.message_count
        topics = {name: {"type": info.msgtype, "count": info.msgcount}
                  for name, info in sorted(reader.topics.items())}
        result = {
            "storage": storage_of(reader),
            "start_time_ns": reader.start_time if count else None,
            # rosbags' end_time is one past the last log time.
            "duration_ns": reader.end_time - 1 - reader.start_time if count else 0,
            "message_count": count,
            "topics": topics,
        }
        if not with_messages:
            return result
        messages, seen = [], {name: 0 for name in topics}
        for connection, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            messages.append({"topic": connection.topic, "log_time_ns": log_time,
                             "type": connection.msgtype, **decode(connection.msgtype, msg)})
            seen[connection.topic] += 1
        if len(messages) != count or any(seen[name] != t["count"] for name, t in topics.items()):
            raise RuntimeError(f"the bag holds {len(messages)} messages {seen}, "
                               f"its metadata says {count} {topics}")
        result["messages"] = messages
        return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", metavar="BAG", type=Path, help="rosbag2 folder, or a .mcap or .db3 file")
    parser.add_argument("--no-messages", action="store_true", help="print only storage, times, counts and topics")
    args = parser.parse_args()
    try:
        result = read(args.bag, not args.no_messages)
    except Exception as err:  # noqa: BLE001 - any failure to read is the answer the tests look for
        print(f"read_bag: cannot read {args.bag}: {type(err).__name__}: {err}", file=sys.stderr)
        sys.exit(1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
