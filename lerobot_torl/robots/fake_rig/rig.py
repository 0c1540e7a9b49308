"""The fake rig's devices (one set per process) and the LeRobot robot / teleoperator classes that start them."""

from __future__ import annotations

import atexit
import math
import threading
import time

from lerobot_torl.robots.fake_rig.config_fake_rig import PiperPikaFakeRigConfig, PiperPikaTeleopFakeRigConfig
from lerobot_torl.robots.piper_pika.piper_pika import PiperPika
from lerobot_torl.robots.teleop.piper_pika_teleop import PiperPikaTeleop

FOLLOWER_START_RAD = (0.1, 0.5, -0.5, 0.0, 0.2, 0.0)
LEADER_START_RAD = (0.11, 0.51, -0.49, 0.0, 0.21, 0.0)
SWAY_RAD = (0.15, 0.08, 0.08, 0.0, 0.1, 0.2)  # the leader's slow sway per joint (a 6 s period)
SWAY_PERIOD_S = 6.0


class FakeRig:
    """A follower and a leader Piper on virtual CAN channels and a Pika gripper on a pty, for this process.

    python-can's virtual bus exists only inside one process, so the robot and the teleoperator of one
    ``lerobot-record`` / ``torl-record`` run share one rig: the first of them starts it, ``atexit`` stops it.
    """

    _instance: "FakeRig | None" = None
    _lock = threading.Lock()

    def __init__(self, follower_channel: str, leader_channel: str):
        from lerobot_torl.robots.fake_rig.devices import FakePikaDevice, FakePiper

        self.follower_channel, self.leader_channel = follower_channel, leader_channel
        self.follower = FakePiper(follower_channel, initial_rad=FOLLOWER_START_RAD)
        self.leader = FakePiper(leader_channel, initial_rad=LEADER_START_RAD, leader=True)
        self.gripper = FakePikaDevice("gripper", motor_angle=0.3)
        self._stop = threading.Event()
        self._sway = threading.Thread(target=self._sway_leader, daemon=True)
        self._sway.start()

    @classmethod
    def get(cls, follower_channel: str | None = None, leader_channel: str | None = None) -> "FakeRig":
        """The process's rig, started on first use; a channel given later must be the one it runs on."""
        from lerobot_torl.robots.fake_rig.config_fake_rig import FOLLOWER_CHANNEL, LEADER_CHANNEL

        with cls._lock:
            if cls._instance is None:
                cls._instance = cls(follower_channel or FOLLOWER_CHANNEL, leader_channel or LEADER_CHANNEL)
                atexit.register(cls._instance.close)
            rig = cls._instance
        for flag, asked, running in (
            ("--robot.can_name", follower_channel, rig.follower_channel),
            ("--teleop.leader_can_name", leader_channel, rig.leader_channel),
        ):
            if asked is not None and asked != running:
                raise ValueError(
                    f"{flag}={asked}: the fake rig of this process runs on {running}; leave the flag out"
                )
        return rig

    def _sway_leader(self) -> None:
        # Someone moving the leader: a recording of a motionless arm would rehearse nothing.
        start = time.monotonic()
        while not self._stop.wait(0.02):
            phase = 2 * math.pi * (time.monotonic() - start) / SWAY_PERIOD_S
            self.leader.set_joints_rad(
                [q + a * math.sin(phase) for q, a in zip(LEADER_START_RAD, SWAY_RAD, strict=True)]
            )

    def close(self) -> None:
        self._stop.set()
        self._sway.join(timeout=1.0)
        for device in (self.gripper, self.leader, self.follower):
            device.close()


class PiperPikaFakeRig(PiperPika):
    """``piper_pika`` on the fake rig: the same driver, on a virtual CAN bus and a pty."""

    config_class = PiperPikaFakeRigConfig
    name = "piper_pika_fake_rig"

    def __init__(self, config: PiperPikaFakeRigConfig, **kwargs):
        rig = FakeRig.get(follower_channel=config.can_name)
        if not config.gripper_port:
            config.gripper_port = rig.gripper.port
        super().__init__(config, **kwargs)


class PiperPikaTeleopFakeRig(PiperPikaTeleop):
    """``piper_pika_teleop`` reading the fake rig's leader Piper."""

    config_class = PiperPikaTeleopFakeRigConfig
    name = "piper_pika_teleop_fake_rig"

    def __init__(self, config: PiperPikaTeleopFakeRigConfig, **devices):
        FakeRig.get(leader_channel=config.leader_can_name)
        super().__init__(config, **devices)
