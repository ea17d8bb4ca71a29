#!/usr/bin/env python3
"""Θ_d, R̄ and e_v errors of a plan (one tag or a board) and a vsrun recording against a dataset's ground truth.

usage: lens_figures.py DATASET PLAN RUN_JSONL  → one JSON line: the medians (and 90th
percentiles) of |Θ_d − Θ_d true| (deg, the plan's samples), the angle between R̄ and the
true R R*ᵀ (deg, vsrun's records) and |e_v(u, v) − true| (px), over tracked frames.
Truth is in ideal pinhole terms (vsplan dataset's truth files and camera.json).
"""
import json, math, sys

def mat(rows): return [list(r) for r in rows]
def mul(a, b): return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]
def tr(a): return [[a[j][i] for j in range(3)] for i in range(3)]
def mv(a, v): return [sum(a[i][k] * v[k] for k in range(3)) for i in range(3)]
def angle(r):
    c = max(-1.0, min(1.0, (r[0][0] + r[1][1] + r[2][2] - 1) / 2))
    return math.acos(c)
def log(r):
    th = angle(r)
    w = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]]
    if th < 1e-9: return [x / 2 for x in w]
    s = th / (2 * math.sin(th))
    return [x * s for x in w]
from vstools import percentile as q

ds, plan_path, run_path = sys.argv[1:4]
cam = json.load(open(f"{ds}/camera.json"))
ref = json.load(open(f"{ds}/reference.json"))
plan = json.load(open(plan_path))
r_star = mat(ref["r_star"]); x_star = ref["x_f_star"]
h = ref["tag"]["size_m"] / 2
s1 = [h, -h, 0.0]
if plan.get("board"):  # O_1 is the board's first tag's s_1
    s1 = plan["board"]["tags"][0]["corners"][0] + [0.0]
def project(rot, x):
    m = [a + b for a, b in zip(mv(rot, s1), x)]
    return cam["fu_px"] * m[0] / m[2] + cam["u0_px"], cam["fv_px"] * m[1] / m[2] + cam["v0_px"], m[2]
z1_star = project(r_star, x_star)[2]
def p_e(rot, x):
    u, v, z = project(rot, x)
    return [u, v, -math.log(z1_star / z)]

desired = {round(r["time_secs"], 6): r for r in map(json.loads, open(f"{ds}/desired/truth.jsonl"))}
theta_err = []
for s in plan["samples"]:
    t = desired.get(round(s["time_secs"], 6))
    if t is None: continue
    want = log(mul(mat(t["rotation"]), tr(r_star)))
    theta_err.append(math.degrees(math.dist(s["theta_d"], want)))

current = [json.loads(l) for l in open(f"{ds}/current_truth.jsonl")]
rbar_err, ev_err = [], []
for r in map(json.loads, open(run_path)):
    if r["status"] != "tracking" or r["frame"] >= len(current): continue
    c = current[r["frame"]]
    d = desired.get(round(c["time_secs"], 6))
    rot = mat(c["rotation"])
    m = r["measurement"]["rotation_bar"]
    rb = mat(m) if isinstance(m[0], list) else tr([m[0:3], m[3:6], m[6:9]])  # nalgebra: column-major
    rbar_err.append(math.degrees(angle(mul(tr(rb), mul(rot, tr(r_star))))))
    if d is not None:
        true_ev = [a - b for a, b in zip(p_e(rot, c["x_f"]), p_e(mat(d["rotation"]), d["x_f"]))]
        ev_err.append(math.hypot(r["e_v"][0] - true_ev[0], r["e_v"][1] - true_ev[1]))
print(json.dumps({"theta_d_deg": [q(theta_err, 0.5), q(theta_err, 0.9)], "rotation_bar_deg": [q(rbar_err, 0.5), q(rbar_err, 0.9)], "e_v_px": [q(ev_err, 0.5), q(ev_err, 0.9)], "samples": len(theta_err), "frames": len(rbar_err)}))
