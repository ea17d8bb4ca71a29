"""What the scripts share: one percentile (the definition vsrun's summary uses), a clip
decoded to gray frames, and the YUV4MPEG2 stream vsrun reads on standard input
(`--video -`)."""

import subprocess


def percentile(values, p):
    """The value at rank round((n − 1) · p) of the sorted values (p in [0, 1]: 0 the least,
    1 the greatest), as vsrun's summary and --stats take it; NaN for no values."""
    s = sorted(values)
    if not s:
        return float("nan")
    return s[min(len(s) - 1, max(0, round((len(s) - 1) * p)))]


def gray_frames(video):
    """(width, height, frames) of `video` decoded to 8-bit gray by ffmpeg: each frame its
    width × height bytes."""
    probe = subprocess.run(["ffprobe", "-v", "error", "-select_streams", "v:0", "-show_entries",
                            "stream=width,height", "-of", "csv=p=0", video], capture_output=True, text=True, check=True)
    w, h = (int(x) for x in probe.stdout.strip().split(","))
    raw = subprocess.run(["ffmpeg", "-v", "error", "-i", video, "-f", "rawvideo", "-pix_fmt", "gray", "-"],
                         capture_output=True, check=True).stdout
    return w, h, [raw[k * w * h:(k + 1) * w * h] for k in range(len(raw) // (w * h))]


def y4m_header(width, height, fps, colour="mono"):
    """A YUV4MPEG2 stream header: progressive, square pixels, the rate as a fraction of 1000."""
    return f"YUV4MPEG2 W{width} H{height} F{round(fps * 1000)}:1000 Ip A1:1 C{colour}\n".encode()


def y4m_frame(planes, time_secs=None):
    """One frame: its planes' bytes, with the source's clock as XTIME (vservo's FRAME parameter;
    without it vsrun takes frame k at k / rate)."""
    head = b"FRAME\n" if time_secs is None else f"FRAME XTIME={time_secs:.6f}\n".encode()
    return head + bytes(planes)
