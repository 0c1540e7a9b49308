"""A fake LeRobot camera (``type: fake_camera``) that produces a moving gradient: the cameras of the
``piper_pika_fake_rig`` robot type and of the tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from lerobot.cameras import Camera, CameraConfig


@CameraConfig.register_subclass("fake_camera")
@dataclass(kw_only=True)
class FakeCameraConfig(CameraConfig):
    fail_on_connect: bool = False


class FakeCamera(Camera):
    def __init__(self, config: FakeCameraConfig):
        super().__init__(config)
        self.config = config
        self._connected = False
        self.frames_read = 0

    @property
    def is_connected(self) -> bool:
        return self._connected

    @staticmethod
    def find_cameras():
        return []

    def connect(self, warmup: bool = True) -> None:
        if self.config.fail_on_connect:
            raise ConnectionError("fake camera unplugged")
        self._connected = True

    def read(self) -> np.ndarray:
        self.frames_read += 1
        row = (np.arange(self.config.width, dtype=np.int64) + self.frames_read) % 256
        return np.broadcast_to(row[None, :, None], (self.config.height, self.config.width, 3)).astype(
            np.uint8
        )

    def async_read(self, timeout_ms: float = 200) -> np.ndarray:
        return self.read()

    def read_latest(self, max_age_ms: int = 500) -> np.ndarray:
        return self.read()

    def disconnect(self) -> None:
        self._connected = False
