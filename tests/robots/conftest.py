"""Fixtures for the robot tests: everything real down to the transport, fakes at the transport boundary
(python-can virtual bus with a fake Piper, pty with a fake Pika, fake cameras, fake/replay pads)."""

from __future__ import annotations

import pytest

from tests.robots.fake_pika import FakePikaDevice
from tests.robots.fake_piper import FakePiper
from tests.robots.robot_fakes import new_channel


@pytest.fixture
def fake_piper():
    arm = FakePiper(new_channel(), initial_rad=(0.1, 0.5, -0.5, 0.0, 0.2, 0.0))
    yield arm
    arm.close()


@pytest.fixture
def fake_leader():
    leader = FakePiper(new_channel("leader"), initial_rad=(0.12, 0.52, -0.48, 0.0, 0.2, 0.0), leader=True)
    yield leader
    leader.close()


@pytest.fixture
def fake_pika():
    device = FakePikaDevice("gripper", motor_angle=0.3)
    yield device
    device.close()


@pytest.fixture
def fake_sense():
    device = FakePikaDevice("sense", motor_angle=0.6)
    yield device
    device.close()
