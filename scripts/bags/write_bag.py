#!/usr/bin/env python3
"""Writes a rosbag2 of camera images with rosbags, the bag tests' independent writer.

vservo reads rosbag2 bags (`vsrun --bag`, `vsplan fit`); the bags its tests read are written
here, by the pure-Python library rosbags (https://gitlab.com/ternaris/rosbags), never by vservo.
The images come from a folder of 8-bit PNG files (gray, or RGB for rgb8/bgr8), decoded below
with zlib and numpy (no OpenCV in this environment). Each message's bag (log) time is its
frame time. The last line printed is a JSON summary of the bag.

Usable as a module too (scripts/bags/bad_bags.py builds its damaged bags with it).
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import struct
import subprocess
import tempfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

ENCODINGS = ("mono8", "rgb8", "bgr8", "mono16", "32FC1", "jpeg", "png")
COMPRESSED = ("jpeg", "png")
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


def natural_key(path: Path) -> list:
    """Sort key under which img2 comes before img10."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", path.name)]


def list_pngs(folder: Path) -> list[Path]:
    """The PNG files of a folder, in natural order."""
    files = sorted((p for p in folder.iterdir() if p.suffix.lower() == ".png"), key=natural_key)
    if not files:
        raise SystemExit(f"write_bag: no .png file in {folder}")
    return files


def decode_png(data: bytes) -> np.ndarray:
    """Decodes an 8-bit, non-interlaced gray (H×W) or RGB (H×W×3) PNG."""
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG file")
    pos, idat, header = 8, [], None
    while pos < len(data):
        (length,) = struct.unpack_from(">I", data, pos)
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        pos += 12 + length
    if header is None:
        raise ValueError("PNG without IHDR")
    width, height, depth, color, _, _, interlace = header
    channels = {0: 1, 2: 3}.get(color)
    if depth != 8 or channels is None or interlace:
        raise ValueError(f"unsupported PNG (bit depth {depth}, color type {color}, interlace {interlace})")
    stride = width * channels
    raw = np.frombuffer(zlib.decompress(b"".join(idat)), np.uint8).reshape(height, stride + 1)
    out = np.zeros((height, stride), np.uint8)
    prior = np.zeros(stride, np.uint8)
    for row in range(height):
        kind, line = raw[row, 0], raw[row, 1:]
        if kind == 0:  # None
            cur = line.copy()
        elif kind == 1:  # Sub: running sum per channel, modulo 256
            cur = np.cumsum(line.reshape(width, channels), axis=0, dtype=np.uint8).reshape(stride)
        elif kind == 2:  # Up
            cur = line + prior
        elif kind in (3, 4):  # Average, Paeth: each byte depends on the one to its left
            cur = bytearray(line.tobytes())
            up = prior.tobytes()
            for i in range(stride):
                a = cur[i - channels] if i >= channels else 0
                b = up[i]
                if kind == 3:
                    predictor = (a + b) >> 1
                else:
                    c = up[i - channels] if i >= channels else 0
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    predictor = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[i] = (cur[i] + predictor) & 0xFF
            cur = np.frombuffer(bytes(cur), np.uint8)
        else:
            raise ValueError(f"bad PNG filter type {kind}")
        out[row] = cur
        prior = out[row]
    return out.reshape(height, width, channels) if channels == 3 else out


def to_jpegs(pngs: list[Path], folder: Path) -> list[Path]:
    """Converts each PNG to a JPEG file in folder with ffmpeg (quality 2); returns those files."""
    folder.mkdir(parents=True, exist_ok=True)
    jpegs = []
    for png in pngs:
        jpeg = folder / (png.stem + ".jpg")
        subprocess.run(["ffmpeg", "-loglevel", "error", "-y", "-i", str(png), "-q:v", "2", str(jpeg)], check=True)
        jpegs.append(jpeg)
    return jpegs


def frame_times(count: int, fps: float, t0: str, times_file: Path | None) -> list[int]:
    """Frame times in ns: t0 + k/fps, or the first `count` lines of times_file (seconds)."""
    if times_file is None:
        start = int(Decimal(t0) * 10**9)
        return [start + round(k * 1e9 / fps) for k in range(count)]
    lines = [line.strip() for line in times_file.read_text().splitlines() if line.strip()]
    if len(lines) < count:
        raise SystemExit(f"write_bag: {times_file} has {len(lines)} times for {count} images")
    return [int(Decimal(line) * 10**9) for line in lines[:count]]


@dataclass
class Frame:
    """One camera frame: its time (ns), its pixels, and the bytes of a compressed form if any."""

    time_ns: int
    pixels: np.ndarray
    compressed: bytes | None = None


def image_message(store: Typestore, encoding: str, frame: Frame, stamp_ns: int, frame_id: str):
    """A sensor_msgs/msg/Image (or CompressedImage for jpeg/png) of the frame."""
    t = store.types
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=frame_id,
    )
    if encoding in COMPRESSED:
        data = np.frombuffer(frame.compressed, np.uint8)
        return t["sensor_msgs/msg/CompressedImage"](header=header, format=encoding, data=data)
    pixels = frame.pixels
    if pixels.ndim == 3 and encoding not in ("rgb8", "bgr8"):
        raise SystemExit(f"write_bag: {encoding} needs gray PNG images")
    if encoding in ("rgb8", "bgr8"):
        if pixels.ndim == 2:  # gray replicated, so that converting back gives the same gray
            pixels = np.repeat(pixels[:, :, None], 3, axis=2)
        if encoding == "bgr8":
            pixels = pixels[:, :, ::-1]
    elif encoding == "mono16":
        pixels = pixels.astype("<u2") * 257
    elif encoding == "32FC1":
        pixels = pixels.astype("<f4") / np.float32(255)
    height, width = pixels.shape[:2]
    data = np.ascontiguousarray(pixels).view(np.uint8).reshape(-1)
    return t["sensor_msgs/msg/Image"](
        header=header, height=height, width=width, encoding=encoding,
        is_bigendian=0, step=len(data) // height, data=data,
    )


def camera_info_topic(image_topic: str) -> str:
    """The CameraInfo topic beside an image topic: /camera/image_raw[/compressed] → /camera/camera_info."""
    base = image_topic.removesuffix("/compressed")
    return base.rsplit("/", 1)[0] + "/camera_info"


def camera_info_message(store: Typestore, k: Sequence[float], d: Sequence[float], width: int, height: int,
                        stamp_ns: int, frame_id: str):
    """A sensor_msgs/msg/CameraInfo: K = [fu 0 u0; 0 fv v0; 0 0 1], P = [K|0], R = I."""
    t = store.types
    fu, fv, u0, v0 = k
    header = t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=frame_id,
    )
    return t["sensor_msgs/msg/CameraInfo"](
        header=header, height=height, width=width,
        distortion_model="plumb_bob" if d else "",
        d=np.array(d, np.float64),
        k=np.array([fu, 0, u0, 0, fv, v0, 0, 0, 1], np.float64),
        r=np.eye(3).reshape(9),
        p=np.array([fu, 0, u0, 0, 0, fv, v0, 0, 0, 0, 1, 0], np.float64),
        binning_x=0, binning_y=0,
        roi=t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )


def string_message(store: Typestore, text: str):
    return store.types["std_msgs/msg/String"](data=text)


def imu_message(store: Typestore, time_ns: int):
    """A resting sensor_msgs/msg/Imu (identity orientation, gravity along z)."""
    t = store.types
    vec = t["geometry_msgs/msg/Vector3"]
    return t["sensor_msgs/msg/Imu"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=time_ns // 10**9, nanosec=time_ns % 10**9),
            frame_id="imu_link",
        ),
        orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.zeros(9),
        angular_velocity=vec(x=0.0, y=0.0, z=0.0),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vec(x=0.0, y=0.0, z=9.81),
        linear_acceleration_covariance=np.zeros(9),
    )


@dataclass
class Message:
    """A message to write: its log time (ns), topic, type and (not yet serialized) content."""

    time_ns: int
    topic: str
    msgtype: str
    msg: object
    is_frame: bool = False  # the first message of a frame, where a split may begin


def write_single(path: Path, messages: list[Message], store: Typestore, storage: str,
                 version: int = 9, chunk_compression: bool = False) -> None:
    """Writes messages (in their order) into one new rosbag2 folder of one storage file.

    Topics get their connection in order of first appearance. chunk_compression: zstd-compressed
    MCAP chunks (rosbags' CompressionMode.STORAGE), which metadata.yaml does not mention.
    """
    writer = Writer(path, version=version, storage_plugin=STORAGES[storage])
    if chunk_compression:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with writer:
        connections = {}
        for m in messages:
            if m.topic not in connections:
                connections[m.topic] = writer.add_connection(m.topic, m.msgtype, typestore=store)
            writer.write(connections[m.topic], m.time_ns, store.serialize_cdr(m.msg, m.msgtype))


def yaml_io() -> YAML:
    """The YAML dialect rosbags writes metadata.yaml in."""
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    return yaml


def write_split(out: Path, messages: list[Message], store: Typestore, storage: str, per_file: int,
                version: int = 9) -> None:
    """Writes a rosbag2 folder of several storage files, at most per_file frames in each.

    rosbags' Writer writes one storage file per bag. So each part is written as its own bag,
    in a temporary folder named OUT_i (the Writer names its file after the folder: OUT_i.mcap
    or OUT_i.db3, which is also the name the file's embedded metadata gives it), then the files
    are moved into OUT, with one metadata.yaml: the first part's, as rosbags wrote it, with
    every file listed and the counts, start and duration summed over the parts.
    """
    parts: list[list[Message]] = []
    frames = 0
    for m in messages:
        if m.is_frame:
            if frames % per_file == 0:
                parts.append([])
            frames += 1
        if not parts:
            raise SystemExit("write_bag: a bag to split must begin with a frame")
        parts[-1].append(m)
    yaml = yaml_io()
    out.mkdir()
    with tempfile.TemporaryDirectory(prefix="write_bag-") as tmp:
        infos = []
        for i, part in enumerate(parts):
            part_dir = Path(tmp) / f"{out.name}_{i}"
            write_single(part_dir, part, store, storage, version)
            info = yaml.load((part_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
            (name,) = info["relative_file_paths"]
            shutil.move(part_dir / name, out / name)
            infos.append(info)
    merged = infos[0]
    start = min(i["starting_time"]["nanoseconds_since_epoch"] for i in infos)
    end = max(i["starting_time"]["nanoseconds_since_epoch"] + i["duration"]["nanoseconds"] for i in infos)
    merged["relative_file_paths"] = [name for i in infos for name in i["relative_file_paths"]]
    merged["files"] = [f for i in infos for f in i["files"]]
    merged["starting_time"] = {"nanoseconds_since_epoch": start}
    merged["duration"] = {"nanoseconds": end - start}
    merged["message_count"] = sum(i["message_count"] for i in infos)
    topics: dict[str, dict] = {}
    for info in infos:
        for entry in info["topics_with_message_count"]:
            name = entry["topic_metadata"]["name"]
            if name in topics:
                topics[name]["message_count"] += entry["message_count"]
            else:
                topics[name] = entry
    merged["topics_with_message_count"] = list(topics.values())
    with (out / "metadata.yaml").open("w") as f:
        yaml.dump({"rosbag2_bagfile_information": merged}, f)

    # The assembled bag must read back whole with rosbags.
    with Reader(out) as reader:
        read = sum(1 for _ in reader.messages())
        if not (read == reader.message_count == len(messages)):
            raise SystemExit(f"write_bag: split bag reads back {read} messages "
                             f"(metadata {reader.message_count}) of {len(messages)}")


def default_topic(encoding: str) -> str:
    return "/camera/image_raw/compressed" if encoding in COMPRESSED else "/camera/image_raw"


def build_messages(store: Typestore, frames: list[Frame], *, encoding: str = "mono8",
                   topic: str | None = None, frame_id: str = "camera_optical_frame",
                   camera_info: Sequence[float] | None = None, distortion: Sequence[float] = (),
                   zero_stamps: bool = False, extra_topics: bool = False,
                   second_image_topic: str | None = None) -> list[Message]:
    """The messages of an image bag, in log-time order (a frame's own messages image first)."""
    topic = topic or default_topic(encoding)
    image_type = "sensor_msgs/msg/CompressedImage" if encoding in COMPRESSED else "sensor_msgs/msg/Image"
    messages = []
    for k, frame in enumerate(frames):
        t = frame.time_ns
        stamp = 0 if zero_stamps else t
        image = image_message(store, encoding, frame, stamp, frame_id)
        messages.append(Message(t, topic, image_type, image, is_frame=True))
        if second_image_topic:
            messages.append(Message(t, second_image_topic, image_type, image))
        if camera_info:
            height, width = frame.pixels.shape[:2]
            info = camera_info_message(store, camera_info, distortion, width, height, stamp, frame_id)
            messages.append(Message(t, camera_info_topic(topic), "sensor_msgs/msg/CameraInfo", info))
        if extra_topics:
            messages.append(Message(t, "/chatter", "std_msgs/msg/String", string_message(store, f"frame {k}")))
            messages.append(Message(t, "/imu", "sensor_msgs/msg/Imu", imu_message(store, t)))
            if k + 1 < len(frames):  # a second Imu halfway to the next frame: twice the frame rate
                mid = (t + frames[k + 1].time_ns) // 2
                messages.append(Message(mid, "/imu", "sensor_msgs/msg/Imu", imu_message(store, mid)))
    messages.sort(key=lambda m: m.time_ns)  # stable: a frame's messages keep their order
    return messages


def load_frames(pngs: list[Path], times: list[int], encoding: str = "mono8",
                jpeg_dir: Path | None = None) -> list[Frame]:
    """Reads PNG files into frames; for jpeg, converts them with ffmpeg (into jpeg_dir if given,
    else a temporary folder), for png keeps each file's own bytes."""
    compressed: list[bytes | None] = [None] * len(pngs)
    if encoding == "png":
        compressed = [p.read_bytes() for p in pngs]
    elif encoding == "jpeg":
        with tempfile.TemporaryDirectory(prefix="write_bag-") as tmp:
            compressed = [j.read_bytes() for j in to_jpegs(pngs, jpeg_dir or Path(tmp))]
    return [Frame(t, decode_png(p.read_bytes()), c) for t, p, c in zip(times, pngs, compressed)]


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", metavar="OUT", type=Path, help="bag folder to create (must not exist)")
    parser.add_argument("--images", type=Path, required=True, metavar="DIR",
                        help="folder of 8-bit PNG images (gray; RGB allowed for rgb8/bgr8), natural name order")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate: frame k at t0 + k/fps (default 30)")
    parser.add_argument("--t0", default="1700000000.25", metavar="SECS",
                        help="time of the first frame, seconds (default 1700000000.25)")
    parser.add_argument("--times", type=Path, metavar="FILE",
                        help="file of frame times, seconds, one a line (instead of --fps/--t0)")
    parser.add_argument("--storage", choices=STORAGES, default="mcap", help="storage plugin (default mcap)")
    parser.add_argument("--bag-version", type=int, choices=(8, 9), default=9,
                        help="rosbag2 metadata version (default 9)")
    parser.add_argument("--encoding", choices=ENCODINGS, default="mono8",
                        help="Image encoding, or jpeg/png for a CompressedImage (default mono8)")
    parser.add_argument("--jpeg-dir", type=Path, metavar="DIR",
                        help="with --encoding jpeg: also keep the JPEG files embedded, in DIR")
    parser.add_argument("--topic", help="image topic (default /camera/image_raw, "
                        "/camera/image_raw/compressed for jpeg/png)")
    parser.add_argument("--frame-id", default="camera_optical_frame", help="header.frame_id")
    parser.add_argument("--camera-info", type=floats, metavar="FU,FV,U0,V0",
                        help="also write a CameraInfo per image on the sibling camera_info topic")
    parser.add_argument("--distortion", type=floats, default=[], metavar="D1,D2,...",
                        help="plumb_bob distortion of --camera-info (default none)")
    parser.add_argument("--zero-stamps", action="store_true",
                        help="header.stamp 0 in every image and CameraInfo (log times unchanged)")
    parser.add_argument("--extra-topics", action="store_true",
                        help="also /chatter String each frame and /imu Imu at twice the frame rate")
    parser.add_argument("--second-image-topic", metavar="TOPIC", help="also write the images on TOPIC")
    parser.add_argument("--split", type=int, metavar="N", help="at most N frames per storage file")
    args = parser.parse_args()

    if args.camera_info is not None and len(args.camera_info) != 4:
        parser.error("--camera-info takes fu,fv,u0,v0")
    if args.jpeg_dir and args.encoding != "jpeg":
        parser.error("--jpeg-dir goes with --encoding jpeg")
    if args.split is not None and args.split < 1:
        parser.error("--split takes a positive count")
    if args.out.exists():
        parser.error(f"{args.out} exists already")

    store = get_typestore(Stores.ROS2_HUMBLE)
    pngs = list_pngs(args.images)
    frames = load_frames(pngs, frame_times(len(pngs), args.fps, args.t0, args.times), args.encoding, args.jpeg_dir)
    topic = args.topic or default_topic(args.encoding)
    messages = build_messages(
        store, frames, encoding=args.encoding, topic=topic, frame_id=args.frame_id,
        camera_info=args.camera_info, distortion=args.distortion, zero_stamps=args.zero_stamps,
        extra_topics=args.extra_topics, second_image_topic=args.second_image_topic,
    )
    if args.split:
        write_split(args.out, messages, store, args.storage, args.split, args.bag_version)
    else:
        write_single(args.out, messages, store, args.storage, args.bag_version)
    files = yaml_io().load((args.out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["relative_file_paths"]
    print(json.dumps({"bag": str(args.out), "files": files, "images": len(frames),
                      "topic": topic, "storage": args.storage}))


if __name__ == "__main__":
    main()
