"""Helpers shared by the robot tests (a uniquely named module: several test folders have a conftest)."""

from __future__ import annotations

import itertools
from contextlib import contextmanager

_channels = itertools.count()

# Staleness limits for tests that stream from the fakes' threads: generous, because a loaded 2-core CI box
# can stall a thread for hundreds of ms (stop 34 failed on a 425 ms stall of the fake leader); the
# staleness logic itself is tested with short limits and explicit silences.
LOADED_BOX_TIMEOUT_S = 2.0


def new_channel(tag: str = "arm") -> str:
    # piper_sdk keeps one interface object per CAN name for the life of the process: never reuse one.
    return f"torl_test_{tag}_{next(_channels)}"


@contextmanager
def fake_rig():
    """(follower, leader, gripper): a fake Piper follower and a leader (slightly off its pose) on their own
    virtual CAN channels and a fake Pika gripper on a pty, closed on exit."""
    from tests.robots.fake_pika import FakePikaDevice
    from tests.robots.fake_piper import FakePiper

    devices = [FakePiper(new_channel(), initial_rad=(0.1, 0.5, -0.5, 0.0, 0.2, 0.0))]
    try:
        devices.append(
            FakePiper(new_channel("leader"), initial_rad=(0.11, 0.51, -0.49, 0.0, 0.21, 0.0), leader=True)
        )
        devices.append(FakePikaDevice("gripper", motor_angle=0.3))
        yield tuple(devices)
    finally:
        for device in devices:
            device.close()


def fake_pads(**kwargs):
    from lerobot_torl.robots.tactile import FakeTactileConfig

    kwargs.setdefault("stale_after_s", 0.1)
    return {"left": FakeTactileConfig(**kwargs), "right": FakeTactileConfig(**kwargs)}


def driver_settings(fake_piper, fake_pika, **overrides):
    from lerobot_torl.robots.piper_pika.driver import PiperPikaSettings

    kwargs = {
        "can_name": fake_piper.channel,
        "can_interface": "virtual",
        "gripper_port": fake_pika.port,
        "tactile": fake_pads(),
        "rest_timeout_s": 3.0,
        "feedback_timeout_s": LOADED_BOX_TIMEOUT_S,
    }
    kwargs.update(overrides)
    return PiperPikaSettings(**kwargs)
