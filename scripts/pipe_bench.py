"""Lockstep over the pipe: frame written -> its JSON line read, the transfer included.

Decodes a video to gray frames with ffmpeg (before timing), then plays a plant in lockstep
against `vsrun --video -`: writes one YUV4MPEG2 frame, reads one line, repeats. Prints the
latency percentiles. With `--plant-fps F`, the plant runs on a clock of F frames/s: frame k is
written at k / F s (or as soon as the previous line is in, when that is later), and it counts
the frames answered within one period of being written. The clip is played
forward, back and forward again (no jump of the tag between passes). Run by
scripts/pipe_bench.sh."""

import io
import json
import subprocess
import sys
import time

from vstools import gray_frames, percentile, y4m_frame, y4m_header

args = sys.argv[1:]
plant_fps = None
if "--plant-fps" in args:
    i = args.index("--plant-fps")
    plant_fps = float(args[i + 1])
    del args[i:i + 2]
vsrun, plan, video = args[:3]
w, h, gray = gray_frames(video)
n = len(gray)
order = list(range(n)) if plant_fps is None else list(range(n)) + list(range(n - 2, 0, -1)) + list(range(n))
frames = [y4m_frame(gray[k]) for k in order]
run = subprocess.Popen([vsrun, "--plan", plan, "--video", "-", "--jsonl", "-"], stdin=subprocess.PIPE,
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
run.stdin.write(y4m_header(w, h, plant_fps or 30))
# Lines read through a buffer: readline on the unbuffered pipe reads a byte per system call
# (some 3000 for a record, about 2 ms — the plant's own cost, not vsrun's).
lines = io.BufferedReader(run.stdout, 1 << 16)
lat, tracked, in_period = [], 0, 0
period = 1.0 / plant_fps if plant_fps else 0.0
start = time.perf_counter()
for k, frame in enumerate(frames):
    if plant_fps:
        due = start + k * period
        while time.perf_counter() < due:
            pass
    t0 = time.perf_counter()
    run.stdin.write(frame)
    line = lines.readline()
    t1 = time.perf_counter()
    lat.append((t1 - t0) * 1e3)
    in_period += plant_fps is not None and t1 - t0 < period
    tracked += json.loads(line)["status"] == "tracking"
run.stdin.close()
run.wait()
s = sorted(lat[1:])
pct = lambda p: percentile(s, p)
if plant_fps is None:
    print(f"lockstep over the pipe, {w}x{h} mono, {len(frames)} frames ({tracked} tracked): frame written -> command read "
          f"p50 {pct(0.5):.2f} ms, p90 {pct(0.9):.2f} ms, p99 {pct(0.99):.2f} ms, max {s[-1]:.2f} ms")
else:
    print(f"plant at {plant_fps:.0f} frames/s, {w}x{h} mono, {len(frames)} frames ({tracked} tracked): "
          f"answered within the period {in_period} ({100 * in_period / len(frames):.1f} %); frame written -> command read "
          f"p50 {pct(0.5):.3f} ms, p99 {pct(0.99):.3f} ms, max {s[-1]:.2f} ms")
