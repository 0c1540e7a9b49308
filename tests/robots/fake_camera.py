"""The fake camera ships with the package (``type: fake_camera``); importing this registers it for the tests."""

from lerobot_torl.robots.fake_rig.camera import FakeCamera, FakeCameraConfig  # noqa: F401
