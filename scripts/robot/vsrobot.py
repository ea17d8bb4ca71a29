"""A UR5e-like arm on MuJoCo in the loop with vservo, through vservo's own commands only.

  teach: the arm is driven along a smooth joint-space path; its rendered frames stream into
         `vsplan record -` (YUV4MPEG2 on standard input), then `vsplan fit` makes the plan
         with the camera taken from MuJoCo's field of view.
  loop:  from another start: MuJoCo's frame -> `vsrun --video -` (lockstep: one frame
         written, one JSON line read) -> the command in the robot's base or tool frame
         (`--command-frame`) -> joint velocities by damped least squares on MuJoCo's site
         Jacobian, clipped to the joint speed limits -> MuJoCo steps one frame period.

Truth comes from MuJoCo: the tag's pose in the camera. The truth errors are formed against
the desired signals vsrun evaluated for that frame (p_ed = p_e - e_v and Theta_d =
Theta - e_omega from the record), so they are what the plan asked for, measured by the
simulator instead of by the camera.

With --ros2 the loop goes through ROS 2 instead of the pipe: an rclpy node publishes each
frame as sensor_msgs/Image (+ CameraInfo) on /camera/image_raw, `vsrun --ros2-image` answers
with a geometry_msgs/TwistStamped (base_link for the fixed camera, tool0 in hand) and its
record on /vservo/record, and the arm moves by the twist as received. scripts/robot.sh runs
that inside a private network namespace (DDS discovery multicasts on every interface).

Run through scripts/robot.sh, which makes the virtual environment and builds vservo.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time
import zlib

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
import vstools  # noqa: E402  (scripts/vstools.py: one percentile, the Y4M stream)
import struct

import numpy as np
import mujoco

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import arm  # noqa: E402

CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])  # MuJoCo camera axes -> OpenCV camera axes


def write_png(path, gray):
    """An 8-bit gray PNG, by hand (numpy and zlib only)."""
    h, w = gray.shape
    raw = b"".join(b"\0" + gray[r].tobytes() for r in range(h))
    chunk = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)
    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
                + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def rotvec(r):
    """The rotation vector u*theta of a rotation matrix (theta in [0, pi))."""
    c = max(-1.0, min(1.0, (np.trace(r) - 1) / 2))
    th = math.acos(c)
    if th < 1e-9:
        return np.zeros(3)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return w * th / (2 * math.sin(th))


def transform_arg(r, t):
    """vservo's transform argument "rx,ry,rz,tx,ty,tz" (rotation vector, rad; metres)."""
    return ",".join(f"{v:.9f}" for v in (*rotvec(r), *t))


class Sim:
    def __init__(self, scene, tag_png, tag_size, fps, servo):
        self.scene, self.tag_size, self.fps = scene, tag_size, fps
        self.m = mujoco.MjModel.from_xml_string(arm.mjcf(scene, tag_png, tag_size, servo))
        self.d = mujoco.MjData(self.m)
        self.renderer = mujoco.Renderer(self.m, arm.HEIGHT, arm.WIDTH)
        self.substeps = max(1, round(1 / (fps * self.m.opt.timestep)))
        self.lo = np.array([r[0] for r in arm.RANGES])
        self.hi = np.array([r[1] for r in arm.RANGES])
        self.limit_hits = 0

    def close(self):
        self.renderer.close()

    def reset(self, q):
        self.d.qpos[:] = q
        self.d.qvel[:] = 0
        self.d.ctrl[:] = 0
        if self.m.na:
            self.d.act[:] = q  # the integrated-velocity servos' setpoints start where the joints are
        mujoco.mj_forward(self.m, self.d)

    def frame(self):
        """The camera's view as 8-bit luma (ITU-R BT.601 weights)."""
        self.renderer.update_scene(self.d, camera="cam")
        rgb = self.renderer.render().astype(np.float32)
        return np.clip(rgb @ np.array([0.299, 0.587, 0.114], np.float32) + 0.5, 0, 255).astype(np.uint8)

    def step(self, qdot):
        """One frame period: `qdot()` (the joint velocities for the state now) is asked again
        at every physics step, as a robot's Cartesian servo loop re-solves a held twist."""
        for _ in range(self.substeps):
            self.d.ctrl[:] = qdot()
            mujoco.mj_step(self.m, self.d)
        near = (self.d.qpos < self.lo + 1e-3) | (self.d.qpos > self.hi - 1e-3)
        self.limit_hits += int(near.any())

    def camera_pose(self):
        """(R, t) of the OpenCV-convention camera in the world (= robot base) frame."""
        c = self.d.cam("cam")
        return c.xmat.reshape(3, 3) @ CV_FROM_MJ, c.xpos.copy()

    def site_pose(self, name):
        s = self.d.site(name)
        return s.xmat.reshape(3, 3).copy(), s.xpos.copy()

    def tag_corners_world(self):
        """The tag's four black-border corners on its visible face, in the world frame."""
        g = self.d.geom("tag")
        r, p = g.xmat.reshape(3, 3), g.xpos
        h = self.tag_size / 2
        return [p + r @ np.array([x, y, 0.002]) for x, y in ((h, -h), (h, h), (-h, h), (-h, -h))]

    def tag_rotation_in_camera(self):
        rc, _ = self.camera_pose()
        return rc.T @ self.d.geom("tag").xmat.reshape(3, 3)

    def project(self, pw, camera):
        rc, tc = self.camera_pose()
        pc = rc.T @ (pw - tc)
        return np.array([camera["fu_px"] * pc[0] / pc[2] + camera["u0_px"], camera["fv_px"] * pc[1] / pc[2] + camera["v0_px"]]), pc[2]

    def jacobian(self, site):
        jp, jr = np.zeros((3, self.m.nv)), np.zeros((3, self.m.nv))
        mujoco.mj_jacSite(self.m, self.d, jp, jr, self.m.site(site).id)
        return np.vstack([jp, jr])


def y4m_header(fps):
    return vstools.y4m_header(arm.WIDTH, arm.HEIGHT, fps)


def y4m_frame(gray, t):
    return vstools.y4m_frame(gray.tobytes(), t)


class RosLink:
    """The arm's camera and command ends over ROS 2 (rclpy): frame k out, its twist back."""

    def __init__(self, camera, fps):
        import rclpy
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import Image, CameraInfo
        from geometry_msgs.msg import TwistStamped
        from std_msgs.msg import String
        self.rclpy, self.Image = rclpy, Image
        rclpy.init()
        self.node = Node("mujoco_camera")
        self.image_pub = self.node.create_publisher(Image, "/camera/image_raw", qos_profile_sensor_data)
        self.info_pub = self.node.create_publisher(CameraInfo, "/camera/camera_info", qos_profile_sensor_data)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.twists, self.records = [], []
        self.node.create_subscription(TwistStamped, "/servo_node/delta_twist_cmds",
                                      lambda m: self.twists.append((time.perf_counter(), m)), reliable)
        self.node.create_subscription(String, "/vservo/record", lambda m: self.records.append(m.data), reliable)
        info = CameraInfo()
        info.width, info.height, info.distortion_model = arm.WIDTH, arm.HEIGHT, "plumb_bob"
        info.d = [0.0] * 5
        info.k = [camera["fu_px"], 0.0, camera["u0_px"], 0.0, camera["fv_px"], camera["v0_px"], 0.0, 0.0, 1.0]
        self.info, self.fps = info, fps
        self.stamp0 = int(time.time())

    def wait_for_vservo(self, limit=30.0):
        end = time.monotonic() + limit
        while time.monotonic() < end:
            if self.image_pub.get_subscription_count() and self.node.count_publishers("/servo_node/delta_twist_cmds"):
                end2 = time.monotonic() + 0.5
                while time.monotonic() < end2:
                    self.rclpy.spin_once(self.node, timeout_sec=0.05)
                return True
            self.rclpy.spin_once(self.node, timeout_sec=0.05)
        return False

    def exchange(self, k, gray):
        """Publishes frame k; returns (its record line, its twist, image published -> twist received in s)."""
        ns = self.stamp0 * 1_000_000_000 + round(k * 1e9 / self.fps)
        m = self.Image()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        m.header.frame_id = "camera_optical_frame"
        m.height, m.width, m.encoding, m.is_bigendian, m.step = arm.HEIGHT, arm.WIDTH, "mono8", 0, arm.WIDTH
        m.data = gray.tobytes()
        self.info.header = m.header
        n_rec, n_tw = len(self.records), len(self.twists)
        self.info_pub.publish(self.info)
        t0 = time.perf_counter()
        self.image_pub.publish(m)
        end = time.monotonic() + 5.0
        while (len(self.records) == n_rec or len(self.twists) == n_tw) and time.monotonic() < end:
            self.rclpy.spin_once(self.node, timeout_sec=0.002)
        if len(self.records) == n_rec or len(self.twists) == n_tw:
            return None, None, None
        at, tw = self.twists[n_tw]
        return self.records[n_rec].encode() + b"\n", tw, at - t0

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown()


def teaching_path(q0, amp, seconds):
    """A smooth joint-space path that starts and ends at rest: q0 + amp (1 - cos(2 pi t / T)) / 2."""
    w = 2 * math.pi / seconds
    q = lambda t: q0 + amp * (1 - math.cos(w * t)) / 2
    qd = lambda t: amp * w * math.sin(w * t) / 2
    return q, qd


def teach(sim, args, bins, workdir, q_path, qd_path):
    """Records the desired sequence through `vsplan record -`, fits the plan."""
    desired = os.path.join(workdir, "desired")
    with open(os.path.join(workdir, "camera.json"), "w") as f:
        json.dump(arm.intrinsics(), f, indent=2)
    log = open(os.path.join(workdir, "record.log"), "w+")
    rec = subprocess.Popen([bins["vsplan"], "record", "-", desired, "--reference", "0"], stdin=subprocess.PIPE,
                           stdout=subprocess.DEVNULL, stderr=log)
    sim.reset(q_path(0.0))
    rec.stdin.write(y4m_header(args.fps))
    n = round(args.seconds * args.fps)
    ref_pose = None
    for k in range(n + 1):
        t = k / args.fps
        if k == 0:
            ref_pose = (sim.tag_rotation_in_camera(), [sim.project(p, arm.intrinsics()) for p in sim.tag_corners_world()])
        rec.stdin.write(y4m_frame(sim.frame(), t))
        # The teacher's hand: the path's velocity plus a correction towards it.
        t1 = (k + 1) / args.fps
        qd = qd_path(t1) + 5.0 * (q_path(t) - sim.d.qpos)
        sim.step(lambda: qd)  # joint velocities held for the frame
    rec.stdin.close()
    code = rec.wait()
    log.seek(0)
    if code != 0:
        sys.exit(f"robot: vsplan record failed:\n{log.read()}")
    plan = os.path.join(workdir, "plan.json")
    fit = subprocess.run([bins["vsplan"], "fit", desired, "--tag-size", str(args.tag_size), "-o", plan],
                         capture_output=True, text=True)
    if fit.returncode != 0:
        sys.exit(f"robot: vsplan fit failed:\n{fit.stderr}")
    return plan, ref_pose


def dls(j, twist, damping):
    """Damped least squares: q' = J^T (J J^T + lambda^2 I)^-1 twist."""
    return j.T @ np.linalg.solve(j @ j.T + damping ** 2 * np.eye(6), twist)


def loop(sim, args, bins, workdir, plan_path, ref_pose, q_start):
    with open(plan_path) as f:
        plan = json.load(f)
    camera = plan["camera"]
    # Which of the tag's geometric corners is O_1: the one the plan's reference p_1* sees.
    ref_rot, ref_proj = ref_pose
    p1_star = np.array(plan["reference"]["corners"][0])
    o1 = int(np.argmin([np.linalg.norm(p - p1_star) for p, _ in ref_proj]))
    z1_star = ref_proj[o1][1]
    ref_offset = float(np.linalg.norm(ref_proj[o1][0] - p1_star))

    sim.reset(q_start)
    rrd = os.path.join(workdir, f"loop-{sim.scene}.rrd")
    if args.ros2:
        # The arm reads the twists itself (no MoveIt Servo to switch to TWIST).
        cmd = [bins["vsrun"], "--plan", plan_path, "--ros2-image", "/camera/image_raw", "--ros2-wait", "30",
               "--ros2-servo", "none", "--jsonl", os.path.join(workdir, f"loop-{sim.scene}.vsrun.jsonl"), "--save", rrd]
    else:
        cmd = [bins["vsrun"], "--plan", plan_path, "--video", "-", "--jsonl", "-", "--save", rrd]
    if sim.scene == "fixed":
        rc, tc = sim.camera_pose()
        # Base = world here; the command is the twist of O_F (the tag's centre site) in base axes.
        cmd += ["--command-frame", "base", "--base-from-camera", transform_arg(rc, tc)]
        site = "tag_centre"
    else:
        rt, tt = sim.site_pose("tool")
        rc, tc = sim.camera_pose()
        # The hand-eye transform: the camera in the tool (flange) frame.
        cmd += ["--config", "camera-in-hand", "--command-frame", "tool",
                "--tool-from-camera", transform_arg(rt.T @ rc, rt.T @ (tc - tt))]
        site = "tool"
    if args.gains:
        cmd += ["--gains", args.gains]
    cmd += args.vsrun_args.split()
    log = open(os.path.join(workdir, "vsrun.log"), "w+")
    link = None
    if args.ros2:
        run = subprocess.Popen(cmd, stderr=log)
        link = RosLink(camera, args.fps)
        if not link.wait_for_vservo():
            run.terminate()
            sys.exit("robot: vsrun's ROS 2 node did not appear within 30 s")
    else:
        run = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, bufsize=0)
        out = run.stdout
        run.stdin.write(y4m_header(args.fps))
    n = round(args.loop_seconds * args.fps)
    rows, latencies, lost = [], [], 0
    lines = open(os.path.join(workdir, f"loop-{sim.scene}.jsonl"), "wb")
    for k in range(n + 1):
        t = k / args.fps
        img = sim.frame()
        # Truth at this frame: the tag's pose in the camera.
        p1, z1 = sim.project(sim.tag_corners_world()[o1], camera)
        rbar = sim.tag_rotation_in_camera() @ ref_rot.T
        twist = None
        if link:
            line, twist, dt = link.exchange(k, img)
            line = line or b""
            if dt is not None:
                latencies.append(dt * 1e3)
        else:
            t0 = time.perf_counter()
            try:
                run.stdin.write(y4m_frame(img, t))
                line = out.readline()
            except BrokenPipeError:
                line = b""
            latencies.append((time.perf_counter() - t0) * 1e3)
        if not line:
            run.wait()
            log.seek(0)
            sys.exit(f"robot: vsrun ended early at frame {k}:\n{log.read()}")
        lines.write(line)
        r = json.loads(line)
        if r["status"] != "tracking":
            lost += 1
        else:
            m = r["measurement"]
            pe = np.array([m["p1_px"][0], m["p1_px"][1], -math.log(m["alpha1"])])
            ped = pe - np.array(r["e_v"])
            theta_d = np.array(m["theta"]) - np.array(r["e_omega"])
            theta = rotvec(rbar)
            # The measured Theta is kept continuous; pick the true one's equivalent nearest it.
            if np.linalg.norm(theta) > 1e-9:
                alt = theta - 2 * math.pi * theta / np.linalg.norm(theta)
                if np.linalg.norm(alt - np.array(m["theta"])) < np.linalg.norm(theta - np.array(m["theta"])):
                    theta = alt
            ev = np.array([p1[0], p1[1], -math.log(z1_star / z1)]) - ped
            ew = theta - theta_d
            rows.append((t, np.linalg.norm(ev[:2]), math.degrees(np.linalg.norm(ew))))
        if twist is not None:
            # The arm moves by the twist as it arrived over ROS 2.
            v = np.array([twist.twist.linear.x, twist.twist.linear.y, twist.twist.linear.z])
            w = np.array([twist.twist.angular.x, twist.twist.angular.y, twist.twist.angular.z])
        else:
            c = r.get("command_in") or {"v": r["v"], "omega": r["omega"]}
            v, w = np.array(c["v"]), np.array(c["omega"])
        def qdot(v=v, w=w):
            # The twist held until the next frame as a robot's servo loop holds it (at the
            # physics rate, 960 Hz; UR's speedl runs at 500 Hz): in the base's axes (fixed
            # camera), or in the tool's own axes, turning with the tool (in hand).
            if sim.scene != "fixed":
                rt, _ = sim.site_pose("tool")
                v, w = rt @ v, rt @ w
            q = dls(sim.jacobian(site), np.concatenate([v, w]), args.damping)
            over = np.max(np.abs(q) / arm.SPEED_LIMIT)
            return q / over if over > 1 else q
        sim.step(qdot)
    lines.close()
    if link:
        link.close()
        run.send_signal(__import__("signal").SIGTERM)
        rest = b""
        code = run.wait()
    else:
        run.stdin.close()
        rest = out.read()
        code = run.wait()
    log.seek(0)
    summary = log.read().strip().splitlines()
    half = [x for x in rows if x[0] >= args.loop_seconds / 2]
    rms = lambda xs: math.sqrt(sum(x * x for x in xs) / len(xs)) if xs else float("nan")
    lat = sorted(latencies[1:])  # frame 0 includes vsrun's start-up
    pct = lambda p: vstools.percentile(lat, p)
    return {
        "scene": sim.scene, "frames": n + 1, "lost": lost,
        "ev_rms": rms([x[1] for x in half]), "ev_max": max((x[1] for x in half), default=float("nan")),
        "ew_rms": rms([x[2] for x in half]), "ew_max": max((x[2] for x in half), default=float("nan")),
        "ev_start": rows[0][1] if rows else float("nan"), "ew_start": rows[0][2] if rows else float("nan"),
        "lat_p50": pct(0.5), "lat_p99": pct(0.99), "limits": sim.limit_hits, "exit": code,
        "rrd": rrd, "ref_offset_px": ref_offset, "extra_output": len(rest), "summary": summary[-1] if summary else "",
    }


SCENES = {
    # start of the teaching path, its amplitude (rad), the loop's start offset from the path's start
    "fixed": (np.array([0.0, -1.2, 1.5, -0.3, 1.57, 0.0]), np.array([0.12, -0.08, 0.1, 0.15, -0.12, 0.4]),
              np.array([0.04, 0.03, -0.04, 0.05, 0.05, -0.1])),
    "in-hand": (np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0]), np.array([0.12, 0.08, -0.1, 0.1, 0.12, 0.5]),
                np.array([0.03, -0.03, 0.03, -0.04, 0.04, 0.1])),
}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", choices=["fixed", "in-hand", "both"], default="both")
    ap.add_argument("--bin", required=True, help="folder of the vsplan and vsrun binaries")
    ap.add_argument("--out", required=True, help="working folder (plans, recordings)")
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the teaching path")
    ap.add_argument("--loop-seconds", type=float, default=None, help="length of the loop (default: the path's)")
    ap.add_argument("--tag-size", type=float, default=0.08, help="the tag's black border, metres")
    ap.add_argument("--damping", type=float, default=0.02, help="damped least squares lambda")
    ap.add_argument("--servo", choices=["intvelocity", "velocity"], default="intvelocity",
                    help="the joints' servo: a position loop on the integrated velocity command (as a robot's "
                         "controller), or force proportional to the velocity error (falls short against joint damping)")
    ap.add_argument("--gains", default="",
                    help="vsrun --gains (default: none, vsrun's own: gains from time constants for the plan's scene; "
                         "gains.json beside this script holds the gains once tuned by hand for this arm)")
    ap.add_argument("--json", default=None, help="also write the table's figures to this JSON file")
    ap.add_argument("--vsrun-args", default="", help="more vsrun options for the loop, e.g. \"--tau-omega 0.7\"")
    ap.add_argument("--ros2", action="store_true",
                    help="the loop over ROS 2 (Image + CameraInfo out, TwistStamped back) instead of the pipe; "
                         "run inside a private network namespace (scripts/robot.sh --ros2 does)")
    args = ap.parse_args()
    args.loop_seconds = args.loop_seconds or args.seconds
    bins = {b: os.path.join(args.bin, b) for b in ("vsplan", "vsrun", "vsbench")}
    os.makedirs(args.out, exist_ok=True)
    tag_png = os.path.join(args.out, "tag36h11_0.png")
    subprocess.run([bins["vsplan"], "tag", "tag36h11:0", "-o", tag_png, "--cell-px", "32"], check=True,
                   stderr=subprocess.DEVNULL)
    results = []
    for scene in (["fixed", "in-hand"] if args.scene == "both" else [args.scene]):
        workdir = os.path.join(args.out, scene)
        if os.path.isdir(workdir):
            subprocess.run(["rm", "-rf", workdir], check=True)
        os.makedirs(workdir)
        q0, amp, offset = SCENES[scene]
        q_path, qd_path = teaching_path(q0, amp, args.seconds)
        sim = Sim(scene, tag_png, args.tag_size, args.fps, args.servo)
        try:
            plan, ref_pose = teach(sim, args, bins, workdir, q_path, qd_path)
            results.append(loop(sim, args, bins, workdir, plan, ref_pose, q0 + offset))
        finally:
            sim.close()
    print(f"transport: {'ROS 2 (rclpy on Fast DDS <-> vservo node)' if args.ros2 else 'pipe (YUV4MPEG2 in, JSON lines out)'}; "
          f"latency: {'image published -> twist received' if args.ros2 else 'frame written -> line read'}")
    print(f"{'configuration':<14} {'truth e_v RMS / worst (px)':>27} {'truth e_w RMS / worst (deg)':>28} "
          f"{'lost':>9} {'latency p50 / p99 (ms)':>23} {'joint limits':>12}")
    for r in results:
        print(f"{r['scene']:<14} {r['ev_rms']:>13.3f} / {r['ev_max']:<11.3f} {r['ew_rms']:>14.3f} / {r['ew_max']:<11.3f} "
              f"{r['lost']:>4}/{r['frames']:<4} {r['lat_p50']:>11.2f} / {r['lat_p99']:<9.2f} {r['limits']:>12}")
    for r in results:
        print(f"{r['scene']}: start {r['ev_start']:.1f} px, {r['ew_start']:.2f} deg; truth vs detection at the reference "
              f"{r['ref_offset_px']:.3f} px; recording {r['rrd']}; vsrun exit {r['exit']}: {r['summary']}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
