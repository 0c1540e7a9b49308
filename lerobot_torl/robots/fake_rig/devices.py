"""Fake rig devices at the transport boundary: a Piper arm on a python-can virtual bus and a Pika gripper /
Pika Sense behind a pseudo-terminal. The real drivers talk to them exactly as to the hardware.

``FakePiper`` speaks only CAN frames (docs/hardware.md): it reads the host's 0x151 mode, 0x155-0x157 joint
targets (big-endian int32, 0.001 deg), 0x471 enable/disable and 0x150 e-stop, and sends 0x2A5-0x2A7 joint
feedback at ``rate_hz``, 0x2A1 status and 0x261-0x266 low-speed driver info (enable bit) at a tenth of it.
Joints move toward the target at ``max_speed_rad_s`` while enabled, in CAN mode and not e-stopped.

``FakePikaDevice``: the driver opens the pty's slave path with pyserial exactly like /dev/ttyUSB81 and talks
the vendor protocol (JSON telemetry out, 7-byte ``code + <f32 + \\r\\n`` commands in).

Needs python-can and pyserial (the ``[hardware]`` or ``[test]`` extra). Used by the tests and by the
``piper_pika_fake_rig`` robot type (lerobot_torl.robots.fake_rig).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import pty
import select
import struct
import threading
import time
import tty

import can

from lerobot_torl.robots.piper_pika.pika_serial import PikaCommand

MILLIDEG_PER_RAD = 1000.0 * 180.0 / math.pi


class FakePiper:
    def __init__(
        self,
        channel: str,
        initial_rad=(0.0,) * 6,
        rate_hz: float = 200.0,
        max_speed_rad_s: float = 2.0,
        enable_on_request: bool = True,
        leader: bool = False,
    ):
        self.channel = channel
        self.joints_mdeg = [int(round(v * MILLIDEG_PER_RAD)) for v in initial_rad]
        self.target_mdeg: list[int] | None = None
        self.enabled = False
        self.enable_on_request = enable_on_request
        self.estopped = False
        self.ctrl_mode = 0
        self.speed_percent = 0
        self.mit_mode = 0
        self.rate_hz = rate_hz
        self.max_speed_mdeg_s = max_speed_rad_s * MILLIDEG_PER_RAD
        self.leader = leader  # a leader arm in master mode sends 0x155-0x157 "control" frames instead
        self.received: list[can.Message] = []
        self.joint_commands: list[list[int]] = []
        self.silent = threading.Event()
        self._lock = threading.Lock()
        self._bus = can.interface.Bus(channel=channel, interface="virtual")
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._rx, daemon=True),
            threading.Thread(target=self._tx, daemon=True),
        ]
        for th in self._threads:
            th.start()

    # --- host -> arm ---
    def _rx(self) -> None:
        partial: dict[int, tuple[int, int]] = {}
        while not self._stop.is_set():
            msg = self._bus.recv(timeout=0.02)
            if msg is None:
                continue
            with self._lock:
                self.received.append(msg)
                aid, data = msg.arbitration_id, bytes(msg.data)
                if aid == 0x151:
                    self.ctrl_mode, _move, self.speed_percent, self.mit_mode = (
                        data[0],
                        data[1],
                        data[2],
                        data[3],
                    )
                elif aid in (0x155, 0x156, 0x157):
                    partial[aid] = struct.unpack(">ii", data[:8])
                    if aid == 0x157 and 0x155 in partial and 0x156 in partial:
                        target = [*partial[0x155], *partial[0x156], *partial[0x157]]
                        self.joint_commands.append(target)
                        self.target_mdeg = target
                        partial.clear()
                elif aid == 0x471:
                    if data[1] == 0x02 and self.enable_on_request:
                        self.enabled = True
                    elif data[1] == 0x01:
                        self.enabled = False
                elif aid == 0x150:
                    if data[0] == 0x01:
                        self.estopped = True
                    elif data[0] == 0x02:
                        self.estopped = False

    # --- arm -> host ---
    def _tx(self) -> None:
        period = 1.0 / self.rate_hz
        tick = 0
        while not self._stop.is_set():
            tick += 1
            with self._lock:
                self._step(period)
                joints = list(self.joints_mdeg)
                enabled = self.enabled
            if not self.silent.is_set():
                ids = (0x155, 0x156, 0x157) if self.leader else (0x2A5, 0x2A6, 0x2A7)
                for k, aid in enumerate(ids):
                    self._send(aid, struct.pack(">ii", joints[2 * k], joints[2 * k + 1]))
                if tick % 10 == 0:  # status and driver info come slower than joint feedback
                    self._send(0x2A1, bytes([self.ctrl_mode, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00]))
                    foc = (1 << 6) if enabled else 0
                    for i in range(6):
                        self._send(0x261 + i, struct.pack(">HhbBH", 240, 30, 30, foc, 100))
            time.sleep(period)

    def _step(self, dt: float) -> None:
        if self.target_mdeg is None or not self.enabled or self.estopped or self.ctrl_mode != 0x01:
            return
        max_step = self.max_speed_mdeg_s * dt
        self.joints_mdeg = [
            int(round(j + max(-max_step, min(max_step, t - j))))
            for j, t in zip(self.joints_mdeg, self.target_mdeg)
        ]

    def _send(self, aid: int, data: bytes) -> None:
        self._bus.send(can.Message(arbitration_id=aid, data=data, is_extended_id=False))

    # --- test helpers ---
    def joints_rad(self) -> list[float]:
        with self._lock:
            return [v / MILLIDEG_PER_RAD for v in self.joints_mdeg]

    def set_joints_rad(self, values) -> None:
        with self._lock:
            self.joints_mdeg = [int(round(v * MILLIDEG_PER_RAD)) for v in values]

    def frames(self, arbitration_id: int) -> list[can.Message]:
        with self._lock:
            return [m for m in self.received if m.arbitration_id == arbitration_id]

    def last_target_rad(self) -> list[float] | None:
        with self._lock:
            return (
                None if not self.joint_commands else [v / MILLIDEG_PER_RAD for v in self.joint_commands[-1]]
            )

    def close(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout=1.0)
        self._bus.shutdown()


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
            body = json.dumps(
                {
                    "AS5047": {"angle": self.motor_angle * 57.2958, "rad": self.motor_angle},
                    "Command": self.command_button,
                }
            )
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
            with contextlib.suppress(OSError):
                os.close(fd)
