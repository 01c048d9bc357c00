"""A foreign ROS 2 participant: Cyclone DDS (the `cyclonedds` package from PyPI) with the ROS 2
message types declared here as IDL structs under their ROS type names. It reads
/<name>/battery and /<name>/pose, then publishes /<name>/cmd_vel, and prints what it saw as one
JSON line. Usage: ros2_peer.py NAME SECONDS_TO_LISTEN VX SECONDS_TO_DRIVE"""
import json, sys, time
from dataclasses import dataclass
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
import cyclonedds.idl.annotations as annotate
from cyclonedds.idl.types import float32, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration


@dataclass
@annotate.final
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
@annotate.final
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
@annotate.final
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
@annotate.final
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
@annotate.final
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
@annotate.final
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
@annotate.final
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
@annotate.final
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3
    angular: Vector3


@dataclass
@annotate.final
class BatteryState(IdlStruct, typename="sensor_msgs::msg::dds_::BatteryState_"):
    header: Header
    voltage: float32
    temperature: float32
    current: float32
    charge: float32
    capacity: float32
    design_capacity: float32
    percentage: float32
    power_supply_status: uint8
    power_supply_health: uint8
    power_supply_technology: uint8
    present: bool
    cell_voltage: sequence[float32]
    cell_temperature: sequence[float32]
    location: str
    serial_number: str


name, listen_s, vx, drive_s = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
# ROS 2's default QoS (reliable, keep last 10, volatile) in plain CDR, as rmw implementations use.
qos = Qos(Policy.Reliability.Reliable(max_blocking_time=duration(milliseconds=100)), Policy.History.KeepLast(10),
          Policy.DataRepresentation(use_cdrv0_representation=True))
dp = DomainParticipant(0)
battery = DataReader(dp, Topic(dp, f"rt/{name}/battery", BatteryState, qos=qos), qos=qos)
pose = DataReader(dp, Topic(dp, f"rt/{name}/pose", PoseStamped, qos=qos), qos=qos)
cmd = DataWriter(dp, Topic(dp, f"rt/{name}/cmd_vel", Twist, qos=qos), qos=qos)

seen = {"battery": [], "pose": [], "pose_latency_ms": []}
end = time.time() + listen_s
while time.time() < end and (len(seen["battery"]) < 3 or len(seen["pose"]) < 20):
    for b in battery.take(10):
        seen["battery"].append({"percentage": b.percentage, "present": b.present, "technology": b.power_supply_technology,
                                "frame_id": b.header.frame_id})
    now = time.time()
    for p in pose.take(50):
        seen["pose"].append({"x": p.pose.position.x, "y": p.pose.position.y, "z": p.pose.position.z,
                             "qz": p.pose.orientation.z, "qw": p.pose.orientation.w, "frame_id": p.header.frame_id})
        seen["pose_latency_ms"].append((now - (p.header.stamp.sec + p.header.stamp.nanosec * 1e-9)) * 1e3)
    time.sleep(0.02)
# Drive forward, at 20 Hz as a teleop node would, then stop.
end = time.time() + drive_s
sent = 0
while time.time() < end:
    cmd.write(Twist(linear=Vector3(vx, 0.0, 0.0), angular=Vector3(0.0, 0.0, 0.0)))
    sent += 1
    time.sleep(0.05)
cmd.write(Twist(linear=Vector3(0.0, 0.0, 0.0), angular=Vector3(0.0, 0.0, 0.0)))
seen["cmd_vel_sent"] = sent + 1
print(json.dumps(seen))
