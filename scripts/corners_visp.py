"""ViSP's AprilTag benchmark: corner RMS of vservo and libapriltag against projected truth.

Truth, as ViSP's own AprilTag tests define it (modules/detection/test/testAprilTag.cpp): the
camera is fx = fy = 700, u0 = 320, v0 = 240, no distortion; tags 0–2 are 0.25 m and tags 3–4
0.125 m *with* their margin, the detected square being 8/10 of that for tag36h11 and 5/9 for
tagStandard41h12; cMo_<id>.txt is the pose. The four corners (±s/2, ±s/2, 0) are projected
and each detected corner is matched to the nearest.

Pixel convention, checked on the images: with the projection as is, both detectors' corners
sit (−0.62, −0.50) px off on average; shifted by −½ px (ViSP's pixel centres at +½ against
vservo's integers) the mean is (−0.12, 0.00) px and the RMS halves, so −½ is used. What stays
is mostly an error that both detectors share to within a few hundredths of a pixel: the
stated geometry is not exact. The script therefore also prints the RMS once one common error of
the tags' squares in their own plane (fitted per family to the mean of the two detectors) is
removed: an offset (2 numbers), then an offset and a scale (3 numbers), printed with the
RMS. The images themselves are sharp (edges ~1 px wide, a texture finer than the pixels);
what the fitted geometry leaves measures the detectors, the raw RMS mostly ViSP's geometry
(figures: docs/corners.md).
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
          f"{'libapriltag*':>12} | {'vservo*':>8} | {'libapriltag**':>13} | {'vservo**':>9} | "
          f"scale, offset (tag sizes) | used (refined/blend/library)")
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
                rows.append((p0, jac, (sx / 2, sy / 2), near(t["library"]), near(t["corners"])))
        # The common in-plane error of the stated geometry (units of the tag's size) best
        # explaining both detectors: an offset (dx, dy), then also a scale k of the square.
        def fit(cols):
            n = len(cols)
            ata, atb = [[0.0] * n for _ in range(n)], [0.0] * n
            for p0, jac, xs, lib, ours in rows:
                m = [(lib[i] + ours[i]) / 2 - p0[i] for i in range(2)]
                for i in range(2):
                    a = [f(jac[i], xs) for f in cols]
                    for r in range(n):
                        atb[r] += a[r] * m[i]
                        for c in range(n):
                            ata[r][c] += a[r] * a[c]
            return [ata, atb]

        def solve(ata, atb):
            n = len(atb)
            m = [row[:] + [b] for row, b in zip(ata, atb)]
            for c in range(n):
                piv = max(range(c, n), key=lambda r: abs(m[r][c]))
                m[c], m[piv] = m[piv], m[c]
                for r in range(n):
                    if r != c:
                        f = m[r][c] / m[c][c]
                        m[r] = [x - f * y for x, y in zip(m[r], m[c])]
            return [m[r][n] / m[r][r] for r in range(n)]

        offset = [lambda j, xs: j[0], lambda j, xs: j[1]]
        scaled = offset + [lambda j, xs: j[0] * xs[0] + j[1] * xs[1]]
        fits = {name: (cols, solve(*fit(cols))) for name, cols in (("offset", offset), ("scaled", scaled))}

        def rms(k, model=None):
            se = 0.0
            for p0, jac, xs, *pts in rows:
                q = pts[k]
                c = list(p0)
                if model:
                    cols, beta = fits[model]
                    c = [p0[i] + sum(b * f(jac[i], xs) for b, f in zip(beta, cols)) for i in range(2)]
                se += (q[0] - c[0]) ** 2 + (q[1] - c[1]) ** 2
            return math.sqrt(se / len(rows))

        used = [t["quality"]["used"] if t.get("quality") else "library" for t in tags]
        dx, dy, k = fits["scaled"][1]
        print(f"{family:<18} | {len(rows):>7} | {rms(0):>11.3f} | {rms(1):>7.3f} | "
              f"{rms(0, 'offset'):>12.3f} | {rms(1, 'offset'):>8.3f} | "
              f"{rms(0, 'scaled'):>13.3f} | {rms(1, 'scaled'):>9.3f} | "
              f"{1 + k:.4f}, ({dx:+.4f}, {dy:+.4f}) | "
              f"{used.count('refined')}/{used.count('blend')}/{used.count('library')}")
    print("RMS in px; * : after one in-plane offset of the tags per family is removed; ** : after an "
          "offset and a scale of the square (fitted to the mean of the two detectors; see the notes).")


if __name__ == "__main__":
    main()
