"""piper_pika driver and LeRobot robot class against a fake Piper (python-can virtual bus), a fake Pika
(pty), fake cameras and fake pads."""

from __future__ import annotations

import math
import struct
import subprocess
import sys
import time

import numpy as np
import pytest

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.data.schema import STATE_NAMES, WRENCH_NAMES
from lerobot_torl.robots.piper_pika.constants import MILLIDEG_PER_RAD, default_joint_limits
from lerobot_torl.robots.piper_pika.driver import EmergencyStopError, PiperPikaDriver, PiperPikaError
from lerobot_torl.robots.piper_pika.pika_serial import (
    PikaCommand,
    PikaError,
    motor_angle_from_opening,
    opening_from_motor_angle,
)
from lerobot_torl.robots.tactile import StaleTactileError
from tests.helpers.torl_testing import wait_until
from tests.robots.robot_fakes import driver_settings, new_channel


@pytest.fixture
def driver(fake_piper, fake_pika):
    d = PiperPikaDriver(driver_settings(fake_piper, fake_pika))
    d.connect()
    yield d
    if d.is_connected:
        d.disconnect()


def action_from(joints, gripper):
    out = {name: float(v) for name, v in zip(STATE_NAMES[:6], joints)}
    out["gripper.pos"] = float(gripper)
    return out


def test_connect_enables_and_holds_the_measured_pose_first(driver, fake_piper):
    enable = fake_piper.frames(0x471)
    assert enable and enable[0].data[0] == 7 and enable[0].data[1] == 0x02
    # the first targets on the bus are the arm's own pose (no jump to a stale target), at 1 % speed
    first = fake_piper.joint_commands[0]
    expected = [round(v * MILLIDEG_PER_RAD) for v in (0.1, 0.5, -0.5, 0.0, 0.2, 0.0)]
    assert all(abs(a - b) <= 1 for a, b in zip(first, expected))
    mode = fake_piper.frames(0x151)[0].data
    assert (mode[0], mode[1], mode[2], mode[3]) == (0x01, 0x01, 1, 0x00)


def test_observation_features_values_and_units(driver, fake_piper, fake_pika):
    obs = driver.get_observation()
    assert list(obs) == list(STATE_NAMES) + list(WRENCH_NAMES)
    np.testing.assert_allclose([obs[k] for k in STATE_NAMES[:6]], fake_piper.joints_rad(), atol=1e-6)
    assert obs["gripper.pos"] == pytest.approx(opening_from_motor_angle(0.3), abs=1e-6)
    assert all(isinstance(v, float) for v in obs.values())


def test_action_reaches_the_bus_in_sdk_units(driver, fake_piper, fake_pika):
    target = [0.12, 0.52, -0.48, 0.03, 0.18, -0.04]
    sent = driver.send_action(action_from(target, 0.03))
    np.testing.assert_allclose([sent[k] for k in STATE_NAMES[:6]], target, atol=1e-12)
    expected_mdeg = [round(v * 180 / math.pi * 1000) for v in target]
    assert wait_until(lambda: fake_piper.joint_commands and fake_piper.joint_commands[-1] == expected_mdeg)
    frames = [m for m in fake_piper.received if m.arbitration_id in (0x151, 0x155, 0x156, 0x157)][-4:]
    assert [m.arbitration_id for m in frames] == [0x151, 0x155, 0x156, 0x157]  # mode frame before targets
    assert frames[0].data[2] == driver.settings.speed_percent
    j1, j2 = struct.unpack(">ii", bytes(frames[1].data))
    assert (j1, j2) == (round(0.12 * 180 / math.pi * 1000), round(0.52 * 180 / math.pi * 1000))
    assert wait_until(
        lambda: (
            fake_pika.position_commands()
            and abs(fake_pika.position_commands()[-1] - motor_angle_from_opening(sent["gripper.pos"])) < 1e-5
        )
    )
    assert wait_until(lambda: np.allclose(fake_piper.joints_rad(), target, atol=1e-4))


def test_targets_are_clamped_to_the_joint_table_intersection(fake_piper, fake_pika):
    d = PiperPikaDriver(
        driver_settings(fake_piper, fake_pika, max_relative_target=None, max_gripper_step_m=None)
    )
    d.connect()
    try:
        lower, upper = default_joint_limits()
        assert upper[5] == pytest.approx(math.radians(120))  # SDK tighter than the model (3.14)
        assert lower[2] == pytest.approx(-2.697)  # model tighter than the SDK (-170 deg)
        sent = d.send_action(action_from([9.0, -1.0, -9.0, 0.0, 2.0, 5.0], 0.5))
        assert [sent[k] for k in STATE_NAMES[:6]] == pytest.approx(
            [upper[0], 0.0, lower[2], 0.0, upper[4], upper[5]]
        )
        assert sent["gripper.pos"] == pytest.approx(0.09)
        assert wait_until(lambda: fake_piper.joint_commands[-1][5] == 120000)
        assert round(math.radians(120) * MILLIDEG_PER_RAD) == 120000
    finally:
        d.disconnect()


def test_max_relative_target_limits_each_step(driver, fake_piper):
    present = np.array(fake_piper.joints_rad())
    sent = driver.send_action(action_from(present + np.array([0.5, -0.5, 0.01, 0, 0, 0]), 0.08))
    step = np.array([sent[k] for k in STATE_NAMES[:6]]) - present
    np.testing.assert_allclose(step, [0.05, -0.05, 0.01, 0, 0, 0], atol=1e-5)
    assert sent["gripper.pos"] == pytest.approx(opening_from_motor_angle(0.3) + 0.02, abs=1e-5)


def test_wrench_guard_holds_pose_and_never_closes_the_gripper(driver, fake_piper, fake_pika):
    driver.pads["left"].set_force(fz=25.0)  # > max_pad_force_n = 15 N
    assert wait_until(lambda: driver.pads["left"].latest().wrench[2] > 20)
    present = np.array(fake_piper.joints_rad())
    opening = driver.gripper.opening()
    sent = driver.send_action(action_from(present + 0.03, opening - 0.01))  # move and squeeze harder
    np.testing.assert_allclose([sent[k] for k in STATE_NAMES[:6]], present, atol=1e-5)
    assert sent["gripper.pos"] == pytest.approx(opening, abs=1e-6)
    assert (
        driver.guard_active
        and driver.guard_events[-1].kind == "engaged"
        and driver.guard_events[-1].pad == "left"
    )
    opened = driver.send_action(action_from(present, opening + 0.01))  # opening is still allowed
    assert opened["gripper.pos"] == pytest.approx(opening + 0.01, abs=1e-5)
    driver.pads["left"].set_force(fz=2.0)
    assert wait_until(lambda: driver.pads["left"].latest().wrench[2] < 3)
    moved = driver.send_action(action_from(present + 0.03, opening))
    assert moved["joint_1.pos"] == pytest.approx(present[0] + 0.03, abs=1e-5)
    assert driver.guard_events[-1].kind == "released"


def test_wrench_guard_can_be_turned_off(fake_piper, fake_pika):
    d = PiperPikaDriver(driver_settings(fake_piper, fake_pika, wrench_guard=False))
    d.connect()
    try:
        d.pads["right"].set_force(fz=40.0)
        assert wait_until(lambda: d.pads["right"].latest().wrench[2] > 30)
        present = np.array(fake_piper.joints_rad())
        sent = d.send_action(action_from(present + 0.02, 0.0))
        assert sent["joint_1.pos"] == pytest.approx(present[0] + 0.02, abs=1e-5)
    finally:
        d.disconnect()


def test_refuses_to_move_on_stale_wrench(driver, fake_piper):
    driver.pads["right"].freeze()
    assert wait_until(lambda: driver.pads["right"].is_stale())
    present = np.array(fake_piper.joints_rad())
    sent = driver.send_action(action_from(present + 0.04, 0.0))
    np.testing.assert_allclose([sent[k] for k in STATE_NAMES[:6]], present, atol=1e-5)
    assert driver.refused_stale_steps == 1 and driver.guard_events[-1].kind == "stale"
    assert driver.guard_events[-1].pad == "right"
    obs = driver.get_observation()  # observing still works, the wrench reads NaN
    assert math.isnan(obs["right.fz"]) and not math.isnan(obs["joint_1.pos"])
    driver.settings.stale_wrench_policy = "raise"
    time.sleep(0.05)  # let the fake arm's receiver drain the hold command above
    n_commands = len(fake_piper.joint_commands)
    with pytest.raises(StaleTactileError, match="right"):
        driver.send_action(action_from(present + 0.04, 0.0))
    assert len(fake_piper.joint_commands) == n_commands  # nothing was sent


def test_emergency_stop_blocks_motion_until_resume(driver, fake_piper):
    driver.emergency_stop()
    assert wait_until(lambda: fake_piper.estopped)
    assert fake_piper.frames(0x150)[-1].data[0] == 0x01
    with pytest.raises(EmergencyStopError):
        driver.send_action(action_from(fake_piper.joints_rad(), 0.0))
    driver.resume()
    assert wait_until(lambda: not fake_piper.estopped)
    driver.send_action(action_from(fake_piper.joints_rad(), 0.0))


def test_disconnect_after_emergency_stop_keeps_motors_on(driver, fake_piper):
    driver.emergency_stop()
    driver.disconnect()
    assert all(m.data[1] != 0x01 for m in fake_piper.frames(0x471))  # no disable: the arm would fall


def test_disconnect_goes_to_rest_then_disables(driver, fake_piper, fake_pika):
    driver.disconnect()
    np.testing.assert_allclose(fake_piper.joints_rad(), 0.0, atol=0.021)
    assert wait_until(lambda: not fake_piper.enabled)
    assert fake_piper.frames(0x471)[-1].data[1] == 0x01
    assert wait_until(lambda: any(code == PikaCommand.DISABLE for code, _ in fake_pika.commands))
    assert not driver.is_connected
    with pytest.raises(PiperPikaError, match="not connected"):
        driver.get_observation()


def test_disconnect_does_not_disable_away_from_rest(fake_piper, fake_pika):
    fake_piper.max_speed_mdeg_s = 0.0  # the arm cannot move: rest is never reached
    d = PiperPikaDriver(driver_settings(fake_piper, fake_pika, rest_timeout_s=0.3))
    d.connect()
    d.disconnect()
    assert all(m.data[1] != 0x01 for m in fake_piper.frames(0x471))
    assert fake_piper.enabled


def test_connection_errors_say_what_to_check(fake_piper, fake_pika, tmp_path):
    from lerobot_torl.robots.piper_pika.driver import PiperPikaSettings
    from tests.robots.robot_fakes import fake_pads

    lonely = new_channel("nobody")
    settings = PiperPikaSettings(
        can_name=lonely,
        can_interface="virtual",
        gripper_port=fake_pika.port,
        tactile=fake_pads(),
        connect_timeout_s=0.3,
    )
    with pytest.raises(PiperPikaError, match=f"no joint feedback .*{lonely}.*powered"):
        PiperPikaDriver(settings).connect()
    missing_can = PiperPikaSettings(
        can_name="torl_no_such_can", gripper_port=fake_pika.port, tactile=fake_pads()
    )
    with pytest.raises(PiperPikaError, match="torl_no_such_can.*ip link set torl_no_such_can"):
        PiperPikaDriver(missing_can).connect()  # the real socketcan path: the interface does not exist
    with pytest.raises(PikaError, match="ttyUSB_nope"):
        PiperPikaDriver(
            driver_settings(fake_piper, fake_pika, gripper_port=str(tmp_path / "ttyUSB_nope"))
        ).connect()
    fake_piper.enable_on_request = False
    with pytest.raises(PiperPikaError, match="enabled"):
        PiperPikaDriver(driver_settings(fake_piper, fake_pika, connect_timeout_s=0.3)).connect()


def test_settings_validation_names_the_field():
    from lerobot_torl.robots.piper_pika.driver import PiperPikaSettings
    from tests.robots.robot_fakes import fake_pads

    with pytest.raises(ConfigError, match="tactile"):
        PiperPikaSettings(tactile={"left": fake_pads()["left"]})
    with pytest.raises(ConfigError, match="rest_pose"):
        PiperPikaSettings(tactile=fake_pads(), rest_pose=[0.0] * 5)
    with pytest.raises(ValueError, match="empty"):
        PiperPikaSettings(tactile=fake_pads(), joint_limits_lower=[3.0] * 6).joint_limits()


def test_lerobot_robot_class_with_fake_cameras(fake_piper, fake_pika):
    from lerobot.robots import make_robot_from_config

    from lerobot_torl.robots.piper_pika.config_piper_pika import PiperPikaConfig
    from tests.robots import fake_camera  # importing it registers type fake_camera
    from tests.robots.fake_piper import FakePiper  # the fixture fake_piper shadows the module's name here
    from tests.robots.robot_fakes import fake_pads

    config = PiperPikaConfig(
        can_name=fake_piper.channel,
        can_interface="virtual",
        gripper_port=fake_pika.port,
        tactile=fake_pads(),
        cameras={"wrist": fake_camera.FakeCameraConfig(width=32, height=24, fps=30)},
    )
    robot = make_robot_from_config(config)
    assert type(robot).__name__ == "PiperPika" and robot.name == "piper_pika"
    features = robot.observation_features
    assert [k for k, v in features.items() if v is float] == list(STATE_NAMES) + list(WRENCH_NAMES)
    assert features["wrist"] == (24, 32, 3)
    assert list(robot.action_features) == list(STATE_NAMES)
    robot.connect()
    try:
        obs = robot.get_observation()
        assert obs["wrist"].shape == (24, 32, 3) and obs["wrist"].dtype == np.uint8
        robot.send_action(action_from(fake_piper.joints_rad(), 0.02))
    finally:
        robot.disconnect()
    failing = PiperPikaConfig(
        can_name=new_channel(),
        can_interface="virtual",
        gripper_port=fake_pika.port,
        tactile=fake_pads(),
        cameras={"global": fake_camera.FakeCameraConfig(width=8, height=8, fps=30, fail_on_connect=True)},
    )
    arm = FakePiper(failing.can_name)
    try:
        with pytest.raises(PiperPikaError, match="camera 'global'"):
            make_robot_from_config(failing).connect()
        assert not arm.frames(0x471)  # the motors were never enabled
    finally:
        arm.close()


def test_driver_and_tactile_import_without_torch_or_lerobot():
    code = (
        "import sys\n"
        "import lerobot_torl.robots.piper_pika.driver, lerobot_torl.robots.tactile, lerobot_torl.robots.teleop.intervention\n"
        "import lerobot_torl.robots.tactile.replay, lerobot_torl.robots.tactile.sim, lerobot_torl.robots.tactile.tacta\n"
        "import lerobot_torl.robots.record\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'lerobot')]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
