"""A UR5e-like six-axis arm in MJCF, written from the UR5e's published kinematic and
inertial figures (DH: d1 = 0.1625, a2 = -0.425, a3 = -0.3922, d4 = 0.1333, d5 = 0.0997,
d6 = 0.0996 m; link masses 3.761, 8.058, 2.846, 1.37, 1.3, 0.365 kg; joint speed limit
180 deg/s; joint ranges +-2 pi, the elbow +-pi), and the two scenes of the paper:

  fixed:   a camera on a stand watches the tag on the flange (Section II-V);
  in-hand: the camera on the flange looks down at the tag on the table (Section VII).

The arm's joints are driven by integrated-velocity servos (a velocity interface, as a
robot controller offers one) with gravity compensated, as a robot's own controller does.
MuJoCo cameras look along their -z with +y up in the image; vservo's camera frame is x
right, y down, z forward (OpenCV's): the two differ by diag(1, -1, -1).
"""

import math

import numpy as np

JOINTS = ["shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"]
# rad/s (180 deg/s on every joint of a UR5e)
SPEED_LIMIT = np.full(6, math.pi)
RANGES = [(-2 * math.pi, 2 * math.pi)] * 2 + [(-math.pi, math.pi)] + [(-2 * math.pi, 2 * math.pi)] * 3
TORQUE = [150, 150, 150, 28, 28, 28]

WIDTH, HEIGHT, FOVY_DEG = 640, 480, 45.0


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """MJCF xyaxes of a camera at `eye` looking at `target` (camera -z along the view)."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    z = eye - target
    z /= np.linalg.norm(z)
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross((0.0, 1.0, 0.0), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return " ".join(f"{v:.9f}" for v in (*x, *y))


def intrinsics(width=WIDTH, height=HEIGHT, fovy_deg=FOVY_DEG):
    """vservo's camera JSON for a MuJoCo camera: fovy is vertical, f = (H/2)/tan(fovy/2); the
    principal point is the image centre, (W-1)/2, (H-1)/2 with pixel centres at integers."""
    f = (height / 2) / math.tan(math.radians(fovy_deg) / 2)
    return {"fu_px": f, "fv_px": f, "u0_px": (width - 1) / 2, "v0_px": (height - 1) / 2,
            "skew_angle_rad": math.pi / 2, "width_px": width, "height_px": height}


def _link(name, pos, quat, axis, mass, length, radius, joint_range, inner, damping=2.0):
    lo, hi = joint_range
    geoms = (f'<geom type="capsule" fromto="0 0 0 {length[0]} {length[1]} {length[2]}" size="{radius}" '
             f'mass="{mass}" material="arm"/>')
    return (f'<body name="{name}_link" pos="{pos}" quat="{quat}" gravcomp="1">'
            f'<joint name="{name}" axis="{axis}" range="{lo} {hi}" damping="{damping}" armature="0.1"/>'
            f'{geoms}{inner}</body>')


def mjcf(scene, tag_png, tag_size, servo="intvelocity"):
    """The MJCF text of one scene, its joints driven by `servo` ("intvelocity" or "velocity",
    below). The tag plate is `tag_size` across its black border; the texture is the tag as
    printed with its white margin, so the plate is the whole bitmap."""
    if scene not in ("fixed", "in-hand"):
        raise ValueError(scene)
    # The bitmap of tag36h11 is 10 cells with the border square 8 cells across.
    plate = tag_size * 10 / 8
    h = plate / 2
    r2 = math.sqrt(0.5)
    tag_geom = lambda pos, quat: (
        f'<geom name="tag" type="box" pos="{pos}" quat="{quat}" size="{h} {h} 0.002" material="tag" contype="0" conaffinity="0"/>')
    # The flange: wrist_3's +y; a frame there with z along the flange's normal.
    if scene == "fixed":
        flange = (f'<body name="flange" pos="0 0.0996 0" quat="{r2} {-r2} 0 0">'
                  f'<site name="tool" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>'
                  f'{tag_geom("0 0 0.004", "1 0 0 0")}'
                  f'<site name="tag_centre" pos="0 0 0.006" size="0.004" rgba="0 0 0 0"/></body>')
        # On a stand 0.6 m in front of where the flange starts, looking at it.
        camera = f'<camera name="cam" pos="1.2 0.13 0.5" xyaxes="{look_at((1.2, 0.13, 0.5), (0.63, 0.13, 0.34))}" fovy="{FOVY_DEG}"/>'
        table_tag = ""
    else:
        # The camera looks out of the flange along its normal (camera -z = flange z).
        flange = (f'<body name="flange" pos="0 0.0996 0" quat="{r2} {-r2} 0 0">'
                  f'<site name="tool" pos="0 0 0" size="0.005" rgba="0 0 0 0"/>'
                  f'<geom type="box" pos="0 0 0.02" size="0.03 0.02 0.02" rgba="0.15 0.15 0.15 1" contype="0" conaffinity="0"/>'
                  f'<camera name="cam" pos="0 0.05 0.04" quat="0 1 0 0" fovy="{FOVY_DEG}"/></body>')
        camera = ""
        table_tag = f'<body name="table_tag" pos="0.45 0.18 0.002">{tag_geom("0 0 0", "1 0 0 0")}</body>'
    wrist3 = _link("wrist_3", "0 0 0.0997", "1 0 0 0", "0 1 0", 0.365, (0, 0.04, 0), 0.035, RANGES[5], flange)
    wrist2 = _link("wrist_2", "0 0.127 0", "1 0 0 0", "0 0 1", 1.3, (0, 0, 0.09), 0.04, RANGES[4], wrist3)
    wrist1 = _link("wrist_1", "0 0 0.3922", f"{r2} 0 {r2} 0", "0 1 0", 1.37, (0, 0.12, 0), 0.04, RANGES[3], wrist2)
    forearm = _link("elbow", "0 -0.131 0.425", "1 0 0 0", "0 1 0", 2.846, (0, 0, 0.39), 0.045, RANGES[2], wrist1)
    upper = _link("shoulder_lift", "0 0.138 0", f"{r2} 0 {r2} 0", "0 1 0", 8.058, (0, 0, 0.425), 0.06, RANGES[1], forearm)
    shoulder = _link("shoulder_pan", "0 0 0.1625", "1 0 0 0", "0 0 1", 3.761, (0, 0, 0.1), 0.06, RANGES[0], upper)
    # Integrated-velocity servos, as a robot controller's velocity interface works: the
    # commanded joint velocity is integrated into a position setpoint that a stiff PD loop
    # follows (force = kp (q_set - q) - kv q', within the joint's torque), so the joint moves
    # at the commanded velocity with a small lag and no steady deficit. (A bare velocity
    # servo, force = kv (q'_cmd - q'), falls 3-6 % short on the wrists against the joints'
    # damping: servo="velocity", docs/known-issues.md.) Gravity is compensated on every link.
    if servo == "velocity":
        actuators = "".join(
            f'<velocity name="{j}_v" joint="{j}" kv="{kv}" forcerange="{-t} {t}"/>'
            for j, t, kv in zip(JOINTS, TORQUE, [400, 400, 300, 60, 60, 30]))
    else:
        actuators = "".join(
            f'<intvelocity name="{j}_v" joint="{j}" kp="{kp}" kv="{kv}" actrange="{lo} {hi}" forcerange="{-t} {t}"/>'
            for j, t, kp, kv, (lo, hi) in zip(JOINTS, TORQUE, [8000, 8000, 5000, 800, 800, 400],
                                             [400, 400, 300, 60, 60, 30], RANGES))
    return f"""<mujoco model="vservo-ur5e-{scene}">
  <compiler angle="radian"/>
  <!-- No contacts: the links' capsules overlap at the joints, and the paths stay clear. -->
  <default><geom contype="0" conaffinity="0"/></default>
  <option timestep="{1 / 960:.9f}" integrator="implicitfast"/>
  <visual><global offwidth="{WIDTH}" offheight="{HEIGHT}"/><quality shadowsize="0"/></visual>
  <asset>
    <texture name="tag" type="2d" file="{tag_png}"/>
    <material name="tag" texture="tag" emission="1" specular="0" shininess="0" rgba="1 1 1 1"/>
    <material name="arm" rgba="0.55 0.6 0.65 1"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.35 0.35 0.38" rgb2="0.45 0.45 0.48" width="256" height="256"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0.5 0 2.5" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="floor" type="plane" size="3 3 0.1" material="floor"/>
    {camera}
    {table_tag}
    <body name="base" pos="0 0 0">
      <geom type="cylinder" size="0.075 0.05" pos="0 0 0.05" material="arm"/>
      {shoulder}
    </body>
  </worldbody>
  <actuator>{actuators}</actuator>
</mujoco>
"""
