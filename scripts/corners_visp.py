"""ViSP's AprilTag benchmark: corner RMS of vservo and libapriltag against projected truth.

Truth, as ViSP's own AprilTag tests define it (modules/detection/test/testAprilTag.cpp): the
camera is fx = fy = 700, u0 = 320, v0 = 240, no distortion; tags 0–2 are 0.25 m and tags 3–4
0.125 m *with* their margin, the detected square being 8/10 of that for tag36h11 and 5/9 for
tagStandard41h12; cMo_<id>.txt is the pose. The four corners (±s/2, ±s/2, 0) are projected
and each detected corner is matched to the nearest.

Pixel convention, checked on the images: with the projection as is, both detectors' corners
sit (−0.62, −0.50) px off on average; shifted by −½ px (ViSP's pixel centres at +½ against
vservo's integers) the mean is (−0.12, 0.00) px and the RMS halves, so −½ is used. What stays
is mostly a per-tag translation that both detectors share to within a few hundredths of a
pixel: the truth is not exact. The script therefore also prints the RMS once one common offset
of the tags in their own plane (2 numbers per family, fitted to the mean of the two detectors)
is removed — about 0.03 of a cell, as a texture sampled half a texel off would give.
"""

import argparse
import json
import math
import os
import subprocess

FAMILIES = {"tag36h11": ("tag36_11", 8 / 10), "tagStandard41h12": ("tag41_12", 5 / 9)}


def pose(path):
    return [list(map(float, line.split())) for line in open(path) if line.strip()]


def project(m, x):
    c = [sum(m[r][k] * x[k] for k in range(3)) + m[r][3] for r in range(3)]
    return (320 + 700 * c[0] / c[2] - 0.5, 240 + 700 * c[1] / c[2] - 0.5)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", required=True)
    ap.add_argument("--data", required=True)
    a = ap.parse_args()
    print(f"{'family':<18} | {'corners':>7} | {'libapriltag':>11} | {'vservo':>7} | "
          f"{'libapriltag*':>12} | {'vservo*':>8} | used (refined/blend/library)")
    for family, (stem, scale) in FAMILIES.items():
        out = subprocess.run([os.path.join(a.bin, "vsbench"), "corners", "--family", family,
                              os.path.join(a.data, f"{stem}_640x480.png")],
                             capture_output=True, text=True, check=True).stdout
        tags = [json.loads(line) for line in out.splitlines()]
        rows = []
        for t in tags:
            s = 0.25 * scale * (0.5 if t["id"] >= 3 else 1.0)
            m = pose(os.path.join(a.data, f"cMo_{t['id']}.txt"))
            for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
                x = (sx * s / 2, sy * s / 2, 0.0)
                p0 = project(m, x)
                e = 1e-6
                px, py = project(m, (x[0] + e * s, x[1], 0)), project(m, (x[0], x[1] + e * s, 0))
                jac = [((px[i] - p0[i]) / e, (py[i] - p0[i]) / e) for i in range(2)]
                near = lambda pts: min(pts, key=lambda q: (q[0] - p0[0]) ** 2 + (q[1] - p0[1]) ** 2)
                rows.append((p0, jac, near(t["library"]), near(t["corners"])))
        # The common in-plane offset (units of the tag's size) best explaining both detectors.
        ata, atb = [[0.0, 0.0], [0.0, 0.0]], [0.0, 0.0]
        for p0, jac, lib, ours in rows:
            m = [(lib[i] + ours[i]) / 2 - p0[i] for i in range(2)]
            for i in range(2):
                for r in range(2):
                    atb[r] += jac[i][r] * m[i]
                    for c in range(2):
                        ata[r][c] += jac[i][r] * jac[i][c]
        det = ata[0][0] * ata[1][1] - ata[0][1] * ata[1][0]
        d = ((ata[1][1] * atb[0] - ata[0][1] * atb[1]) / det, (ata[0][0] * atb[1] - ata[1][0] * atb[0]) / det)

        def rms(k, shifted):
            se = 0.0
            for p0, jac, *pts in rows:
                q = pts[k]
                c = [p0[i] + (jac[i][0] * d[0] + jac[i][1] * d[1] if shifted else 0.0) for i in range(2)]
                se += (q[0] - c[0]) ** 2 + (q[1] - c[1]) ** 2
            return math.sqrt(se / len(rows))

        used = [t["quality"]["used"] if t.get("quality") else "library" for t in tags]
        print(f"{family:<18} | {len(rows):>7} | {rms(0, False):>11.3f} | {rms(1, False):>7.3f} | "
              f"{rms(0, True):>12.3f} | {rms(1, True):>8.3f} | "
              f"{used.count('refined')}/{used.count('blend')}/{used.count('library')}")
    print("RMS in px; * : after the common in-plane offset of the tags is removed (see the script's notes).")


if __name__ == "__main__":
    main()
