"""The whole-frame search at the peer's pace: how long vsrun takes for a frame
it must search in full, with nothing queued behind it.

Decodes a clip to gray with ffmpeg (before timing), then plays a plant in lockstep against
`vsrun --video -` (one YUV4MPEG2 frame written, its JSON line read, the next frame), twice:
  A. `--no-track`: every frame searched in full (the tag visible in each);
  B. tracking as by default, the tag covered by a flat patch for 10 frames every 90 (its box
     from run A's corners, grown by half its side): the searches while it is hidden (they find
     nothing) and the one that finds it again.
Prints, per run, vsrun's own decoded → command latency of the full-frame frames (p50, p99, max;
from --stats, so the pipe's transfer is not in it) and the plant's frame written → command
read. Run by scripts/fullframe_bench.sh."""

import json
import os
import subprocess
import sys
import tempfile
import time

from vstools import gray_frames, percentile, y4m_frame, y4m_header

vsrun, plan, video = sys.argv[1:4]
extra = sys.argv[4:]
w, h, frames = gray_frames(video)
n = len(frames)
tmp = tempfile.mkdtemp(prefix="vservo-fullframe-")


def lockstep(args, frame_of, label):
    stats = os.path.join(tmp, label + ".json")
    run = subprocess.Popen([vsrun, "--plan", plan, "--video", "-", "--jsonl", "-", "--stats", stats] + args + extra,
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=0)
    run.stdin.write(y4m_header(w, h, 30))
    recs, lat = [], []
    for k in range(n):
        frame = y4m_frame(frame_of(k))
        t0 = time.perf_counter()
        run.stdin.write(frame)
        line = run.stdout.readline()
        lat.append((time.perf_counter() - t0) * 1e3)
        recs.append(json.loads(line))
    run.stdin.close()
    err = run.stderr.read().decode(errors="replace")
    if run.wait() != 0:
        sys.exit(f"fullframe_bench: vsrun failed: {err}")
    return recs, lat, json.load(open(stats))


def report(label, recs, lat, st):
    full = [k for k, r in enumerate(recs) if r.get("found_by") == "full"]
    lf = st["latency_full"]
    ms = lambda us: float("nan") if us is None else us / 1000
    wr = sorted(lat[k] for k in full)
    found = sum(r["status"] == "tracking" for k, r in enumerate(recs) if k in set(full))
    print(f"{label}: {lf['frames']} full-frame frames ({found} with the tag found), decoded -> command "
          f"p50 {ms(lf['p50_us']):.2f} ms, p99 {ms(lf['p99_us']):.2f} ms, max {ms(lf['max_us']):.2f} ms; "
          f"detect_full mean {st['profile']['detect_full']['mean_us'] / 1000:.2f} ms; "
          f"written -> read p50 {percentile(wr, 0.5):.2f} ms, max {percentile(wr, 1.0):.2f} ms")
    slow = sorted(full, key=lambda k: -lat[k])[:5]
    print("  slowest (frame: written -> read ms): " + ", ".join(f"{k}: {lat[k]:.1f}" for k in slow))


recs_a, lat_a, st_a = lockstep(["--no-track"], lambda k: frames[k], "all-full")
report(f"{w}x{h}, every frame searched in full (--no-track)", recs_a, lat_a, st_a)

# The tag's box per frame (from run A), grown by half its side, covered with a flat patch.
boxes = []
for r in recs_a:
    c = r.get("corners")
    if not c:
        boxes.append(None)
        continue
    xs, ys = [p[0] for p in c], [p[1] for p in c]
    m = 0.5 * max(max(xs) - min(xs), max(ys) - min(ys))
    boxes.append((max(0, int(min(xs) - m)), max(0, int(min(ys) - m)), min(w, int(max(xs) + m) + 1),
                  min(h, int(max(ys) + m) + 1)))


def covered(k):
    b = boxes[k]
    if k % 90 < 80 or b is None:
        return frames[k]
    x0, y0, x1, y1 = b
    f = bytearray(frames[k])
    for y in range(y0, y1):
        f[y * w + x0:y * w + x1] = b"\x80" * (x1 - x0)
    return bytes(f)


recs_b, lat_b, st_b = lockstep([], covered, "covered")
lost = sum(r["status"] != "tracking" for r in recs_b)
report(f"{w}x{h}, tracking, the tag covered 10 frames every 90 ({lost} frames not tracking)", recs_b, lat_b, st_b)
