"""Helpers shared by the robot tests (a uniquely named module: several test folders have a conftest)."""

from __future__ import annotations

import itertools

_channels = itertools.count()


def new_channel(tag: str = "arm") -> str:
    # piper_sdk keeps one interface object per CAN name for the life of the process: never reuse one.
    return f"torl_test_{tag}_{next(_channels)}"


def fake_pads(**kwargs):
    from lerobot_torl.robots.tactile import FakeTactileConfig

    kwargs.setdefault("stale_after_s", 0.1)
    return {"left": FakeTactileConfig(**kwargs), "right": FakeTactileConfig(**kwargs)}


def driver_settings(fake_piper, fake_pika, **overrides):
    from lerobot_torl.robots.piper_pika.driver import PiperPikaSettings

    kwargs = dict(
        can_name=fake_piper.channel,
        can_interface="virtual",
        gripper_port=fake_pika.port,
        tactile=fake_pads(),
        rest_timeout_s=3.0,
        # generous for a loaded CI box; the staleness logic itself is tested with explicit clocks
        feedback_timeout_s=0.5,
    )
    kwargs.update(overrides)
    return PiperPikaSettings(**kwargs)
