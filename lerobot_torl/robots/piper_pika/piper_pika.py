"""LeRobot glue: the ``Robot`` subclass; everything real happens in ``driver.PiperPikaDriver``."""

from __future__ import annotations

from functools import cached_property
from typing import Any

from lerobot.cameras.utils import make_cameras_from_configs
from lerobot.robots import Robot

from lerobot_torl.data.schema import STATE_NAMES, WRENCH_NAMES
from lerobot_torl.robots.piper_pika.config_piper_pika import PiperPikaConfig
from lerobot_torl.robots.piper_pika.driver import PiperPikaDriver, PiperPikaError


class PiperPika(Robot):
    """Observation: ``joint_1.pos..joint_6.pos`` [rad], ``gripper.pos`` [m], ``left.fx..right.tz`` [N, N*m]
    (all floats, so stock lerobot-record stacks them into ``observation.state`` by name) and one image
    per camera. Action: the 7 ``*.pos`` targets in the same units."""

    config_class = PiperPikaConfig
    name = "piper_pika"

    def __init__(self, config: PiperPikaConfig, tactile_source: Any | None = None):
        super().__init__(config)
        self.config = config
        self.cameras = make_cameras_from_configs(config.cameras)
        self.driver = PiperPikaDriver(config, cameras=self.cameras, tactile_source=tactile_source)

    @cached_property
    def observation_features(self) -> dict:
        features: dict = dict.fromkeys(STATE_NAMES, float)
        features.update(dict.fromkeys(WRENCH_NAMES, float))
        for name, cam in self.config.cameras.items():
            features[name] = (cam.height, cam.width, 3)
        return features

    @cached_property
    def action_features(self) -> dict:
        return dict.fromkeys(STATE_NAMES, float)

    @property
    def is_connected(self) -> bool:
        return self.driver.is_connected

    def connect(self, calibrate: bool = True) -> None:
        if self.driver.is_connected:
            raise PiperPikaError(f"{self} is already connected")
        self.driver.connect()

    @property
    def is_calibrated(self) -> bool:
        return True  # joint zeros live in the Piper firmware; pads are tared with driver.tare()

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def get_observation(self) -> dict[str, Any]:
        return self.driver.get_observation()

    def send_action(self, action: dict[str, Any]) -> dict[str, Any]:
        return self.driver.send_action(action)

    def disconnect(self) -> None:
        self.driver.disconnect()
