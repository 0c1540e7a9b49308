"""``--robot.type=piper_pika_fake_rig`` and ``--teleop.type=piper_pika_teleop_fake_rig``: the real rig's configs
with defaults that point at the in-process fakes (lerobot_torl.robots.fake_rig); every other flag is the real
one's, so a dry-run command differs from the rig's only in the two types."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.cameras import CameraConfig
from lerobot.robots import RobotConfig
from lerobot.teleoperators import TeleoperatorConfig

from lerobot_torl.robots.fake_rig.camera import FakeCameraConfig
from lerobot_torl.robots.piper_pika.config_piper_pika import PiperPikaConfig
from lerobot_torl.robots.tactile import FakeTactileConfig, TactileSensorConfig
from lerobot_torl.robots.teleop.config_piper_pika_teleop import PiperPikaTeleopConfig

FOLLOWER_CHANNEL = "torl_fake_rig_follower"
LEADER_CHANNEL = "torl_fake_rig_leader"


def _fake_cameras() -> dict[str, CameraConfig]:
    return {name: FakeCameraConfig(width=64, height=48, fps=30) for name in ("global", "wrist", "fisheye")}


def _fake_pads() -> dict[str, TactileSensorConfig]:
    # A light constant squeeze, so the wrench columns are not all zero; 0.1 s: the real pads' staleness limit.
    return {
        "left": FakeTactileConfig(fz=1.0, stale_after_s=0.1),
        "right": FakeTactileConfig(fz=0.8, stale_after_s=0.1),
    }


@RobotConfig.register_subclass("piper_pika_fake_rig")
@dataclass(kw_only=True)
class PiperPikaFakeRigConfig(PiperPikaConfig):
    """The Piper + Pika robot on fake devices started in this process (no hardware; not for real data)."""

    can_name: str = FOLLOWER_CHANNEL
    can_interface: str = "virtual"
    gripper_port: str = ""  # the fake Pika's pseudo-terminal, filled in when the robot is made
    cameras: dict[str, CameraConfig] = field(default_factory=_fake_cameras)
    tactile: dict[str, TactileSensorConfig] = field(default_factory=_fake_pads)
    # The fakes share this process (and its GIL) with the recorder: leave room for a loaded machine.
    feedback_timeout_s: float = 1.0
    connect_timeout_s: float = 10.0
    rest_timeout_s: float = 3.0


@TeleoperatorConfig.register_subclass("piper_pika_teleop_fake_rig")
@dataclass(kw_only=True)
class PiperPikaTeleopFakeRigConfig(PiperPikaTeleopConfig):
    """The leader + takeover toggle on the fake rig's leader Piper; the toggle keys are typed in the terminal."""

    leader_can_name: str = LEADER_CHANNEL
    leader_can_interface: str = "virtual"
    takeover_input: str = "terminal"
