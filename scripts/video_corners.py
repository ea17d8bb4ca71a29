"""Corners measured on a rendered video against its ground truth (the gray
read from the decoder must keep the corners' accuracy): each tracked frame's four corners from
vsrun's JSON lines against the tag's true corners projected from the dataset's poses (the
nearest true corner for each, so no order is assumed). Prints the RMS and the largest error.
Usage: python3 scripts/video_corners.py RUN.jsonl DATASET_DIR   (e.g. datasets/paper)"""

import json
import math
import sys

run, ds = sys.argv[1:3]
cam = json.load(open(f"{ds}/camera.json"))
ref = json.load(open(f"{ds}/reference.json"))
h = ref["tag"]["size_m"] / 2
truth = [json.loads(line) for line in open(f"{ds}/current_truth.jsonl")]


def project(rot, x, s):
    m = [sum(rot[i][j] * s[j] for j in range(3)) + x[i] for i in range(3)]
    return cam["fu_px"] * m[0] / m[2] + cam["u0_px"], cam["fv_px"] * m[1] / m[2] + cam["v0_px"]


errs, frames = [], 0
for r in map(json.loads, open(run)):
    if r["status"] != "tracking" or not r.get("corners") or r["frame"] >= len(truth):
        continue
    t = truth[r["frame"]]
    true = [project(t["rotation"], t["x_f"], [a, b, 0.0]) for a in (h, -h) for b in (h, -h)]
    for c in r["corners"]:
        errs.append(min(math.dist(c, p) for p in true))
    frames += 1
errs.sort()
rms = math.sqrt(sum(e * e for e in errs) / len(errs))
print(json.dumps({"frames": frames, "corner_rms_px": round(rms, 5), "p50_px": round(errs[len(errs) // 2], 5),
                  "max_px": round(errs[-1], 5)}))
