"""LeRobot glue: ``--teleop.type=piper_pika_teleop`` (imports lerobot)."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.teleoperators import TeleoperatorConfig

from lerobot_torl.robots.teleop.intervention import InterventionSettings


@TeleoperatorConfig.register_subclass("piper_pika_teleop")
@dataclass(kw_only=True)
class PiperPikaTeleopConfig(TeleoperatorConfig, InterventionSettings):
    """Piper leader arm (+ optional Pika Sense) with a takeover toggle; fields on ``InterventionSettings``."""

    def __post_init__(self) -> None:
        InterventionSettings.__post_init__(self)
