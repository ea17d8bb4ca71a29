"""A stand-in MoveIt Servo on Eclipse Cyclone DDS (PyPI `cyclonedds`, no ROS layer), for
vservo's handshake, pause and status, both generations of Servo's interface:

- jazzy (moveit_servo's servo_node.hpp): `~/switch_command_type`
  (moveit_msgs/srv/ServoCommandType: `int8 command_type` JOINT_JOG 0, TWIST 1, POSE 2 ---
  `bool success`), `~/pause_servo` (std_srvs/srv/SetBool), `~/status`
  (moveit_msgs/msg/ServoStatus: `int8 code`, `string message`);
- humble (servo_node.h): `~/start_servo`, `~/pause_servo`, `~/unpause_servo`
  (std_srvs/srv/Trigger: --- `bool success`, `string message`), `~/status` (std_msgs/msg/Int8).

Like Servo it ignores every twist on `~/delta_twist_cmds` until it is switched to TWIST
(jazzy) or started (humble), and counts what it accepted and ignored. It publishes a status
(NO_WARNING), then a halt (--halt CODE) from the --halt-from-th accepted twist for
--halt-for more twists, then NO_WARNING again. It can call vservo's own `~/set_enabled` (--disable-at,
--enable-at: accepted-twist counts). With --discovery it also reads `ros_discovery_info` with
Humble's 24-byte GIDs (rmw_dds_common/msg/Gid.msg before Iron: `uint8[24] data`) and the DDS
publications, to check vservo's node and endpoints as Humble's graph sees them.

Services are carried as rmw_cyclonedds_cpp carries them (vservo runs with
RMW_IMPLEMENTATION=rmw_cyclonedds_cpp against it): DDS topics `rq/<service>Request` and
`rr/<service>Reply`, types `<pkg>::srv::dds_::<Srv>_Request_` / `_Response_`, each sample the
request header of rmw_cyclonedds's serdata.hpp (`struct cdds_request_header { uint64_t guid;
int64_t seq; }`) then the request or response fields; the reply echoes the request's header.

Writes what happened as JSON (--out). Run it only inside a private network namespace.
"""
import argparse
import json
import os
import random
import sys
import time
from dataclasses import dataclass

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, int8, int64, sequence, uint8, uint64
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from cyclone_listener import TwistStamped  # noqa: E402


# moveit_msgs/srv/ServoCommandType, behind rmw_cyclonedds's request header.
@dataclass
class ServoCommandTypeRequest(IdlStruct, typename="moveit_msgs::srv::dds_::ServoCommandType_Request_"):
    guid: uint64
    seq: int64
    command_type: int8


@dataclass
class ServoCommandTypeResponse(IdlStruct, typename="moveit_msgs::srv::dds_::ServoCommandType_Response_"):
    guid: uint64
    seq: int64
    success: bool


# std_srvs/srv/SetBool.
@dataclass
class SetBoolRequest(IdlStruct, typename="std_srvs::srv::dds_::SetBool_Request_"):
    guid: uint64
    seq: int64
    data: bool


@dataclass
class SetBoolResponse(IdlStruct, typename="std_srvs::srv::dds_::SetBool_Response_"):
    guid: uint64
    seq: int64
    success: bool
    message: str


# std_srvs/srv/Trigger: an empty request, which rosidl gives one placeholder byte.
@dataclass
class TriggerRequest(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Request_"):
    guid: uint64
    seq: int64
    structure_needs_at_least_one_member: uint8


@dataclass
class TriggerResponse(IdlStruct, typename="std_srvs::srv::dds_::Trigger_Response_"):
    guid: uint64
    seq: int64
    success: bool
    message: str


# moveit_msgs/msg/ServoStatus (jazzy) and std_msgs/msg/Int8 (humble).
@dataclass
class ServoStatus(IdlStruct, typename="moveit_msgs::msg::dds_::ServoStatus_"):
    code: int8
    message: str


@dataclass
class Int8(IdlStruct, typename="std_msgs::msg::dds_::Int8_"):
    data: int8


# rmw_dds_common/msg/{Gid,NodeEntitiesInfo,ParticipantEntitiesInfo} as Humble has them.
@dataclass
class Gid24(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: array[uint8, 24]


@dataclass
class NodeEntitiesInfo24(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: str
    node_name: str
    reader_gid_seq: sequence[Gid24]
    writer_gid_seq: sequence[Gid24]


@dataclass
class ParticipantEntitiesInfo24(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: Gid24
    node_entities_info_seq: sequence[NodeEntitiesInfo24]


# Plain CDR (XCDR1), as ROS 2 writes it; reliable, volatile, keep-last 10 (rmw's services).
XCDR1 = Policy.DataRepresentation(use_cdrv0_representation=True)
RELIABLE = Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000), Policy.History.KeepLast(10),
               Policy.Durability.Volatile, XCDR1)

JAZZY_NAMES = {-1: "INVALID", 0: "NO_WARNING", 2: "HALT_FOR_SINGULARITY", 5: "HALT_FOR_COLLISION", 6: "JOINT_BOUND"}


class Service:
    """One service's request reader and reply writer."""

    def __init__(self, dp, name, req_t, resp_t):
        self.reader = DataReader(dp, Topic(dp, f"rq/{name}Request", req_t), qos=RELIABLE)
        self.writer = DataWriter(dp, Topic(dp, f"rr/{name}Reply", resp_t), qos=RELIABLE)

    def requests(self):
        return [s for s in self.reader.take(N=16) if hasattr(s, "guid")]


class ClientOf:
    """A client of one of vservo's services, as rmw_cyclonedds_cpp calls it."""

    def __init__(self, dp, name, req_t, resp_t):
        self.writer = DataWriter(dp, Topic(dp, f"rq/{name}Request", req_t), qos=RELIABLE)
        self.reader = DataReader(dp, Topic(dp, f"rr/{name}Reply", resp_t), qos=RELIABLE)
        self.guid = random.getrandbits(63)
        self.seq = 0
        self.req_t = req_t

    def call(self, timeout=5.0, **fields):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.seq += 1
            self.writer.write(self.req_t(guid=self.guid, seq=self.seq, **fields))
            until = time.monotonic() + 0.5
            while time.monotonic() < until:
                for r in self.reader.take(N=8):
                    if getattr(r, "guid", None) == self.guid and r.seq == self.seq:
                        return {"success": r.success, "message": r.message}
                time.sleep(0.005)
        return {"error": "no answer"}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--generation", choices=["jazzy", "humble"], default="jazzy")
    ap.add_argument("--node", default="servo_node")
    ap.add_argument("--seconds", type=float, default=10.0, help="stop after this long")
    ap.add_argument("--halt", type=int, default=None, help="the halt code to publish")
    ap.add_argument("--halt-from", type=int, default=30, help="from this accepted twist")
    ap.add_argument("--halt-for", type=int, default=20, help="… for this many more twists")
    ap.add_argument("--disable-at", type=int, default=-1, help="call vservo's set_enabled false at this accepted twist")
    ap.add_argument("--enable-at", type=int, default=-1, help="… and true at this one")
    ap.add_argument("--vservo", default="vservo", help="vservo's node name")
    ap.add_argument("--discovery", action="store_true", help="read ros_discovery_info as Humble's graph does")
    ap.add_argument("--out", required=True)
    a = ap.parse_args()

    dp = DomainParticipant(0)
    n = a.node.strip("/")
    events = []

    def event(what, **kw):
        events.append({"t": time.time(), "what": what, **kw})

    if a.generation == "jazzy":
        switch = Service(dp, f"{n}/switch_command_type", ServoCommandTypeRequest, ServoCommandTypeResponse)
        pause = Service(dp, f"{n}/pause_servo", SetBoolRequest, SetBoolResponse)
        status_w = DataWriter(dp, Topic(dp, f"rt/{n}/status", ServoStatus), qos=RELIABLE)
    else:
        start = Service(dp, f"{n}/start_servo", TriggerRequest, TriggerResponse)
        pause = Service(dp, f"{n}/pause_servo", TriggerRequest, TriggerResponse)
        unpause = Service(dp, f"{n}/unpause_servo", TriggerRequest, TriggerResponse)
        status_w = DataWriter(dp, Topic(dp, f"rt/{n}/status", Int8), qos=RELIABLE)
    twists = DataReader(dp, Topic(dp, f"rt/{n}/delta_twist_cmds", TwistStamped), qos=RELIABLE)
    set_enabled = ClientOf(dp, f"{a.vservo}/set_enabled", SetBoolRequest, SetBoolResponse)
    if a.discovery:
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
        disc = DataReader(dp, Topic(dp, "ros_discovery_info", ParticipantEntitiesInfo24),
                          qos=Qos(Policy.Reliability.Reliable(max_blocking_time=100_000_000),
                                  Policy.Durability.TransientLocal, Policy.History.KeepLast(100), XCDR1))
        pubs = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)

    def publish_status(code):
        if a.generation == "jazzy":
            status_w.write(ServoStatus(code=code, message=JAZZY_NAMES.get(code, "")))
        else:
            status_w.write(Int8(data=code))
        event("status", code=code)

    twist_command = False  # switched to TWIST / started
    accepted, ignored, halted_twists = [], 0, 0
    halt_until, halt_done, last_status = None, False, None
    graph, publications = [], {}
    end = time.monotonic() + a.seconds
    next_status = 0.0
    while time.monotonic() < end:
        if a.generation == "jazzy":
            for r in switch.requests():
                ok = r.command_type in (0, 1, 2)
                if ok:
                    twist_command = r.command_type == 1
                switch.writer.write(ServoCommandTypeResponse(guid=r.guid, seq=r.seq, success=ok))
                event("switch_command_type", command_type=r.command_type, success=ok)
            for r in pause.requests():
                pause.writer.write(SetBoolResponse(guid=r.guid, seq=r.seq, success=True,
                                                   message="Servo paused" if r.data else "Servo unpaused"))
                event("pause_servo", data=r.data)
        else:
            for r in start.requests():
                twist_command = True
                start.writer.write(TriggerResponse(guid=r.guid, seq=r.seq, success=True, message="started"))
                event("start_servo")
            for svc, what in ((pause, "pause_servo"), (unpause, "unpause_servo")):
                for r in svc.requests():
                    svc.writer.write(TriggerResponse(guid=r.guid, seq=r.seq, success=True, message=what))
                    event(what)
        for s in twists.take(N=100):
            if not isinstance(s, TwistStamped):
                continue
            if not twist_command:
                ignored += 1
                continue
            if halt_until is not None and not halt_done:
                halted_twists += 1
            accepted.append({"received": time.time(), "v": [s.twist.linear.x, s.twist.linear.y, s.twist.linear.z]})
            k = len(accepted)
            if k == a.disable_at:
                event("set_enabled false", **set_enabled.call(data=False))
            if k == a.enable_at:
                event("set_enabled true", **set_enabled.call(data=True))
            if a.halt is not None and not halt_done and halt_until is None and k >= a.halt_from:
                halt_until = k + a.halt_for
                publish_status(a.halt)
                last_status = a.halt
            if halt_until is not None and not halt_done and k >= halt_until:
                halt_done = True
                publish_status(0)
                last_status = 0
        if time.monotonic() >= next_status and last_status is None:
            # Servo publishes its status as it runs; NO_WARNING until something happens.
            publish_status(0)
            next_status = time.monotonic() + 0.5
        if a.discovery:
            while True:
                try:
                    got = disc.take(N=1)
                except Exception as e:  # a sample not in Humble's layout (the 16-byte one)
                    graph.append({"undecodable": str(e)[:80]})
                    continue
                if not got:
                    break
                for p in got:
                    if isinstance(p, ParticipantEntitiesInfo24):
                        graph.append({"gid": bytes(p.gid.data).hex(), "nodes": [
                            {"namespace": x.node_namespace, "name": x.node_name,
                             "writers": [bytes(g.data).hex() for g in x.writer_gid_seq],
                             "readers": [bytes(g.data).hex() for g in x.reader_gid_seq]}
                            for x in p.node_entities_info_seq]})
            for p in pubs.take(N=100):
                key = getattr(getattr(p, "key", None), "bytes", None)
                if key is not None:
                    name = getattr(p, "topic_name", None)
                    if name or key.hex() not in publications:
                        publications[key.hex()] = name
        time.sleep(0.005)
    with open(a.out, "w") as f:
        json.dump({"events": events, "accepted": accepted, "ignored": ignored, "accepted_while_halted": halted_twists,
                   "graph": graph, "publications": publications}, f)


if __name__ == "__main__":
    main()
