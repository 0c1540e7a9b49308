"""LeRobot glue: the ``Teleoperator`` subclass with LeRobot's HIL events."""

from __future__ import annotations

from functools import cached_property
from typing import Any

from lerobot.teleoperators import Teleoperator
from lerobot.teleoperators.utils import TeleopEvents

from lerobot_torl.data.schema import STATE_NAMES
from lerobot_torl.robots.teleop.config_piper_pika_teleop import PiperPikaTeleopConfig
from lerobot_torl.robots.teleop.intervention import InterventionTeleopCore

_EVENTS = {
    "is_intervention": TeleopEvents.IS_INTERVENTION,
    "success": TeleopEvents.SUCCESS,
    "failure": TeleopEvents.FAILURE,
    "terminate_episode": TeleopEvents.TERMINATE_EPISODE,
    "rerecord_episode": TeleopEvents.RERECORD_EPISODE,
}


class PiperPikaTeleop(Teleoperator):
    """Action: ``joint_1.pos..joint_6.pos`` [rad] + ``gripper.pos`` [m] from the leader, every step;
    ``get_teleop_events()`` says whether the human is in control (``is_intervention``)."""

    config_class = PiperPikaTeleopConfig
    name = "piper_pika_teleop"

    def __init__(self, config: PiperPikaTeleopConfig, **devices: Any):
        super().__init__(config)
        self.config = config
        self.core = InterventionTeleopCore(config, **devices)

    @cached_property
    def action_features(self) -> dict:
        return dict.fromkeys(STATE_NAMES, float)

    @cached_property
    def feedback_features(self) -> dict:
        return {}

    @property
    def is_connected(self) -> bool:
        return self.core.is_connected

    def connect(self, calibrate: bool = True) -> None:
        self.core.connect()

    @property
    def is_calibrated(self) -> bool:
        return True

    def calibrate(self) -> None:
        pass

    def configure(self) -> None:
        pass

    def get_action(self) -> dict[str, float]:
        return self.core.get_action()

    def get_teleop_events(self) -> dict[TeleopEvents, bool]:
        return {_EVENTS[name]: value for name, value in self.core.get_events().items()}

    def send_feedback(self, feedback: dict[str, Any]) -> None:
        pass  # the Piper leader is back-drivable only by hand

    def disconnect(self) -> None:
        self.core.disconnect()
