#!/usr/bin/env python3
"""Builds the broken and odd rosbag2 bags that vservo's bag tests must refuse or report.

Each bag is written by rosbags through write_bag.py's functions, then damaged here; each
damage is checked with rosbags itself (a damaged bag it can still read whole is an error).
In OUTDIR (created if missing; the bags in it must not exist yet):

  truncated              mcap bag whose .mcap is cut to 60 % of its size
  corrupt_chunk          mcap bag of zstd-compressed chunks, 64 bytes in the middle of its second
                         chunk's data overwritten with 0x5A, that chunk's CRC being set
  corrupt_chunk_uncompressed  the same with uncompressed chunks: only the CRC tells the damage
  db3_no_image           sqlite3 bag with only /chatter (std_msgs/msg/String)
  no_metadata            mcap bag folder without its metadata.yaml
  wrong_metadata         mcap bag whose metadata.yaml is not YAML
  metadata_missing_file  mcap bag whose metadata.yaml lists a file that is not there
  unknown_type           mcap bag whose only topic /camera/image_raw is of a custom type,
                         acme_msgs/msg/Frame (uint32 width, uint8[] data)
  float_image            mcap bag of 32FC1 (float) images

Prints a JSON object: bag name → its path.
"""

from __future__ import annotations

import argparse
import json
import struct
from binascii import crc32
from pathlib import Path

import numpy as np
from backports import zstd
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

import write_bag

NAMES = ("truncated", "corrupt_chunk", "corrupt_chunk_uncompressed", "db3_no_image", "no_metadata",
         "wrong_metadata", "metadata_missing_file", "unknown_type", "float_image")
FRAME_MSG = "uint32 width\nuint8[] data"
BROKEN_YAML = "rosbag2_bagfile_information: [this is not, a bag's metadata\n"


def read_whole(bag: Path) -> int:
    """Reads every message of a bag with rosbags (raises if it cannot); returns their count."""
    with Reader(bag) as reader:
        return sum(1 for _ in reader.messages())


def expect_unreadable(bag: Path) -> None:
    try:
        read_whole(bag)
    except Exception:  # noqa: BLE001 - any failure will do: the bag is damaged
        return
    raise SystemExit(f"bad_bags: rosbags still reads {bag} whole")


def mcap_records(data: bytes):
    """(opcode, offset of the record's content, content length) of each top-level MCAP record.

    An MCAP file is its 8-byte magic, then records (1-byte opcode, uint64 little-endian length,
    content) up to the footer, then the magic again.
    """
    pos = 8
    while pos < len(data) - 8:
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        yield opcode, pos + 9, length
        pos += 9 + length


DECOMPRESS = {"": bytes, "zstd": zstd.decompress}


def corrupt_second_chunk(mcap: Path) -> None:
    """Sets the CRC of the file's second chunk, then overwrites 64 bytes in the middle of its data.

    The chunk is located by walking the top-level records from the file's start (the second
    record of opcode 0x06, Chunk). Its content is: message_start_time, message_end_time,
    uncompressed_size (uint64 each), uncompressed_crc (uint32), compression (uint32 length +
    string), records length (uint64), records. rosbags writes uncompressed_crc 0 ("not
    computed"), so the CRC32 of the chunk's decompressed records is written first: a reader
    that checks CRCs sees the damage even where decompressing does not fail.
    """
    data = bytearray(mcap.read_bytes())
    chunks = [start for opcode, start, _ in mcap_records(data) if opcode == 0x06]
    if len(chunks) < 2:
        raise SystemExit(f"bad_bags: {mcap} has {len(chunks)} chunk(s); give more images (5 or more)")
    start = chunks[1]
    (size,) = struct.unpack_from("<Q", data, start + 16)
    (name_len,) = struct.unpack_from("<I", data, start + 28)
    compression = data[start + 32 : start + 32 + name_len].decode()
    (records_len,) = struct.unpack_from("<Q", data, start + 32 + name_len)
    records = start + 40 + name_len
    if compression not in DECOMPRESS or records_len < 128:
        raise SystemExit(f"bad_bags: unexpected second chunk ({compression!r}, {records_len} bytes)")
    raw = DECOMPRESS[compression](bytes(data[records : records + records_len]))
    struct.pack_into("<I", data, start + 24, crc32(raw))
    middle = records + records_len // 2 - 32
    data[middle : middle + 64] = b"\x5a" * 64
    mcap.write_bytes(data)

    # The damaged chunk must fail: in zstd decoding, or on its size or CRC.
    damaged = bytes(data[records : records + records_len])
    try:
        decoded = DECOMPRESS[compression](damaged)
    except zstd.ZstdError:
        return
    if len(decoded) == size and crc32(decoded) == crc32(raw):
        raise SystemExit("bad_bags: the damaged chunk still decodes to the same records")


def image_bag(bag: Path, frames: list[write_bag.Frame], encoding: str = "mono8",
              chunk_compression: bool = False) -> Path:
    """An mcap image bag of the frames; returns its .mcap file."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    write_bag.write_single(bag, write_bag.build_messages(store, frames, encoding=encoding), store, "mcap",
                           chunk_compression=chunk_compression)
    return bag / f"{bag.name}.mcap"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("outdir", metavar="OUTDIR", type=Path, help="folder to create the bags in")
    parser.add_argument("--images", type=Path, required=True, metavar="DIR",
                        help="folder of gray 8-bit PNG images (at least 5 of 512x512 for corrupt_chunk)")
    args = parser.parse_args()

    pngs = write_bag.list_pngs(args.images)
    times = write_bag.frame_times(len(pngs), 30.0, "1700000000.25", None)
    frames = write_bag.load_frames(pngs, times)
    out = args.outdir.resolve()
    if there := [name for name in NAMES if (out / name).exists()]:
        parser.error(f"already in {out}: {', '.join(there)}")
    out.mkdir(parents=True, exist_ok=True)
    bags = {}

    bags["truncated"] = out / "truncated"
    mcap = image_bag(bags["truncated"], frames)
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) * 6 // 10])
    expect_unreadable(bags["truncated"])

    # rosbags writes a new MCAP chunk when the pending one passes 1 MiB of records, so 512x512
    # mono8 images make one chunk of every 4.
    bags["corrupt_chunk"] = out / "corrupt_chunk"
    mcap = image_bag(bags["corrupt_chunk"], frames, chunk_compression=True)
    corrupt_second_chunk(mcap)
    expect_unreadable(bags["corrupt_chunk"])

    bags["corrupt_chunk_uncompressed"] = out / "corrupt_chunk_uncompressed"
    corrupt_second_chunk(image_bag(bags["corrupt_chunk_uncompressed"], frames))
    expect_unreadable(bags["corrupt_chunk_uncompressed"])

    bags["db3_no_image"] = out / "db3_no_image"
    store = get_typestore(Stores.ROS2_HUMBLE)
    chatter = [write_bag.Message(t, "/chatter", "std_msgs/msg/String", write_bag.string_message(store, f"frame {k}"))
               for k, t in enumerate(times)]
    write_bag.write_single(bags["db3_no_image"], chatter, store, "sqlite3")

    bags["no_metadata"] = out / "no_metadata"
    image_bag(bags["no_metadata"], frames)
    (bags["no_metadata"] / "metadata.yaml").unlink()
    expect_unreadable(bags["no_metadata"])

    bags["wrong_metadata"] = out / "wrong_metadata"
    image_bag(bags["wrong_metadata"], frames)
    (bags["wrong_metadata"] / "metadata.yaml").write_text(BROKEN_YAML)
    expect_unreadable(bags["wrong_metadata"])

    # The file listed is renamed in metadata.yaml (to the name of a split bag's first file);
    # the .mcap itself stays as it was written.
    bags["metadata_missing_file"] = out / "metadata_missing_file"
    mcap = image_bag(bags["metadata_missing_file"], frames)
    metapath = bags["metadata_missing_file"] / "metadata.yaml"
    yaml = write_bag.yaml_io()
    meta = yaml.load(metapath.read_text())
    info = meta["rosbag2_bagfile_information"]
    gone = f"{mcap.stem}_0.mcap"
    info["relative_file_paths"] = [gone]
    info["files"][0]["path"] = gone
    with metapath.open("w") as f:
        yaml.dump(meta, f)
    expect_unreadable(bags["metadata_missing_file"])

    bags["unknown_type"] = out / "unknown_type"
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(FRAME_MSG, "acme_msgs/msg/Frame"))
    frame_type = store.types["acme_msgs/msg/Frame"]
    custom = [write_bag.Message(f.time_ns, "/camera/image_raw", "acme_msgs/msg/Frame",
                                frame_type(width=f.pixels.shape[1], data=np.ascontiguousarray(f.pixels).reshape(-1)))
              for f in frames]
    write_bag.write_single(bags["unknown_type"], custom, store, "mcap")

    bags["float_image"] = out / "float_image"
    image_bag(bags["float_image"], frames, encoding="32FC1")

    for name in ("db3_no_image", "unknown_type", "float_image"):
        read_whole(bags[name])
    assert tuple(bags) == NAMES
    print(json.dumps({name: str(path) for name, path in bags.items()}))


if __name__ == "__main__":
    main()
