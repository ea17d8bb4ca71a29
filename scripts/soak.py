"""A long run, watched: vsrun with JSON lines and a .rrd for many frames, twice — the synthetic
loop, and the bundled video looped through the pipe (ffmpeg -stream_loop -1 … -f yuv4mpegpipe
| vsrun --video -). Prints per run the peak memory at each tenth of the frames, the
frame→command latency p50/p99 of the first and the last 10 % of frames (from the records'
frame_age_ms), the files' sizes, frames lost or unreadable, and whether the .rrd verifies.
Run by scripts/soak.sh."""

import argparse
import json
import os
import subprocess
import time


def rss_kb(pid):
    """(VmRSS, VmHWM) of a process, kB."""
    got = {}
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                k, _, v = line.partition(":")
                if k in ("VmRSS", "VmHWM"):
                    got[k] = int(v.split()[0])
    except OSError:
        pass
    return got.get("VmRSS"), got.get("VmHWM")


def watch(cmd, jsonl, frames, source=None):
    """Runs `cmd` (reading `source`'s stdout when given), sampling its memory against the
    number of records written so far."""
    run = subprocess.Popen(cmd, stdin=source.stdout if source else subprocess.DEVNULL,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if source:
        source.stdout.close()
    marks = [frames * k // 10 for k in range(1, 11)]
    peaks, lines, seen, last_hwm = {}, 0, 0, None
    while run.poll() is None:
        time.sleep(0.5)
        try:
            with open(jsonl, "rb") as f:
                f.seek(seen)
                chunk = f.read()
            seen += len(chunk)
            lines += chunk.count(b"\n")
        except OSError:
            pass
        _, hwm = rss_kb(run.pid)
        last_hwm = hwm or last_hwm
        for m in marks:
            if lines >= m and m not in peaks and hwm:
                peaks[m] = hwm
    # The last tenth ends with the process: its peak is the last one read.
    with open(jsonl, "rb") as f:
        lines = f.read().count(b"\n")
    for m in marks:
        if lines >= m and m not in peaks and last_hwm:
            peaks[m] = last_hwm
    err = run.stderr.read()
    if source:
        source.kill()
        source.wait()
    return run.returncode, err.strip().splitlines()[-1] if err.strip() else "", peaks


def pct(v, p):
    s = sorted(v)
    return s[min(len(s) - 1, int(p * len(s)))] if s else float("nan")


def report(name, code, summary, peaks, jsonl, rrd, frames):
    ages, lost, unreadable, n = [], 0, 0, 0
    with open(jsonl) as f:
        for line in f:
            r = json.loads(line)
            n += 1
            ages.append(r.get("frame_age_ms", float("nan")))
            lost += r["status"] != "tracking"
            unreadable += bool(r.get("unreadable"))
    tenth = max(1, n // 10)
    first, last = ages[:tenth], ages[-tenth:]
    verify = subprocess.run(["rerun", "rrd", "verify", rrd], capture_output=True, text=True)
    mb = lambda kb: f"{kb / 1024:.0f}" if kb else "–"
    print(f"\n{name}: {n} of {frames} frames, vsrun exit {code}")
    print("  peak memory (MB) at each tenth: " + " ".join(mb(peaks.get(frames * k // 10)) for k in range(1, 11)))
    print(f"  frame→command p50 / p99 (ms): first 10 % {pct(first, 0.5):.2f} / {pct(first, 0.99):.2f}, "
          f"last 10 % {pct(last, 0.5):.2f} / {pct(last, 0.99):.2f}")
    print(f"  files: {jsonl} {os.path.getsize(jsonl) / 1e6:.1f} MB, {rrd} {os.path.getsize(rrd) / 1e6:.1f} MB "
          f"(rerun rrd verify: {'ok' if verify.returncode == 0 else 'FAILED ' + verify.stderr.strip()[-200:]})")
    print(f"  lost {lost} (unreadable {unreadable}); {summary[:200]}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", required=True)
    ap.add_argument("--plan", required=True)
    ap.add_argument("--video", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--frames", type=int, default=100_000, help="frames per run (a day at 30 frames/s: 2.6 million)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    vsrun = os.path.join(a.bin, "vsrun")
    seconds = a.frames / 30.0
    for name in ("synthetic loop", "video looped through the pipe"):
        stem = os.path.join(a.out, "synthetic" if name.startswith("synthetic") else "video")
        jsonl, rrd = stem + ".jsonl", stem + ".rrd"
        cmd = [vsrun, "--plan", a.plan, "--duration", f"{seconds:.6f}", "--jsonl", jsonl, "--save", rrd]
        source = None
        if name.startswith("synthetic"):
            cmd += ["--synthetic"]
        else:
            cmd += ["--video", "-"]
            source = subprocess.Popen(["ffmpeg", "-v", "error", "-stream_loop", "-1", "-i", a.video, "-f", "yuv4mpegpipe",
                                       "-pix_fmt", "gray", "-"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        code, summary, peaks = watch(cmd, jsonl, a.frames, source)
        report(name, code, summary, peaks, jsonl, rrd, a.frames)


if __name__ == "__main__":
    main()
