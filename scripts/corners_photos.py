"""Corners on photographs, checked against the tags' own inner edges (no truth needed).

For each tag, `vsbench corners` reports, per corner set (libapriltag's, vservo's), the offsets
between the inner edges of the border ring as the corners' homography predicts them and as the
image has them (vservo::vision::corners::inner_edge_offsets). A corner set that is off moves
the predictions; the image's own blur and noise are common to both. Prints per photo and
overall: tags, edge points, the offsets' RMS for each set, and vservo's choices.
"""

import argparse
import json
import math
import os
import subprocess


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bin", required=True)
    ap.add_argument("--family", default="tag36h11")
    ap.add_argument("images", nargs="+")
    a = ap.parse_args()
    print(f"{'photo':<34} | {'tags':>4} | {'points':>6} | {'libapriltag':>11} | {'vservo':>7} | "
          f"{'better':>6} | used (refined/blend/library)")
    total = {"n": 0, "lib": 0.0, "ours": 0.0, "tags": 0, "better": 0, "used": []}
    for img in a.images:
        out = subprocess.run([os.path.join(a.bin, "vsbench"), "corners", "--family", a.family, img],
                             capture_output=True, text=True, check=True).stdout
        tags = [json.loads(line) for line in out.splitlines()]
        n = lib = ours = better = 0
        used = []
        for t in tags:
            e = t["inner_edges"]
            k = e["library"]["points"]
            if k == 0 or e["corners"]["points"] == 0:
                continue
            n += k
            lib += e["library"]["rms_px"] ** 2 * k
            ours += e["corners"]["rms_px"] ** 2 * e["corners"]["points"]
            better += e["corners"]["rms_px"] <= e["library"]["rms_px"]
            used.append(t["quality"]["used"] if t.get("quality") else "library")
        if n == 0:
            print(f"{os.path.basename(img):<34} | {len(tags):>4} | no inner edge measured")
            continue
        print(f"{os.path.basename(img):<34} | {len(used):>4} | {n:>6} | {math.sqrt(lib / n):>11.3f} | "
              f"{math.sqrt(ours / n):>7.3f} | {better:>3}/{len(used):<2} | "
              f"{used.count('refined')}/{used.count('blend')}/{used.count('library')}")
        total["n"] += n
        total["lib"] += lib
        total["ours"] += ours
        total["tags"] += len(used)
        total["better"] += better
        total["used"] += used
    if total["n"]:
        u = total["used"]
        print(f"{'all':<34} | {total['tags']:>4} | {total['n']:>6} | {math.sqrt(total['lib'] / total['n']):>11.3f} | "
              f"{math.sqrt(total['ours'] / total['n']):>7.3f} | {total['better']:>3}/{total['tags']:<2} | "
              f"{u.count('refined')}/{u.count('blend')}/{u.count('library')}")
    print("RMS (px) of the inner edges' offsets from where each corner set's homography puts them.")


if __name__ == "__main__":
    main()
