"""Build a pad sensor from its config (backends are imported only when chosen)."""

from __future__ import annotations

from typing import Any

from lerobot_torl.robots.tactile.base import TactileSensor
from lerobot_torl.robots.tactile.configs import TactileSensorConfig


def make_tactile_sensor(config: TactileSensorConfig, pad: str, source: Any | None = None) -> TactileSensor:
    """``source`` is the simulation object for the ``sim`` backend (ignored by the others)."""
    kind = config.type
    if kind == "tacta":
        from lerobot_torl.robots.tactile.tacta import TactaSensor

        return TactaSensor(config, pad)
    if kind == "replay":
        from lerobot_torl.robots.tactile.replay import ReplayTactileSensor

        return ReplayTactileSensor(config, pad)
    if kind == "sim":
        from lerobot_torl.robots.tactile.sim import SimTactileSensor

        return SimTactileSensor(config, pad, source=source)
    if kind == "fake":
        from lerobot_torl.robots.tactile.fake import FakeTactileSensor

        return FakeTactileSensor(config, pad)
    raise ValueError(
        f"unknown tactile backend '{kind}'; expected one of {sorted(TactileSensorConfig.get_known_choices())}"
    )
