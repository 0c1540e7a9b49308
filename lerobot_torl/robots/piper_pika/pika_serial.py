"""AgileX Pika gripper / Pika Sense over USB serial, implemented from the vendor protocol.

Written here (not ``agx-pypika``) because that SDK's import name ``pika`` collides with the RabbitMQ
client and it drags in GUI/tracker dependencies. Protocol (the vendor SDK's ``pika/serial_comm.py``):

- 460800 baud 8N1. The device streams UTF-8 JSON objects (``\\r\\n`` inside, trailing commas allowed):
  gripper ``{"motor": {"Speed": rad/s, "Current": mA, "Position": rad}, "motorstatus": {"Voltage": V,
  "DriverTemp": C, "MotorTemp": C, "Status": "0x..", "BusCurrent": mA}}``; Sense ``{"AS5047": {"angle": deg,
  "rad": rad}, "Command": 0|1}``.
- Host command: 1 byte code + little-endian float32 value + ``\\r\\n``.

Lerobot- and torch-free (pyserial only).
"""

from __future__ import annotations

import json
import logging
import math
import re
import struct
import threading
import time
from dataclasses import dataclass, field

logger = logging.getLogger(__name__)

BAUDRATE = 460800
_TRAILING_COMMA = re.compile(r",\s*([}\]])")


class PikaCommand:
    DISABLE = 10
    ENABLE = 11
    SET_ZERO = 12
    CURRENT = 15  # motor current limit [A]
    EFFORT_CTRL = 20
    VELOCITY_CTRL = 21
    POSITION_CTRL = 22  # motor angle [rad]


def encode_command(code: int, value: float = 0.0) -> bytes:
    return bytes([code]) + struct.pack("<f", float(value)) + b"\r\n"


def decode_command(frame: bytes) -> tuple[int, float]:
    """Inverse of encode_command (used by the fake device in tests and by protocol sniffers)."""
    if len(frame) != 7 or frame[5:] != b"\r\n":
        raise ValueError(f"not a Pika command frame: {frame!r}")
    return frame[0], struct.unpack("<f", frame[1:5])[0]


class JsonStreamParser:
    """Extracts brace-balanced JSON objects from a byte stream that may split them anywhere."""

    def __init__(self, max_buffer: int = 16384):
        self._buffer = ""
        self._max = max_buffer

    def feed(self, data: bytes) -> list[dict]:
        self._buffer += data.decode("utf-8", errors="ignore")
        objects = []
        while True:
            start = self._buffer.find("{")
            if start < 0:
                self._buffer = ""
                break
            depth, end = 0, -1
            for i in range(start, len(self._buffer)):
                ch = self._buffer[i]
                if ch == "{":
                    depth += 1
                elif ch == "}":
                    depth -= 1
                    if depth == 0:
                        end = i
                        break
            if end < 0:
                self._buffer = self._buffer[start:][-self._max :]
                break
            text = self._buffer[start : end + 1]
            self._buffer = self._buffer[end + 1 :]
            try:
                objects.append(json.loads(_TRAILING_COMMA.sub(r"\1", text)))
            except json.JSONDecodeError:
                logger.debug("pika: dropped malformed JSON %r", text[:80])
        return objects


# Linkage model of the Pika jaws (vendor gripper.py): motor angle [rad] -> half-width term [m].
_LINK_OFFSET = (180.0 - 43.99) / 180.0 * math.pi


def _half_width(angle: float) -> float:
    a = _LINK_OFFSET - angle
    height = 0.0325 * math.sin(a)
    return math.sqrt(0.058**2 - (height - 0.01456) ** 2) + 0.0325 * math.cos(a)


_HALF_WIDTH_0 = _half_width(0.0)
# The linkage opens monotonically only up to its widest point (~2.21 rad, ~0.11 m): the vendor's
# bisection range (0 .. _LINK_OFFSET) runs past it, so the inverse below stops there instead.
MAX_MOTOR_ANGLE = max((i * _LINK_OFFSET / 4000 for i in range(4001)), key=_half_width)


def opening_from_motor_angle(angle: float) -> float:
    """Jaw opening [m] for a motor angle [rad]."""
    return 2.0 * (_half_width(angle) - _HALF_WIDTH_0)


def motor_angle_from_opening(opening_m: float) -> float:
    """Motor angle [rad] for a jaw opening [m] (bisection; the linkage is monotonic on [0, MAX_MOTOR_ANGLE])."""
    lo, hi = 0.0, MAX_MOTOR_ANGLE
    target = min(max(opening_m, 0.0), opening_from_motor_angle(hi))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if opening_from_motor_angle(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


class PikaError(RuntimeError):
    """The Pika device is missing or silent; the message says what to check."""


@dataclass
class PikaTelemetry:
    t: float = 0.0  # host time.monotonic() of the last message [s]
    motor: dict = field(default_factory=dict)
    motor_status: dict = field(default_factory=dict)
    encoder: dict = field(default_factory=dict)  # Sense AS5047
    command: int | None = None  # Sense button state
    version: str | None = None


class PikaSerialDevice:
    """Serial link + reader thread shared by the gripper and the Sense."""

    kind = "Pika device"

    def __init__(self, port: str, baudrate: int = BAUDRATE, telemetry_timeout_s: float = 2.0):
        self.port = port
        self.baudrate = baudrate
        self.telemetry_timeout_s = telemetry_timeout_s
        self._serial = None
        self._parser = JsonStreamParser()
        self._lock = threading.Lock()
        self._telemetry = PikaTelemetry()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._write_lock = threading.Lock()

    @property
    def is_connected(self) -> bool:
        return self._serial is not None

    def connect(self) -> None:
        import serial  # pyserial

        try:
            self._serial = serial.Serial(self.port, self.baudrate, timeout=0.02, write_timeout=0.5)
        except (serial.SerialException, OSError) as exc:
            raise PikaError(
                f"{self.kind}: cannot open serial port {self.port} ({exc}); check the USB cable, that the udev "
                f"rule created {self.port} (see docs/hardware.md), and that no other program holds it"
            ) from exc
        self._stop.clear()
        self._thread = threading.Thread(target=self._reader, name=f"pika-{self.port}", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + self.telemetry_timeout_s
        while time.monotonic() < deadline and not self._has_telemetry():
            time.sleep(0.005)
        if not self._has_telemetry():
            self.disconnect()
            raise PikaError(
                f"{self.kind}: no telemetry on {self.port} within {self.telemetry_timeout_s} s; check the device "
                f"is powered, that this port is the {self.kind} (not another Pika), and the baud rate ({self.baudrate})"
            )

    def _has_telemetry(self) -> bool:
        raise NotImplementedError

    def disconnect(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self._thread = None
        if self._serial is not None:
            try:
                self._serial.close()
            finally:
                self._serial = None

    def _reader(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._serial.read(self._serial.in_waiting or 1)
            except Exception as exc:  # noqa: BLE001 - unplugging raises several types
                logger.error("%s on %s: read failed (%s)", self.kind, self.port, exc)
                return
            if not data:
                continue
            for obj in self._parser.feed(data):
                self._on_message(obj)

    def _on_message(self, obj: dict) -> None:
        with self._lock:
            t = self._telemetry
            if "motor" in obj:
                t.motor = dict(obj["motor"])
            if "motorstatus" in obj:
                t.motor_status = dict(obj["motorstatus"])
            if "AS5047" in obj:
                t.encoder = dict(obj["AS5047"])
            if "Command" in obj:
                t.command = int(obj["Command"])
            if "Version" in obj:
                t.version = str(obj["Version"])
            t.t = time.monotonic()

    def telemetry(self) -> PikaTelemetry:
        with self._lock:
            t = self._telemetry
            return PikaTelemetry(
                t.t, dict(t.motor), dict(t.motor_status), dict(t.encoder), t.command, t.version
            )

    def age(self) -> float:
        with self._lock:
            return time.monotonic() - self._telemetry.t if self._telemetry.t else float("inf")

    def send(self, code: int, value: float = 0.0) -> None:
        if self._serial is None:
            raise PikaError(f"{self.kind} on {self.port} is not connected")
        with self._write_lock:
            self._serial.write(encode_command(code, value))
            self._serial.flush()


class PikaGripper(PikaSerialDevice):
    """Pika gripper: opening in metres through the motor-angle position loop."""

    kind = "Pika gripper"

    def _has_telemetry(self) -> bool:
        with self._lock:
            return "Position" in self._telemetry.motor

    def enable(self) -> None:
        self.send(PikaCommand.ENABLE)

    def disable(self) -> None:
        self.send(PikaCommand.DISABLE)

    def set_current_limit(self, amps: float) -> None:
        """Caps the motor current, i.e. the grip force (vendor: ~2 A gives ~20 N)."""
        self.send(PikaCommand.CURRENT, max(0.0, float(amps)))

    def set_opening(self, opening_m: float) -> float:
        """Command a jaw opening [m]; returns the motor angle sent [rad]."""
        angle = motor_angle_from_opening(opening_m)
        self.send(PikaCommand.POSITION_CTRL, angle)
        return angle

    def opening(self) -> float:
        """Measured jaw opening [m]."""
        return opening_from_motor_angle(float(self.telemetry().motor.get("Position", 0.0)))

    def current_ma(self) -> float:
        return float(self.telemetry().motor.get("Current", 0.0))


class PikaSense(PikaSerialDevice):
    """Pika Sense handheld: trigger encoder (-> the gripper opening it asks for) and its Command button."""

    kind = "Pika Sense"

    def _has_telemetry(self) -> bool:
        with self._lock:
            return bool(self._telemetry.encoder)

    def opening(self) -> float:
        """Opening [m] the Sense trigger asks for (same linkage model as the gripper)."""
        return opening_from_motor_angle(float(self.telemetry().encoder.get("rad", 0.0)))

    def button(self) -> bool:
        return bool(self.telemetry().command)
