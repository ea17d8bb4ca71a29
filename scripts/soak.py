"""A long run, watched: vsrun with JSON lines and a .rrd for many frames, three times — the
synthetic loop, the bundled video looped through the pipe (ffmpeg -stream_loop -1 … -f
yuv4mpegpipe | vsrun --video -), and the synthetic loop streamed to a real Rerun gRPC server
on 127.0.0.1 (`rerun --serve-grpc`, what a viewer connects through) with --connect. Prints per run the peak memory at each tenth of the frames, the
frame→command latency p50/p99 of the first and the last 10 % of frames (from the records'
frame_age_ms), the files' sizes, frames lost or unreadable, and whether the .rrd verifies.
Run by scripts/soak.sh."""

import argparse
import json
import os
import signal
import socket
import subprocess
import time

from vstools import percentile

RUNS = {"synthetic": "synthetic loop", "video": "video looped through the pipe",
        "mp4": "an MP4 file as long as the run (the video asset and a frame reference per frame)",
        "connect": "synthetic loop to a Rerun server (--connect)"}


def long_mp4(video, frames, out):
    """The bundled clip looped into one MP4 of at least `frames` frames (stream copy: no
    re-encoding), made once per length."""
    path = os.path.join(out, f"long-{frames}.mp4")
    if not os.path.exists(path):
        probe = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-count_packets",
                                "-show_entries", "stream=nb_read_packets", "-of", "csv=p=0", video],
                               capture_output=True, text=True, check=True)
        n = int(probe.stdout.strip())
        loops = -(-frames // n)
        subprocess.run(["ffmpeg", "-v", "error", "-y", "-stream_loop", str(loops - 1), "-i", video, "-c", "copy",
                        "-frames:v", str(frames + 1), path], check=True)
    return path


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port, seconds=20):
    end = time.time() + seconds
    while time.time() < end:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return True
        except OSError:
            time.sleep(0.2)
    return False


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


pct = percentile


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
    mb = lambda kb: f"{kb / 1024:.0f}" if kb else "–"
    print(f"\n{name}: {n} of {frames} frames, vsrun exit {code}")
    print("  peak memory (MB) at each tenth: " + " ".join(mb(peaks.get(frames * k // 10)) for k in range(1, 11)))
    print(f"  frame→command p50 / p99 (ms): first 10 % {pct(first, 0.5):.2f} / {pct(first, 0.99):.2f}, "
          f"last 10 % {pct(last, 0.5):.2f} / {pct(last, 0.99):.2f}")
    if rrd:
        verify = subprocess.run(["rerun", "rrd", "verify", rrd], capture_output=True, text=True)
        print(f"  files: {jsonl} {os.path.getsize(jsonl) / 1e6:.1f} MB, {rrd} {os.path.getsize(rrd) / 1e6:.1f} MB "
              f"(rerun rrd verify: {'ok' if verify.returncode == 0 else 'FAILED ' + verify.stderr.strip()[-200:]})")
    else:
        print(f"  files: {jsonl} {os.path.getsize(jsonl) / 1e6:.1f} MB (the recording went to the server)")
    print(f"  lost {lost} (unreadable {unreadable}); {summary[:200]}")
    ok = code == 0 and n >= frames and (not rrd or verify.returncode == 0)
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", required=True)
    ap.add_argument("--plan", required=True)
    ap.add_argument("--video", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--frames", type=int, default=100_000, help="frames per run (a day at 30 frames/s: 2.6 million)")
    ap.add_argument("--runs", default="synthetic,video,mp4,connect", help="which runs, comma-separated: " + ", ".join(RUNS))
    a = ap.parse_args()
    runs = [r.strip() for r in a.runs.split(",") if r.strip()]
    for r in runs:
        if r not in RUNS:
            ap.error(f"unknown run {r!r}; the runs are {', '.join(RUNS)}")
    os.makedirs(a.out, exist_ok=True)
    vsrun = os.path.join(a.bin, "vsrun")
    seconds = a.frames / 30.0
    failed, skipped = [], []
    for run in runs:
        name, stem = RUNS[run], os.path.join(a.out, run)
        jsonl, rrd = stem + ".jsonl", (stem + ".rrd" if run != "connect" else None)
        cmd = [vsrun, "--plan", a.plan, "--duration", f"{seconds:.6f}", "--jsonl", jsonl]
        source, server = None, None
        if run == "connect":
            # The server keeps what it is sent for viewers that join late, up to its limit.
            port = free_port()
            # In a session of its own: `rerun` is a Python wrapper around the viewer binary,
            # and both must go at the end.
            server = subprocess.Popen(["rerun", "--serve-grpc", "--bind", "127.0.0.1", "--port", str(port),
                                       "--server-memory-limit", "500MB"],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
            if not wait_port(port):
                os.killpg(server.pid, signal.SIGKILL)
                print(f"\n{name}: the Rerun server did not start; SKIPPED (not a pass)")
                skipped.append(name)
                continue
            cmd += ["--synthetic", "--connect", f"rerun+http://127.0.0.1:{port}/proxy"]
        elif run == "synthetic":
            cmd += ["--synthetic", "--save", rrd]
        elif run == "mp4":
            cmd += ["--save", rrd, "--video", long_mp4(a.video, a.frames, a.out)]
        else:
            cmd += ["--save", rrd]
            cmd += ["--video", "-"]
            source = subprocess.Popen(["ffmpeg", "-v", "error", "-stream_loop", "-1", "-i", a.video, "-f", "yuv4mpegpipe",
                                       "-pix_fmt", "gray", "-"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        code, summary, peaks = watch(cmd, jsonl, a.frames, source)
        if server:
            os.killpg(server.pid, signal.SIGTERM)
            server.wait()
        if not report(name, code, summary, peaks, jsonl, rrd, a.frames):
            failed.append(name)
    # A skip is not a pass: both end the soak with a non-zero status, named.
    if failed:
        print(f"\nsoak: FAILED: {', '.join(failed)}")
    if skipped:
        print(f"soak: skipped: {', '.join(skipped)}")
    return 1 if failed else 3 if skipped else 0


if __name__ == "__main__":
    raise SystemExit(main())
