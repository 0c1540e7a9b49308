"""Tactile sensor configs: one draccus choice per backend, selected with ``--<...>.type=<name>``.

Lerobot-free (draccus only), so the robot config can nest them and the driver can be used without
LeRobot. One config describes one fingertip pad; the robot holds one per pad (``left``, ``right``).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from pathlib import Path

import draccus

from lerobot_torl.config_errors import ConfigError

# A sensor whose newest sample is older than this is stale; the issue requires detection within 100 ms.
MAX_STALE_AFTER_S = 0.1


@dataclass(kw_only=True)
class TactileSensorConfig(draccus.ChoiceRegistry, abc.ABC):
    """What every fingertip pad backend shares."""

    rows: int = 8  # taxel rows of the pad
    cols: int = 6  # taxel columns of the pad
    fps: int = 100  # rate of the background reader [Hz]
    # The newest sample must be younger than this for the robot to act on the wrench [s], <= 0.1.
    stale_after_s: float = 0.08
    # How long connect() waits for the first sample before failing [s].
    connect_timeout_s: float = 2.0
    # Frame the wrench is expressed in; sign convention: force applied BY the object ON the pad.
    wrench_frame: str = "sensor"

    def __post_init__(self) -> None:
        if self.rows <= 0 or self.cols <= 0:
            raise ConfigError(f"tactile rows/cols must be positive, got rows={self.rows} cols={self.cols}")
        if self.fps <= 0:
            raise ConfigError(f"tactile fps must be positive, got {self.fps}")
        if not 0.0 < self.stale_after_s <= MAX_STALE_AFTER_S:
            raise ConfigError(
                f"tactile stale_after_s must be in (0, {MAX_STALE_AFTER_S}] s so a dead sensor is caught "
                f"within 100 ms, got {self.stale_after_s}"
            )
        if self.stale_after_s < 1.0 / self.fps:
            raise ConfigError(
                f"tactile stale_after_s={self.stale_after_s} s is shorter than one sample period at "
                f"fps={self.fps} ({1.0 / self.fps:.3f} s): every sample would read as stale"
            )

    @property
    def type(self) -> str:
        return self.get_choice_name(self.__class__)


@TactileSensorConfig.register_subclass("tacta")
@dataclass(kw_only=True)
class TactaSensorConfig(TactileSensorConfig):
    """EnsuringTech Tacta pad through the vendor SDK (not public): see ``tactile/tacta.py``.

    ``sdk_module`` names the importable vendor module (or an adapter you wrote) exposing the
    interface documented in ``tacta.py``; ``device`` is passed to it untouched.
    """

    sdk_module: str = "tacta_sdk"
    device: str = ""  # e.g. /dev/tacta_left (udev name) or a serial number; required
    baud_rate: int = 921600
    # Multiplies taxels and wrench so they follow the project sign (force BY the object ON the pad):
    # set -1 if the vendor reports the reaction force.
    force_sign: float = 1.0


@TactileSensorConfig.register_subclass("replay")
@dataclass(kw_only=True)
class ReplayTactileConfig(TactileSensorConfig):
    """Plays ``observation.wrench`` (and ``observation.tactile.<pad>`` when present) of a recorded
    LeRobot dataset in real time, indexed by wall-clock time since connect."""

    root: Path | None = None  # dataset root (the folder holding meta/ and data/); required
    episode: int | None = None  # play one episode; None plays all frames in index order
    loop: bool = True  # start over at the end; False makes the sensor go silent (stale) at the end


@TactileSensorConfig.register_subclass("sim")
@dataclass(kw_only=True)
class SimTactileConfig(TactileSensorConfig):
    """Reads a pad from a simulation object implementing the ``SimPadSource`` protocol (``tactile/sim.py``).

    The object is passed to the sensor in code (``make_tactile_sensor(cfg, pad, source=env)``) or named
    here as ``"package.module:attribute"`` (a callable is called with no arguments to get the object).
    """

    source: str | None = None


@TactileSensorConfig.register_subclass("fake")
@dataclass(kw_only=True)
class FakeTactileConfig(TactileSensorConfig):
    """Test backend: a constant wrench (``fz`` on the normal axis) spread evenly over the taxels;
    tests change it, freeze it (stop producing samples) or make it fail at run time."""

    fz: float = 0.0  # normal force on the pad [N]
    fail_on_connect: bool = False
