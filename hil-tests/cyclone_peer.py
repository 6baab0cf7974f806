#!/usr/bin/env python3
"""A ROS 2 peer on Eclipse Cyclone DDS (PyPI `cyclonedds`), another vendor than our RustDDS node.

It speaks ROS 2's DDS conventions itself (topics `rt/<name>`, types `pkg::msg::dds_::Type_`, CDR):
streams a TurtleBot 4's sensor topics at their rates (camera info and a 16UC1 depth image of a
floor in front of the camera at 10 Hz, odometry at 20 Hz, the instruction latched) and reads the
`cmd_vel` our node publishes. Prints one JSON line: how many commands it read, their largest
speeds, how many of its messages it wrote.

    cyclone_peer.py --domain 39 --seconds 8
"""
import argparse
import json
import math
import time
from dataclasses import dataclass, field

from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str = ""


@dataclass
class Image(IdlStruct, typename="sensor_msgs::msg::dds_::Image_"):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    encoding: str = ""
    is_bigendian: uint8 = 0
    step: uint32 = 0
    data: sequence[uint8] = field(default_factory=list)


@dataclass
class RegionOfInterest(IdlStruct, typename="sensor_msgs::msg::dds_::RegionOfInterest_"):
    x_offset: uint32 = 0
    y_offset: uint32 = 0
    height: uint32 = 0
    width: uint32 = 0
    do_rectify: bool = False


@dataclass
class CameraInfo(IdlStruct, typename="sensor_msgs::msg::dds_::CameraInfo_"):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    distortion_model: str = ""
    d: sequence[float64] = field(default_factory=list)
    k: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)
    r: array[float64, 9] = field(default_factory=lambda: [0.0] * 9)
    p: array[float64, 12] = field(default_factory=lambda: [0.0] * 12)
    binning_x: uint32 = 0
    binning_y: uint32 = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = field(default_factory=lambda: [0.0] * 36)


@dataclass
class Odometry(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


def stamp(t):
    sec = math.floor(t)
    return Time(sec=sec, nanosec=int((t - sec) * 1e9))


def floor_depth(w, h, fy, cy, height_m):
    """16UC1 depth (mm, little endian) of a flat floor `height_m` below a level camera, 4 m far at
    most above the horizon (a wall)."""
    data = bytearray()
    for v in range(h):
        dv = (v + 0.5) - cy
        z = height_m * fy / dv if dv > 0 else 4.0
        mm = int(min(max(z, 0.0), 4.0) * 1000)
        data += mm.to_bytes(2, "little") * w
    return list(data)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--instruction", default="find the sofa")
    ap.add_argument("--camera-height", type=float, default=0.25)
    a = ap.parse_args()

    dp = DomainParticipant(a.domain)
    sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5))
    latched = Qos(
        Policy.Reliability.Reliable(0),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )
    command = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(10))

    def writer(name, typ, qos):
        return DataWriter(dp, Topic(dp, "rt/" + name, typ), qos=qos)

    w_info = writer("oakd/rgb/preview/camera_info", CameraInfo, sensor)
    w_depth = writer("oakd/stereo/image_raw", Image, sensor)
    w_odom = writer("odom", Odometry, sensor)
    w_instr = writer("instructnav/instruction", String, latched)
    cmd = DataReader(dp, Topic(dp, "rt/cmd_vel", Twist), qos=command)

    w, h = 160, 120
    f = w / 2 / math.tan(math.radians(79) / 2)
    cx, cy = w / 2, h / 2
    depth = floor_depth(w, h, f, cy, a.camera_height)
    w_instr.write(String(data=a.instruction))
    written = {"camera_info": 0, "depth": 0, "odom": 0}
    got, vmax, wmax = 0, 0.0, 0.0
    t0 = time.time()
    k = 0
    while time.time() - t0 < a.seconds:
        now = time.time()
        hdr = Header(stamp=stamp(now), frame_id="odom")
        w_odom.write(Odometry(header=hdr, child_frame_id="base_link"))
        written["odom"] += 1
        if k % 2 == 0:
            cam = Header(stamp=stamp(now), frame_id="oakd_rgb_camera_optical_frame")
            info = CameraInfo(
                header=cam, height=h, width=w, distortion_model="plumb_bob", d=[0.0] * 5,
                k=[f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
                r=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p=[f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            )
            w_info.write(info)
            w_depth.write(Image(header=cam, height=h, width=w, encoding="16UC1", step=2 * w, data=depth))
            written["camera_info"] += 1
            written["depth"] += 1
        for s in cmd.take(N=100):
            got += 1
            vmax = max(vmax, abs(s.linear.x))
            wmax = max(wmax, abs(s.angular.z))
        k += 1
        time.sleep(max(0.0, t0 + k * 0.05 - time.time()))
    print(json.dumps({"cmd_vel": got, "max_v": vmax, "max_w": wmax, "written": written}))


if __name__ == "__main__":
    main()
