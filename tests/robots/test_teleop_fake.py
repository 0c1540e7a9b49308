"""Intervention teleop: a fake leader Piper on a virtual bus, a fake Pika Sense on a pty, injected keys,
and a foot pedal read from an evdev-format pipe."""

from __future__ import annotations

import os

import numpy as np
import pytest

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.robots.piper_pika.pika_serial import opening_from_motor_angle
from lerobot_torl.robots.teleop.inputs import EvdevPedalInput, QueueInput, pack_input_event
from lerobot_torl.robots.teleop.intervention import InterventionSettings, InterventionTeleopCore
from lerobot_torl.robots.teleop.leaders import LeaderError
from tests.helpers.torl_testing import wait_until
from tests.robots.robot_fakes import LOADED_BOX_TIMEOUT_S


@pytest.fixture
def keys():
    return QueueInput()


@pytest.fixture
def teleop(fake_leader, keys):
    core = InterventionTeleopCore(
        InterventionSettings(
            leader_can_name=fake_leader.channel,
            leader_can_interface="virtual",
            takeover_input="none",
            leader_timeout_s=LOADED_BOX_TIMEOUT_S,
        ),
        inputs=[keys],
    )
    core.connect()
    yield core
    core.disconnect()


def test_leader_arm_joints_arrive_in_radians(teleop, fake_leader):
    assert wait_until(
        lambda: np.allclose(list(teleop.get_action().values())[:6], fake_leader.joints_rad(), atol=1e-5)
    )
    action = teleop.get_action()
    assert list(action) == [
        "joint_1.pos",
        "joint_2.pos",
        "joint_3.pos",
        "joint_4.pos",
        "joint_5.pos",
        "joint_6.pos",
        "gripper.pos",
    ]
    fake_leader.set_joints_rad([0.3, 0.6, -0.7, 0.1, -0.2, 0.4])
    assert wait_until(lambda: teleop.get_action()["joint_3.pos"] == pytest.approx(-0.7, abs=1e-5))


def test_toggle_flips_intervention_and_events_are_one_shot(teleop, keys):
    assert teleop.get_events()["is_intervention"] is False
    keys.tap("space")
    assert teleop.get_events()["is_intervention"] is True
    keys.tap("s")
    events = teleop.get_events()
    assert events["success"] and events["terminate_episode"] and events["is_intervention"]
    again = teleop.get_events()
    assert not again["success"] and not again["terminate_episode"] and again["is_intervention"]
    keys.tap("r")
    assert teleop.get_events()["rerecord_episode"]
    keys.tap("space")
    assert teleop.get_events()["is_intervention"] is False


def test_stage_keys_and_emergency_stop(teleop, keys):
    assert teleop.stage is None
    keys.tap("2")
    teleop.poll()
    assert teleop.stage == 2
    keys.tap("e")
    teleop.poll()
    assert teleop.estop_requested


def test_hold_mode_is_a_dead_man_switch(fake_leader, keys):
    core = InterventionTeleopCore(
        InterventionSettings(
            leader_can_name=fake_leader.channel,
            leader_can_interface="virtual",
            takeover_input="none",
            takeover_mode="hold",
        ),
        inputs=[keys],
    )
    keys.press("space")
    assert core.get_events()["is_intervention"]
    keys.release("space")
    assert not core.get_events()["is_intervention"]


def test_foot_pedal_from_an_evdev_stream(tmp_path):
    fifo = tmp_path / "pedal-event-kbd"
    os.mkfifo(fifo)
    writer_fd = os.open(fifo, os.O_RDWR)  # keep a writer so the non-blocking reader never sees EOF
    pedal = EvdevPedalInput(str(fifo), key_code=30)
    pedal.start()
    try:
        os.write(writer_fd, pack_input_event(30, 1) + pack_input_event(31, 1) + pack_input_event(30, 2))
        os.write(writer_fd, pack_input_event(30, 0)[:10])  # half an event: kept for the next poll
        events = pedal.poll()
        assert [(e.key, e.pressed) for e in events] == [("pedal", True)]
        os.write(writer_fd, pack_input_event(30, 0)[10:])
        assert [(e.key, e.pressed) for e in pedal.poll()] == [("pedal", False)]
    finally:
        pedal.stop()
        os.close(writer_fd)
    with pytest.raises(RuntimeError, match="input"):
        EvdevPedalInput(str(tmp_path / "missing")).start()


def test_pika_sense_drives_gripper_and_its_button_takes_over(fake_leader, fake_sense):
    core = InterventionTeleopCore(
        InterventionSettings(
            leader_can_name=fake_leader.channel,
            leader_can_interface="virtual",
            gripper_source="pika_sense",
            sense_port=fake_sense.port,
            takeover_input="sense_button",
            takeover_mode="hold",
            leader_timeout_s=LOADED_BOX_TIMEOUT_S,
        )
    )
    core.connect()
    try:
        assert core.get_action()["gripper.pos"] == pytest.approx(opening_from_motor_angle(0.6), abs=1e-6)
        assert not core.get_events()["is_intervention"]
        fake_sense.command_button = 1
        assert wait_until(lambda: core.get_events()["is_intervention"])
        fake_sense.command_button = 0
        assert wait_until(lambda: not core.get_events()["is_intervention"])
    finally:
        core.disconnect()


def test_silent_leader_is_reported():
    from tests.robots.robot_fakes import new_channel

    core = InterventionTeleopCore(
        InterventionSettings(
            leader_can_name=new_channel("silent"), leader_can_interface="virtual", takeover_input="none"
        )
    )
    core.leader.timeout_s = 0.2
    with pytest.raises(LeaderError, match="leader mode"):
        core.connect()


def test_a_leader_that_stops_streaming_stops_the_read_and_names_the_flag(fake_leader):
    core = InterventionTeleopCore(
        InterventionSettings(
            leader_can_name=fake_leader.channel,
            leader_can_interface="virtual",
            takeover_input="none",
            leader_timeout_s=0.05,
        )
    )
    core.connect()
    try:
        core.get_action()
        fake_leader.silent.set()
        assert wait_until(lambda: core.leader.age() > 0.05)
        with pytest.raises(LeaderError, match="went silent .*limit 50 ms, --teleop.leader_timeout_s"):
            core.get_action()
    finally:
        core.disconnect()


def test_settings_validation():
    with pytest.raises(ConfigError, match="releases"):
        InterventionSettings(takeover_input="terminal", takeover_mode="hold")
    with pytest.raises(ConfigError, match="gripper_source"):
        InterventionSettings(gripper_source="joystick")
    with pytest.raises(ConfigError, match="leader_timeout_s"):
        InterventionSettings(leader_timeout_s=0)


def test_lerobot_teleoperator_exposes_hil_events(fake_leader):
    from lerobot.teleoperators import make_teleoperator_from_config
    from lerobot.teleoperators.utils import TeleopEvents

    from lerobot_torl.robots.teleop.config_piper_pika_teleop import PiperPikaTeleopConfig

    config = PiperPikaTeleopConfig(
        leader_can_name=fake_leader.channel,
        leader_can_interface="virtual",
        takeover_input="none",
        start_intervening=True,
        leader_timeout_s=LOADED_BOX_TIMEOUT_S,
    )
    teleop = make_teleoperator_from_config(config)
    assert type(teleop).__name__ == "PiperPikaTeleop"
    teleop.connect()
    try:
        events = teleop.get_teleop_events()
        assert set(events) == {
            TeleopEvents.IS_INTERVENTION,
            TeleopEvents.SUCCESS,
            TeleopEvents.FAILURE,
            TeleopEvents.TERMINATE_EPISODE,
            TeleopEvents.RERECORD_EPISODE,
        }
        assert events[TeleopEvents.IS_INTERVENTION] is True
        teleop.core.injected.tap("f")
        events = teleop.get_teleop_events()
        assert events[TeleopEvents.FAILURE] and events[TeleopEvents.TERMINATE_EPISODE]
        assert set(teleop.get_action()) == set(teleop.action_features)
    finally:
        teleop.disconnect()


def test_terminal_keys_arrive_as_presses():
    import pty

    from lerobot_torl.robots.teleop.inputs import TerminalKeyboardInput

    master, slave = pty.openpty()
    source = TerminalKeyboardInput(tty_path=os.ttyname(slave))
    source.start()
    try:
        os.write(master, b" s3")
        events = []
        assert wait_until(lambda: events.extend(source.poll()) or len(events) >= 3)
        assert [(e.key, e.pressed) for e in events] == [("space", True), ("s", True), ("3", True)]
    finally:
        source.stop()
        os.close(master)
        os.close(slave)
