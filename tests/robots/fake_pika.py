"""A fake Pika gripper / Pika Sense behind a pseudo-terminal: the driver opens the pty's slave path
with pyserial exactly like /dev/ttyUSB81 and talks the vendor protocol (JSON telemetry out, 7-byte
``code + <f32 + \\r\\n`` commands in)."""

from __future__ import annotations

import json
import os
import pty
import select
import struct
import threading
import time
import tty

from lerobot_torl.robots.piper_pika.pika_serial import PikaCommand


class FakePikaDevice:
    def __init__(self, kind: str = "gripper", rate_hz: float = 100.0, motor_angle: float = 0.3):
        self.kind = kind
        self.master, slave = pty.openpty()
        tty.setraw(slave)
        self.port = os.ttyname(slave)
        self._slave = slave  # kept open so the pty survives between driver reconnects
        self.motor_angle = motor_angle  # gripper motor / Sense encoder [rad]
        self.current_ma = -100
        self.command_button = 0
        self.enabled = False
        self.current_limit_a: float | None = None
        self.commands: list[tuple[int, float]] = []
        self.silent = threading.Event()
        self.rate_hz = rate_hz
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _telemetry(self) -> bytes:
        if self.kind == "sense":
            body = json.dumps({"AS5047": {"angle": self.motor_angle * 57.2958, "rad": self.motor_angle}, "Command": self.command_button})
            return body.encode()
        # The vendor firmware's layout: CRLF inside the object and a trailing comma before a brace.
        return (
            '{\r\n"motor":{\r\n"Speed":0.0,\r\n"Current":%d,\r\n"Position":%.6f\r\n}\r\n,\r\n"motorstatus":{\r\n'
            '"Voltage":24.1,\r\n"DriverTemp":31,\r\n"MotorTemp":33,\r\n"Status":"0x00",\r\n"BusCurrent":120,\r\n}\r\n\r\n}'
            % (self.current_ma, self.motor_angle)
        ).encode()

    def _run(self) -> None:
        buffer = b""
        period = 1.0 / self.rate_hz
        next_tx = time.monotonic()
        while not self._stop.is_set():
            readable, _, _ = select.select([self.master], [], [], 0.002)
            if readable:
                try:
                    buffer += os.read(self.master, 256)
                except OSError:
                    return
                while len(buffer) >= 7:
                    frame, buffer = buffer[:7], buffer[7:]
                    code, value = frame[0], struct.unpack("<f", frame[1:5])[0]
                    self._apply(code, value)
            if time.monotonic() >= next_tx:
                next_tx += period
                if not self.silent.is_set():
                    with self._lock:
                        data = self._telemetry()
                    try:
                        os.write(self.master, data)
                    except OSError:
                        return

    def _apply(self, code: int, value: float) -> None:
        with self._lock:
            self.commands.append((code, value))
            if code == PikaCommand.ENABLE:
                self.enabled = True
            elif code == PikaCommand.DISABLE:
                self.enabled = False
            elif code == PikaCommand.CURRENT:
                self.current_limit_a = value
            elif code == PikaCommand.POSITION_CTRL and self.enabled:
                self.motor_angle = value  # an ideal position loop

    def position_commands(self) -> list[float]:
        with self._lock:
            return [v for c, v in self.commands if c == PikaCommand.POSITION_CTRL]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
