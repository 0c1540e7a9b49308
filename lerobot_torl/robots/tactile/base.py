"""Vendor-neutral fingertip pad interface: taxels + 6-D wrench per sample, read in the background.

Every backend only implements how to open the device, fetch one sample and close it; this class runs
the reader thread at the sensor rate, keeps a short history for "latest sample before time t" lookups,
applies the tare offset and decides when the sensor is stale. Lerobot- and torch-free.
"""

from __future__ import annotations

import abc
import bisect
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from lerobot_torl.robots.tactile.configs import TactileSensorConfig

logger = logging.getLogger(__name__)

WRENCH_DIM = 6  # fx fy fz [N], tx ty tz [N*m]
HISTORY_S = 2.0  # how far back read_before() can look


class TactileError(RuntimeError):
    """The tactile sensor cannot deliver samples; the message says what to check."""


class StaleTactileError(TactileError):
    """The newest tactile sample is too old (or the sensor stopped) to act on."""


@dataclass
class TactileFrame:
    """One sample of one pad."""

    t: float  # host time.monotonic() at reception [s]
    taxels: np.ndarray  # (rows, cols, 3) float32 forces in the pad frame [N]
    wrench: np.ndarray  # (6,) float32: fx fy fz [N], tx ty tz [N*m] about the sensor origin
    device_t: float | None = None  # the device's own timestamp, when it sends one [s]


class TactileSensor(abc.ABC):
    """One fingertip pad. ``connect()`` starts a reader thread; reads never touch the device."""

    def __init__(self, config: TactileSensorConfig, pad: str):
        self.config = config
        self.pad = pad
        self._lock = threading.Condition()
        self._history: deque[TactileFrame] = deque(maxlen=max(2, int(HISTORY_S * config.fps)))
        self._consumed_t: float | None = None
        self._offset_taxels = np.zeros((config.rows, config.cols, 3), dtype=np.float32)
        self._offset_wrench = np.zeros(WRENCH_DIM, dtype=np.float32)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._connected = False

    # --- backend hooks -------------------------------------------------------------------------
    @abc.abstractmethod
    def _open(self) -> None:
        """Open the device; raise TactileError saying what to check when it is not there."""

    @abc.abstractmethod
    def _read_sample(self) -> TactileFrame | None:
        """Block for about one sample period and return the newest raw sample (None: nothing new)."""

    def _close(self) -> None:  # noqa: B027 - optional hook: a sensor with nothing to release keeps it
        """Release the device."""

    # --- lifecycle -----------------------------------------------------------------------------
    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self) -> None:
        if self._connected:
            raise TactileError(f"tactile pad '{self.pad}' ({self.config.type}) is already connected")
        self._open()
        self._stop.clear()
        self._error = None
        self._history.clear()
        self._consumed_t = None
        self._thread = threading.Thread(target=self._reader_loop, name=f"tactile-{self.pad}", daemon=True)
        self._connected = True
        self._thread.start()
        deadline = time.monotonic() + self.config.connect_timeout_s
        with self._lock:
            while not self._history and self._error is None and time.monotonic() < deadline:
                self._lock.wait(timeout=0.01)
        if not self._history:
            reason = f": {self._error}" if self._error else ""
            self.disconnect()
            raise TactileError(
                f"tactile pad '{self.pad}' ({self.config.type}) sent no sample within "
                f"{self.config.connect_timeout_s} s of connecting{reason}; check its cable/port and power"
            )

    def disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._connected:
            self._connected = False
            self._close()

    def _reader_loop(self) -> None:
        period = 1.0 / self.config.fps
        while not self._stop.is_set():
            started = time.monotonic()
            try:
                frame = self._read_sample()
            except BaseException as exc:  # noqa: BLE001 - a dead reader must be visible to is_stale()
                logger.error("tactile pad '%s' reader stopped: %s", self.pad, exc)
                with self._lock:
                    self._error = exc
                    self._lock.notify_all()
                return
            if frame is not None:
                self._push(frame)
            # Backends that block on the device pace themselves; polled ones are paced here.
            remaining = period - (time.monotonic() - started)
            if remaining > 0:
                self._stop.wait(remaining)

    def _push(self, frame: TactileFrame) -> None:
        taxels = np.asarray(frame.taxels, dtype=np.float32).reshape(self.config.rows, self.config.cols, 3)
        wrench = np.asarray(frame.wrench, dtype=np.float32).reshape(WRENCH_DIM)
        with self._lock:
            self._history.append(
                TactileFrame(
                    frame.t, taxels - self._offset_taxels, wrench - self._offset_wrench, frame.device_t
                )
            )
            self._lock.notify_all()

    # --- reads ---------------------------------------------------------------------------------
    def _require_connected(self) -> None:
        if not self._connected:
            raise TactileError(f"tactile pad '{self.pad}' is not connected; call connect() first")

    def latest(self) -> TactileFrame:
        """Newest sample, without waiting (raises when none has arrived yet)."""
        self._require_connected()
        with self._lock:
            if not self._history:
                raise StaleTactileError(f"tactile pad '{self.pad}' has produced no sample yet")
            return self._history[-1]

    def read(self, timeout_ms: float = 1000.0) -> TactileFrame:
        """Block until a sample newer than the last one returned by read()/async_read() arrives."""
        return self._wait_newer(timeout_ms)

    def async_read(self, timeout_ms: float = 200.0) -> TactileFrame:
        """Latest unconsumed sample; waits up to ``timeout_ms`` when the newest one was already returned."""
        return self._wait_newer(timeout_ms)

    def _wait_newer(self, timeout_ms: float) -> TactileFrame:
        self._require_connected()
        deadline = time.monotonic() + timeout_ms / 1000.0
        with self._lock:
            while True:
                if self._history and (self._consumed_t is None or self._history[-1].t > self._consumed_t):
                    frame = self._history[-1]
                    self._consumed_t = frame.t
                    return frame
                if self._error is not None:
                    raise StaleTactileError(f"tactile pad '{self.pad}' reader stopped: {self._error}")
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise StaleTactileError(
                        f"tactile pad '{self.pad}' sent no new sample within {timeout_ms:.0f} ms"
                    )
                self._lock.wait(timeout=remaining)

    def read_before(self, t: float) -> TactileFrame:
        """The latest sample received at or before host time ``t`` (time.monotonic())."""
        self._require_connected()
        with self._lock:
            times = [f.t for f in self._history]
            i = bisect.bisect_right(times, t)
            if i == 0:
                raise StaleTactileError(
                    f"tactile pad '{self.pad}' has no sample at or before t={t:.3f} "
                    f"(history starts at {times[0]:.3f})"
                    if times
                    else f"tactile pad '{self.pad}' has no sample"
                )
            return self._history[i - 1]

    def age(self, now: float | None = None) -> float:
        """Seconds since the newest sample (inf when none, or when the reader died)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            if self._error is not None or not self._history:
                return float("inf")
            return now - self._history[-1].t

    def is_stale(self, now: float | None = None) -> bool:
        return not self._connected or self.age(now) > self.config.stale_after_s

    def fresh(self, now: float | None = None) -> TactileFrame:
        """Newest sample, or StaleTactileError when it is older than ``stale_after_s``."""
        now = time.monotonic() if now is None else now
        age = self.age(now)
        if not self._connected or age > self.config.stale_after_s:
            why = (
                "is disconnected"
                if not self._connected
                else (
                    f"reader stopped ({self._error})"
                    if self._error is not None
                    else f"newest sample is {age * 1000:.0f} ms old"
                )
            )
            raise StaleTactileError(
                f"tactile pad '{self.pad}' {why} (limit {self.config.stale_after_s * 1000:.0f} ms); check the pad's cable/port"
            )
        return self.read_before(now)

    def wait_fresh(self, timeout_s: float | None = None) -> TactileFrame:
        """Like ``fresh()``, but a pad that is momentarily stale (a late sample, a starved reader thread) gets
        up to ``timeout_s`` (default ``stale_after_s``) to deliver a fresh sample before StaleTactileError."""
        timeout_s = self.config.stale_after_s if timeout_s is None else timeout_s
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self.age() > self.config.stale_after_s and self._error is None and self._connected:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._lock.wait(timeout=remaining)
        return self.fresh()

    # --- tare ----------------------------------------------------------------------------------
    def zero(self, duration_s: float = 0.2) -> None:
        """Tare: average the raw samples over ``duration_s`` (pad unloaded!) and subtract from now on."""
        self._require_connected()
        start = time.monotonic()
        time.sleep(duration_s)
        with self._lock:
            frames = [f for f in self._history if f.t >= start]
            if not frames:
                raise StaleTactileError(
                    f"tactile pad '{self.pad}': no sample during the {duration_s} s tare window"
                )
            new_taxels = (np.mean([f.taxels for f in frames], axis=0) + self._offset_taxels).astype(
                np.float32
            )
            new_wrench = (np.mean([f.wrench for f in frames], axis=0) + self._offset_wrench).astype(
                np.float32
            )
            # Re-express the stored history with the new offset so no read returns an un-tared sample.
            shift_taxels, shift_wrench = self._offset_taxels - new_taxels, self._offset_wrench - new_wrench
            self._history = deque(
                (
                    TactileFrame(f.t, f.taxels + shift_taxels, f.wrench + shift_wrench, f.device_t)
                    for f in self._history
                ),
                maxlen=self._history.maxlen,
            )
            self._offset_taxels, self._offset_wrench = new_taxels, new_wrench
        logger.info(
            "tactile pad '%s' tared: wrench offset %s", self.pad, np.round(self._offset_wrench, 3).tolist()
        )

    @property
    def offset(self) -> tuple[np.ndarray, np.ndarray]:
        """Current tare offset (taxels, wrench) subtracted from raw samples."""
        return self._offset_taxels.copy(), self._offset_wrench.copy()

    def set_offset(self, taxels: np.ndarray, wrench: np.ndarray) -> None:
        """Restore a tare stored from an earlier session."""
        self._offset_taxels = np.asarray(taxels, dtype=np.float32).reshape(
            self.config.rows, self.config.cols, 3
        )
        self._offset_wrench = np.asarray(wrench, dtype=np.float32).reshape(WRENCH_DIM)


def wrench_from_taxels(taxels: np.ndarray, pitch_m: tuple[float, float] = (0.0025, 0.0025)) -> np.ndarray:
    """6-D wrench about the pad centre from a (rows, cols, 3) taxel force grid (pad plane z = 0)."""
    rows, cols, _ = taxels.shape
    ys = (np.arange(rows) - (rows - 1) / 2.0) * pitch_m[0]
    xs = (np.arange(cols) - (cols - 1) / 2.0) * pitch_m[1]
    x, y = np.meshgrid(xs, ys)
    positions = np.stack([x, y, np.zeros_like(x)], axis=-1).reshape(-1, 3)
    forces = taxels.reshape(-1, 3).astype(np.float64)
    force = forces.sum(axis=0)
    torque = np.cross(positions, forces).sum(axis=0)
    return np.concatenate([force, torque]).astype(np.float32)
