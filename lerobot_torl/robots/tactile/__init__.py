"""Vendor-neutral fingertip tactile sensing: ``TactileSensor`` + backends ``tacta``, ``replay``, ``sim``, ``fake``.

Lerobot- and torch-free. ``make_tactile_sensor(config, pad)`` builds one pad; configs are draccus
choices (``--robot.tactile='{left: {type: replay, root: ...}, right: {...}}'``).
"""

from lerobot_torl.robots.tactile.base import (
    StaleTactileError,
    TactileError,
    TactileFrame,
    TactileSensor,
    wrench_from_taxels,
)
from lerobot_torl.robots.tactile.configs import (
    FakeTactileConfig,
    ReplayTactileConfig,
    SimTactileConfig,
    TactaSensorConfig,
    TactileSensorConfig,
)
from lerobot_torl.robots.tactile.factory import make_tactile_sensor

__all__ = [
    "FakeTactileConfig",
    "ReplayTactileConfig",
    "SimTactileConfig",
    "StaleTactileError",
    "TactaSensorConfig",
    "TactileError",
    "TactileFrame",
    "TactileSensor",
    "TactileSensorConfig",
    "make_tactile_sensor",
    "wrench_from_taxels",
]
