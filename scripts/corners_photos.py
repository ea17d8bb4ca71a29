"""Corners on photographs, checked against the tags' own inner edges (no truth needed).

For each tag, `vsbench corners` reports, per corner set (libapriltag's, vservo's), the offsets
between the inner edges of the border ring as the corners' homography predicts them and as the
image has them (vservo::vision::edge_check::inner_edge_offsets). A corner set that is off moves
the predictions; the image's own blur and noise are common to both. Prints per photo and
overall: tags, edge points, the offsets' RMS for each set, and vservo's choices; then the same
RMS over the tags whose corners do not follow bowed sides (the check's homography cannot place
a bent tag's inner edges, so it cannot judge a followed bow).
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
          f"{'better':>6} | used (refined/blend/library) | bowed | {'flat: libapriltag':>17} | {'vservo':>7}")
    def tally():
        """Sums over tags: edge points and squared offsets (all; flat ones: f*), tags, how many
        vservo's corners did at least as well, its choices, tags on followed bows."""
        return {"n": 0, "lib": 0.0, "ours": 0.0, "tags": 0, "better": 0, "used": [], "bowed": 0,
                "fn": 0, "flib": 0.0, "fours": 0.0}

    total = tally()

    def row(name, t):
        if t["n"] == 0:
            print(f"{name:<34} | {t['tags']:>4} | no inner edge measured")
            return
        u = t["used"]
        used = f"{u.count('refined')}/{u.count('blend')}/{u.count('library')}"
        flat = (f"{math.sqrt(t['flib'] / t['fn']):>17.3f} | {math.sqrt(t['fours'] / t['fn']):>7.3f}"
                if t["fn"] else f"{'–':>17} | {'–':>7}")
        print(f"{name:<34} | {t['tags']:>4} | {t['n']:>6} | {math.sqrt(t['lib'] / t['n']):>11.3f} | "
              f"{math.sqrt(t['ours'] / t['n']):>7.3f} | {t['better']:>3}/{t['tags']:<2} | "
              f"{used:<28} | {t['bowed']:>5} | {flat}")

    for img in a.images:
        out = subprocess.run([os.path.join(a.bin, "vsbench"), "corners", "--family", a.family, img],
                             capture_output=True, text=True, check=True).stdout
        tags = [json.loads(line) for line in out.splitlines()]
        this = tally()
        for t in tags:
            e = t["inner_edges"]
            k = e["library"]["points"]
            if k == 0 or e["corners"]["points"] == 0:
                continue
            q = t.get("quality") or {}
            lib, ours = e["library"]["rms_px"] ** 2 * k, e["corners"]["rms_px"] ** 2 * e["corners"]["points"]
            this["n"] += k
            this["lib"] += lib
            this["ours"] += ours
            this["tags"] += 1
            this["better"] += e["corners"]["rms_px"] <= e["library"]["rms_px"]
            this["used"].append(q.get("used", "library"))
            # A tag whose corners follow bowed sides: four corners' homography cannot place a
            # bent tag's inner edges, so the check is only fair on the flat ones.
            if q.get("bowed_sides", 0) and q.get("used") != "library":
                this["bowed"] += 1
            else:
                this["fn"] += k
                this["flib"] += lib
                this["fours"] += ours
        row(os.path.basename(img), this)
        for key in total:
            total[key] += this[key]
    row("all", total)
    print("RMS (px) of the inner edges' offsets from where each corner set's homography puts them; "
          "bowed: tags whose corners follow bowed sides; flat: the others alone.")


if __name__ == "__main__":
    main()
