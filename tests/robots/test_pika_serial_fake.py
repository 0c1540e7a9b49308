"""Pika serial protocol, against a fake Pika on a pty."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from lerobot_torl.robots.piper_pika.pika_serial import (
    MAX_MOTOR_ANGLE,
    JsonStreamParser,
    PikaCommand,
    PikaError,
    PikaGripper,
    PikaSense,
    decode_command,
    encode_command,
    motor_angle_from_opening,
    opening_from_motor_angle,
)
from tests.helpers.torl_testing import wait_until


def test_command_frame_is_code_float32_le_crlf():
    frame = encode_command(PikaCommand.POSITION_CTRL, 1.25)
    assert frame == bytes([22]) + struct.pack("<f", 1.25) + b"\r\n"
    assert decode_command(frame) == (22, 1.25)
    with pytest.raises(ValueError):
        decode_command(b"\x16abc")


def test_json_parser_handles_split_objects_crlf_and_trailing_commas():
    parser = JsonStreamParser()
    stream = b'junk{\r\n"motor":{\r\n"Speed":0.5,\r\n"Current":-12,\r\n"Position":0.25\r\n}\r\n,\r\n}{"AS5047":{"rad":1.0,},"Command":1}'
    out = []
    for i in range(0, len(stream), 7):
        out += parser.feed(stream[i : i + 7])
    assert out == [
        {"motor": {"Speed": 0.5, "Current": -12, "Position": 0.25}},
        {"AS5047": {"rad": 1.0}, "Command": 1},
    ]


def test_linkage_model_round_trips_and_is_monotonic():
    angles = np.linspace(0, MAX_MOTOR_ANGLE, 50)
    openings = [opening_from_motor_angle(a) for a in angles]
    assert openings[0] == pytest.approx(0.0, abs=1e-12)
    assert np.all(np.diff(openings) > 0)
    assert 0.09 < openings[-1] < 0.12  # vendor: ~90 mm usable
    for opening in (0.0, 0.01, 0.045, 0.09):
        assert opening_from_motor_angle(motor_angle_from_opening(opening)) == pytest.approx(opening, abs=1e-9)


def test_gripper_reads_opening_and_sends_position_commands(fake_pika):
    gripper = PikaGripper(fake_pika.port)
    gripper.connect()
    try:
        assert gripper.opening() == pytest.approx(opening_from_motor_angle(0.3), abs=1e-6)
        gripper.set_current_limit(1.2)
        gripper.enable()
        angle = gripper.set_opening(0.05)
        assert angle == pytest.approx(motor_angle_from_opening(0.05))
        deadline_ok = wait_until(lambda: fake_pika.position_commands())
        assert deadline_ok
        assert fake_pika.position_commands()[-1] == pytest.approx(angle, rel=1e-6)  # float32 on the wire
        assert fake_pika.current_limit_a == pytest.approx(1.2)
        assert wait_until(lambda: abs(gripper.opening() - 0.05) < 1e-6)
        assert gripper.current_ma() == -100
    finally:
        gripper.disconnect()


def test_sense_reports_trigger_opening_and_button(fake_sense):
    sense = PikaSense(fake_sense.port)
    sense.connect()
    try:
        assert sense.opening() == pytest.approx(opening_from_motor_angle(0.6), abs=1e-6)
        assert not sense.button()
        fake_sense.command_button = 1
        assert wait_until(sense.button)
    finally:
        sense.disconnect()


def test_missing_port_and_silent_device_say_what_to_check(fake_pika, tmp_path):
    with pytest.raises(PikaError, match="cannot open serial port .*ttyUSB_missing.*udev"):
        PikaGripper(str(tmp_path / "ttyUSB_missing")).connect()
    fake_pika.silent.set()
    with pytest.raises(PikaError, match="no telemetry"):
        PikaGripper(fake_pika.port, telemetry_timeout_s=0.3).connect()
