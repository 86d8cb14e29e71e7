"""ballrig's ROS 2 messages on DDS for Cyclone DDS's Python binding (PyPI
`cyclonedds`), with ROS 2's names (rmw's `rt/` topics and
`pkg::msg::dds_::Type_` types): a ROS 2 node that is not rclpy, written
from session-format.md and docs/protocol.md alone."""

from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import float32, float64, int32, sequence, uint8, uint32


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class BallDetection(IdlStruct, typename="ballrig_msgs::msg::dds_::BallDetection_"):
    header: Header
    frame: uint32
    u: float64
    v: float64
    radius: float32
    confidence: float32


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class LandingAnswer(IdlStruct, typename="ballrig_msgs::msg::dds_::LandingAnswer_"):
    header: Header
    flags: uint8
    bounces_seen: uint8
    estimate_stamp: Time
    position: Point
    velocity: Vector3
    spin: Vector3
    first_landing: Point
    first_landing_stamp: Time
    second_landing: Point
    second_landing_stamp: Time


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


FIRST_KNOWN, FIRST_OBSERVED, SECOND_KNOWN, SECOND_OBSERVED, NO_TRACK = 1, 2, 4, 8, 16


def time_of(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def ns_of(t: Time) -> int:
    return t.sec * 1_000_000_000 + t.nanosec


def dds_topic(ros: str) -> str:
    return "rt/" + ros.lstrip("/")
