"""A stand-in for Humble's MoveIt Servo on stock rclpy (Fast DDS, PyPI wheels): the services
`~/start_servo`, `~/pause_servo`, `~/unpause_servo` (std_srvs/srv/Trigger) and the status on
`~/status` (std_msgs/msg/Int8), as Humble's servo_node offers them: every type here is in the
wheels, so this peer checks vservo's service calls in Fast DDS's mapping (the request's
identity in the related-sample-identity parameter) where fake_servo.py checks Cyclone's.

Ignores twists until started; publishes its status every 0.1 s (as Servo does every cycle):
NO_WARNING, then --halt CODE from the --halt-from-th
accepted twist for --halt-for twists, then NO_WARNING. Writes what happened as JSON (--out).
Run it only inside a private network namespace.
"""
import argparse
import json
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import TwistStamped
from std_msgs.msg import Int8
from std_srvs.srv import Trigger


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--halt", type=int, default=4)
    ap.add_argument("--halt-from", type=int, default=20)
    ap.add_argument("--halt-for", type=int, default=15)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    rclpy.init()
    node = Node("servo_node")
    events, state = [], {"started": False, "accepted": 0, "ignored": 0, "halt_end": None, "done": False,
                      "code": 0, "started_at": None}

    def service(name):
        def answer(req, resp):
            if name == "start_servo":
                state["started"] = True
                state["started_at"] = time.monotonic()
            events.append({"t": time.time(), "what": name})
            resp.success, resp.message = True, name
            return resp
        node.create_service(Trigger, f"~/{name}", answer)

    for name in ("start_servo", "pause_servo", "unpause_servo"):
        service(name)
    status = node.create_publisher(Int8, "~/status", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))

    def publish(code):
        status.publish(Int8(data=code))
        events.append({"t": time.time(), "what": "status", "code": code})

    def on_twist(m):
        if not state["started"]:
            state["ignored"] += 1
            return
        state["accepted"] += 1
        k = state["accepted"]
        # The halt no sooner than 1.5 s after the start (vservo's status reader, matched in the
        # same discovery as the service, has had time to match: a volatile status sent before
        # reaches nobody; rclpy's subscription count does not see vservo's reader).
        settled = time.monotonic() - state["started_at"] > 1.5
        if k >= a.halt_from and state["halt_end"] is None and settled:
            state["code"] = a.halt
            publish(a.halt)
            state["halt_end"] = k + a.halt_for
        if state["halt_end"] is not None and not state["done"] and k >= state["halt_end"]:
            state["done"] = True
            state["code"] = 0
            publish(0)

    node.create_subscription(TwistStamped, "~/delta_twist_cmds", on_twist,
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    end = time.monotonic() + a.seconds
    next_status = 0.0
    while time.monotonic() < end:
        # The current code, again and again, as Servo publishes its status every cycle.
        if time.monotonic() > next_status:
            publish(state["code"])
            next_status = time.monotonic() + 0.1
        rclpy.spin_once(node, timeout_sec=0.02)
    with open(a.out, "w") as f:
        json.dump({"events": events, "accepted": state["accepted"], "ignored": state["ignored"]}, f)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
