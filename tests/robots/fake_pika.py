"""The fake Pika ships with the package (the ``piper_pika_fake_rig`` robot type uses it too)."""

from lerobot_torl.robots.fake_rig.devices import FakePikaDevice  # noqa: F401
