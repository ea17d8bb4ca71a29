"""Lockstep over the pipe: frame written -> its JSON line read, the transfer included.

Decodes a video to gray frames with ffmpeg (before timing), then plays a plant in lockstep
against `vsrun --video -`: writes one YUV4MPEG2 frame, reads one line, repeats. Prints the
latency percentiles. Run by scripts/pipe_bench.sh."""

import json
import subprocess
import sys
import time

from vstools import percentile, y4m_frame, y4m_header

vsrun, plan, video = sys.argv[1:4]
probe = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-show_entries", "stream=width,height",
                        "-of", "csv=p=0", video], capture_output=True, text=True, check=True)
w, h = (int(x) for x in probe.stdout.strip().split(","))
raw = subprocess.run(["ffmpeg", "-v", "error", "-i", video, "-f", "rawvideo", "-pix_fmt", "gray", "-"],
                     capture_output=True, check=True).stdout
n = len(raw) // (w * h)
run = subprocess.Popen([vsrun, "--plan", plan, "--video", "-", "--jsonl", "-"], stdin=subprocess.PIPE,
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
run.stdin.write(y4m_header(w, h, 30))
lat, tracked = [], 0
for k in range(n):
    frame = y4m_frame(raw[k * w * h:(k + 1) * w * h])
    t0 = time.perf_counter()
    run.stdin.write(frame)
    line = run.stdout.readline()
    lat.append((time.perf_counter() - t0) * 1e3)
    tracked += json.loads(line)["status"] == "tracking"
run.stdin.close()
run.wait()
s = sorted(lat[1:])
pct = lambda p: percentile(s, p)
print(f"lockstep over the pipe, {w}x{h} mono, {n} frames ({tracked} tracked): frame written -> command read "
      f"p50 {pct(0.5):.2f} ms, p90 {pct(0.9):.2f} ms, p99 {pct(0.99):.2f} ms, max {s[-1]:.2f} ms")
