"""Test backend: produces samples in software so tests can load, freeze or break a pad at will."""

from __future__ import annotations

import threading
import time

import numpy as np

from lerobot_torl.robots.tactile.base import TactileError, TactileFrame, TactileSensor, wrench_from_taxels
from lerobot_torl.robots.tactile.configs import FakeTactileConfig


class FakeTactileSensor(TactileSensor):
    """A pad pressed with a uniform normal force ``fz``; ``set_force``, ``freeze`` and ``fail`` change it live."""

    def __init__(self, config: FakeTactileConfig, pad: str):
        super().__init__(config, pad)
        self._force = np.array([0.0, 0.0, config.fz], dtype=np.float32)
        self._frozen = threading.Event()
        self._failure: str | None = None
        self.samples_produced = 0

    def _open(self) -> None:
        if self.config.fail_on_connect:
            raise TactileError(f"fake tactile pad '{self.pad}' configured to fail on connect")

    def _read_sample(self) -> TactileFrame | None:
        if self._failure is not None:
            raise TactileError(self._failure)
        if self._frozen.is_set():
            return None
        n = self.config.rows * self.config.cols
        taxels = np.broadcast_to(self._force / n, (self.config.rows, self.config.cols, 3)).copy()
        self.samples_produced += 1
        return TactileFrame(t=time.monotonic(), taxels=taxels, wrench=wrench_from_taxels(taxels))

    def set_force(self, fx: float = 0.0, fy: float = 0.0, fz: float = 0.0) -> None:
        self._force = np.array([fx, fy, fz], dtype=np.float32)

    def freeze(self, frozen: bool = True) -> None:
        """Stop (or resume) producing samples while staying "connected", like a hung device."""
        if frozen:
            self._frozen.set()
        else:
            self._frozen.clear()

    def fail(self, message: str = "fake tactile pad unplugged") -> None:
        self._failure = message
