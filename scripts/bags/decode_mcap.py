"""Decodes every message of an MCAP file with Foxglove's reader and its ROS 2 decoder, which
parses the `ros2msg` definition each schema carries (no type store of its own): what a tool
that plays a bag by its own definitions sees. Prints one JSON object: the header's profile,
each channel's topic, schema name and encodings, message counts per topic, and the first
twist decoded. Exits non-zero with the reason when a schema does not parse or a message does
not decode.

Usage: decode_mcap.py FILE.mcap
"""

import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def main() -> None:
    path = sys.argv[1]
    out = {"profile": None, "channels": {}, "counts": {}, "first_twist": None}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out["profile"] = reader.get_header().profile
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            out["channels"][channel.topic] = {
                "schema": schema.name,
                "schema_encoding": schema.encoding,
                "message_encoding": channel.message_encoding,
            }
            out["counts"][channel.topic] = out["counts"].get(channel.topic, 0) + 1
            if schema.name == "geometry_msgs/msg/TwistStamped" and out["first_twist"] is None:
                t = decoded.twist
                out["first_twist"] = {
                    "frame_id": decoded.header.frame_id,
                    "linear": [t.linear.x, t.linear.y, t.linear.z],
                    "angular": [t.angular.x, t.angular.y, t.angular.z],
                }
            if schema.name == "sensor_msgs/msg/CameraInfo":
                assert len(decoded.k) == 9 and len(decoded.p) == 12, "CameraInfo arrays"
    print(json.dumps(out))


if __name__ == "__main__":
    main()
