"""LeRobot glue: ``--robot.type=piper_pika`` (imports lerobot; the driver itself does not)."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.cameras.opencv import OpenCVCameraConfig  # noqa: F401 - registers type "opencv"
from lerobot.cameras.realsense import RealSenseCameraConfig  # noqa: F401 - registers type "intelrealsense"
from lerobot.robots import RobotConfig

from lerobot_torl.robots.piper_pika.driver import PiperPikaSettings


@RobotConfig.register_subclass("piper_pika")
@dataclass(kw_only=True)
class PiperPikaConfig(RobotConfig, PiperPikaSettings):
    """Piper arm over CAN, Pika gripper over serial, two fingertip pads, LeRobot cameras.

    Cameras of the paper's rig (names match the dataset schema: global, fisheye, wrist), e.g.
    ``--robot.cameras='{global: {type: intelrealsense, serial_number_or_name: "<D435i sn>", width: 640,
    height: 480, fps: 30}, wrist: {type: intelrealsense, serial_number_or_name: "<D405 sn>", width: 640,
    height: 480, fps: 30}, fisheye: {type: opencv, index_or_path: /dev/video81, fourcc: MJPG, width: 1280,
    height: 720, fps: 30}}'``. Every other field is documented on ``PiperPikaSettings``.
    """

    cameras: dict[str, CameraConfig] = field(default_factory=dict)

    def __post_init__(self) -> None:
        RobotConfig.__post_init__(self)
        PiperPikaSettings.__post_init__(self)
