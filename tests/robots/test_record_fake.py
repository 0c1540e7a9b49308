"""End to end: stock ``lerobot-record`` and ``torl-record`` drive piper_pika + piper_pika_teleop against the
fakes (virtual CAN follower + leader, Pika pty, fake camera, fake pads), in-process so the fakes are
reachable; the datasets must pass ``torl-dataset validate``."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from lerobot_torl.data import schema
from tests.robots import fake_camera  # noqa: F401 - registers camera type fake_camera
from tests.robots.fake_pika import FakePikaDevice
from tests.robots.fake_piper import FakePiper
from tests.robots.robot_fakes import LOADED_BOX_TIMEOUT_S

PADS_FLAG = "--robot.tactile={left: {type: fake, fz: 3.0, stale_after_s: 0.1}, right: {type: fake, fz: 1.0, stale_after_s: 0.1}}"


@pytest.fixture
def rig():
    from tests.robots.robot_fakes import fake_rig

    with fake_rig() as devices:
        yield devices


def common_flags(arm, leader, pika, root, repo):
    return [
        "--robot.type=piper_pika",
        f"--robot.can_name={arm.channel}",
        "--robot.can_interface=virtual",
        f"--robot.gripper_port={pika.port}",
        PADS_FLAG,
        "--robot.cameras={wrist: {type: fake_camera, width: 32, height: 24, fps: 30}}",
        f"--robot.feedback_timeout_s={LOADED_BOX_TIMEOUT_S}",
        "--robot.rest_timeout_s=2",
        "--teleop.type=piper_pika_teleop",
        f"--teleop.leader_can_name={leader.channel}",
        "--teleop.leader_can_interface=virtual",
        f"--teleop.leader_timeout_s={LOADED_BOX_TIMEOUT_S}",
        "--teleop.takeover_input=none",
        f"--dataset.repo_id=local/{repo}",
        f"--dataset.root={root}",
        "--dataset.single_task=lock the latch",
        "--dataset.num_episodes=1",
        "--dataset.episode_time_s=1",
        "--dataset.reset_time_s=0",
        "--dataset.fps=20",
        "--dataset.video=false",
        "--dataset.push_to_hub=false",
        "--play_sounds=false",
    ]


def assert_valid(root):
    from dataset_tools.validate import validate

    report = validate(root)
    assert report.ok, [p.line() for p in report.problems]
    return report


@pytest.mark.slow
def test_stock_lerobot_record_with_piper_pika_then_from_state(rig, tmp_path, monkeypatch):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.scripts import lerobot_record

    from dataset_tools.convert import from_state
    from lerobot_torl.data.io import load_columns

    arm, leader, pika = rig
    root = tmp_path / "stock"
    argv = ["lerobot-record", *common_flags(arm, leader, pika, root, "stock"), "--dataset.no_stamp=true"]
    monkeypatch.setattr(sys, "argv", argv)
    lerobot_record.main()

    ds = LeRobotDataset("local/stock", root=root)
    names = ds.meta.features["observation.state"]["names"]
    assert names == list(schema.STATE_NAMES) + list(
        schema.WRENCH_NAMES
    )  # wrench floats land in the state by name
    assert ds.meta.features["action"]["names"] == list(schema.STATE_NAMES)
    assert ds.meta.robot_type == "piper_pika" and ds.num_frames >= 5
    frame = ds[ds.num_frames - 1]
    state = frame["observation.state"].numpy()
    assert state[names.index("left.fz")] == pytest.approx(3.0, abs=1e-4)
    assert state[names.index("right.fz")] == pytest.approx(1.0, abs=1e-4)
    # the recorded action is the leader's pose, and the follower was driven toward it
    np.testing.assert_allclose(frame["action"].numpy()[:6], leader.joints_rad(), atol=1e-4)
    assert frame["observation.images.wrist"].shape == (3, 24, 32)

    # lerobot-replay drives a (fresh) robot with the recorded actions
    from lerobot.scripts import lerobot_replay

    from tests.robots.robot_fakes import new_channel

    replay_arm = FakePiper(new_channel("replay"), initial_rad=(0.1, 0.5, -0.5, 0.0, 0.2, 0.0))
    try:
        robot_flags = [
            f for f in argv[1:] if f.startswith("--robot.") and not f.startswith("--robot.can_name")
        ]
        monkeypatch.setattr(
            sys,
            "argv",
            [
                "lerobot-replay",
                *robot_flags,
                f"--robot.can_name={replay_arm.channel}",
                "--dataset.repo_id=local/stock",
                f"--dataset.root={root}",
                "--dataset.episode=0",
                "--play_sounds=false",
            ],
        )
        lerobot_replay.main()
        recorded = ds[ds.num_frames - 1]["action"].numpy()[:6]
        targets = np.array(replay_arm.joint_commands) / (1000 * 180 / np.pi)
        # the recorded leader pose is within one max_relative_target step of the start, so it is sent as is
        assert np.min(np.abs(targets - recorded).max(axis=1)) < 1e-4
    finally:
        replay_arm.close()

    # the replay pad backend also plays a stock recording (wrench entries found inside observation.state)
    from lerobot_torl.robots.tactile import ReplayTactileConfig, make_tactile_sensor

    replay = make_tactile_sensor(ReplayTactileConfig(root=root), "left")
    replay.connect()
    try:
        assert replay.read().wrench[2] == pytest.approx(3.0, abs=1e-4)
    finally:
        replay.disconnect()

    converted = from_state(root, tmp_path / "stock_torl")
    assert_valid(converted)
    cols = load_columns(converted, [schema.WRENCH, schema.STATE])
    assert cols[schema.WRENCH].shape[1] == 12 and cols[schema.STATE].shape[1] == 7
    assert np.allclose(cols[schema.WRENCH][:, 2], 3.0, atol=1e-4)
    assert arm.frames(0x471)[-1].data[1] == 0x01  # the robot parked and disabled at the end


def test_torl_record_cli_writes_the_project_schema(rig, tmp_path, monkeypatch):
    from lerobot_torl.data.io import load_columns, read_info
    from lerobot_torl.robots import record as torl_record

    arm, leader, pika = rig
    root = tmp_path / "torl"
    argv = [
        "torl-record",
        *common_flags(arm, leader, pika, root, "torl"),
        "--teleop.start_intervening=true",
        "--taxels=true",
        "--tare_s=0.1",
    ]
    monkeypatch.setattr(sys, "argv", argv)
    torl_record.main()

    report = assert_valid(root)
    assert report.episodes == 1
    info = read_info(root)
    assert info["robot_type"] == "piper_pika"
    for key in (
        schema.WRENCH,
        schema.IS_INTERVENTION,
        schema.STAGE,
        schema.tactile_key("left"),
        "observation.images.wrist",
    ):
        assert key in info["features"], key
    cols = load_columns(
        root, [schema.WRENCH, schema.IS_INTERVENTION, schema.DONE, schema.tactile_key("left"), schema.ACTION]
    )
    # --tare_s zeroed the constant fake load (3 N left, 1 N right) before recording
    assert np.allclose(cols[schema.WRENCH], 0.0, atol=1e-4)
    assert np.all(cols[schema.IS_INTERVENTION] == 1.0)
    assert cols[schema.DONE].reshape(-1).tolist()[-1] is True and not any(cols[schema.DONE].reshape(-1)[:-1])
    assert cols[schema.tactile_key("left")].shape[1:] in ((8, 6, 3), (288,))
    assert np.allclose(cols[schema.tactile_key("left")], 0.0, atol=1e-4)


def run_scripted_recorder(rig, root, script):
    """torl-record's loop with a scripted human: ``script[step]`` is a key to tap or a callable to run
    (with the robot) when the recorder reads the teleop events for the n-th time."""
    import draccus
    from lerobot.robots import make_robot_from_config
    from lerobot.teleoperators import make_teleoperator_from_config

    from lerobot_torl.registry import register_all
    from lerobot_torl.robots.record import Recorder, _record_config_class

    register_all(raise_errors=True)
    arm, leader, pika = rig
    flags = common_flags(arm, leader, pika, root, root.name)
    flags = [f for f in flags if not f.startswith("--dataset.episode_time_s")] + [
        "--dataset.episode_time_s=30"
    ]
    cfg = draccus.parse(config_class=_record_config_class(), args=flags)
    robot, teleop = make_robot_from_config(cfg.robot), make_teleoperator_from_config(cfg.teleop)
    keys = teleop.core.injected
    real_events, step = teleop.core.get_events, {"n": 0}

    def scripted_events():
        step["n"] += 1
        action = script.get(step["n"])
        if isinstance(action, str):
            keys.tap(action)
        elif action is not None:
            action(robot)
        return real_events()

    teleop.core.get_events = scripted_events
    teleop.connect()
    robot.connect()
    recorder = Recorder(cfg, robot, teleop)
    try:
        recorder.run(root)
    finally:
        robot.disconnect()
        teleop.disconnect()
    return recorder


def test_torl_record_marks_control_source_stage_and_success_from_keys(rig, tmp_path):
    from lerobot_torl.data.io import load_columns

    root = tmp_path / "keys"
    run_scripted_recorder(rig, root, {3: "space", 8: "2", 12: "space", 16: "s"})

    assert_valid(root)
    cols = load_columns(
        root, [schema.IS_INTERVENTION, schema.STAGE, schema.REWARD, schema.DONE, schema.ACTION, schema.STATE]
    )
    human = cols[schema.IS_INTERVENTION].reshape(-1)
    stage = cols[schema.STAGE].reshape(-1)
    assert len(human) == 16  # the success key ends the episode at step 16
    assert human.tolist() == [0.0] * 2 + [1.0] * 9 + [0.0] * 5
    assert stage.tolist() == [0] * 7 + [2] * 9
    assert cols[schema.REWARD].reshape(-1).tolist() == [0.0] * 15 + [1.0]
    # policy steps hold the measured pose: the recorded action is the observed state
    np.testing.assert_allclose(cols[schema.ACTION][0, :6], cols[schema.STATE][0, :6], atol=1e-5)


@pytest.mark.slow
@pytest.mark.parametrize("script", ["lerobot-record", "torl-record"])
def test_console_scripts_in_a_separate_process(script, tmp_path):
    """The installed console scripts, in their own process (plugin discovery by dist name, CLI parsing),
    with the fakes loaded into that process by the test-only plugin tests.robots.torl_fake_rig."""
    import os
    import subprocess
    from pathlib import Path

    from tests.robots.robot_fakes import new_channel

    pika = FakePikaDevice("gripper", motor_angle=0.3)

    class Channel:  # common_flags only needs .channel
        def __init__(self, name):
            self.channel = name

    arm, leader = Channel(new_channel("proc")), Channel(new_channel("proc_leader"))
    root = tmp_path / script
    flags = common_flags(arm, leader, pika, root, script.replace("-", "_"))
    extra = ["--dataset.no_stamp=true"] if script == "lerobot-record" else ["--teleop.start_intervening=true"]
    env = dict(
        os.environ,
        TORL_FAKE_ARM=arm.channel,
        TORL_FAKE_LEADER=leader.channel,
        PYTHONPATH=os.pathsep.join([str(Path(__file__).parents[2]), os.environ.get("PYTHONPATH", "")]),
    )
    exe = Path(sys.executable).parent / script
    try:
        result = subprocess.run(
            [str(exe), "--robot.discover_packages_path=tests.robots.torl_fake_rig", *flags, *extra],
            env=env,
            capture_output=True,
            text=True,
            timeout=240,
        )
    finally:
        pika.close()
    assert result.returncode == 0, result.stderr[-3000:]
    if script == "lerobot-record":
        from dataset_tools.convert import from_state

        root = from_state(root, tmp_path / "converted")
    report = assert_valid(root)
    assert report.episodes == 1 and report.frames >= 5


def test_torl_record_discards_an_attempt_with_a_stale_pad(rig, tmp_path):
    from lerobot_torl.data.io import load_columns

    root = tmp_path / "stale"
    script = {
        # The pad hangs for three 50 ms steps: by the third observation its newest sample is older than
        # stale_after_s (0.1 s) whatever the machine's load. Two steps were a coin flip on a fast machine
        # (the second observation came ~95-105 ms after the freeze).
        3: lambda robot: robot.driver.pads["right"].freeze(),
        6: lambda robot: robot.driver.pads["right"].freeze(False),
        14: "s",
    }
    recorder = run_scripted_recorder(rig, root, script)
    assert recorder.discarded_stale >= 1
    report = assert_valid(root)  # no NaN reached the dataset
    assert report.episodes == 1
    assert np.all(np.isfinite(load_columns(root, [schema.WRENCH])[schema.WRENCH]))


def test_torl_record_refuses_taxel_pads_whose_grid_is_not_the_schemas_before_recording():
    from types import SimpleNamespace

    from lerobot_torl.robots.record import _schema_options
    from tests.robots.robot_fakes import fake_pads

    cfg = SimpleNamespace(
        taxels=True,
        image_height=None,
        image_width=None,
        stage_labels=["base"],
        dataset=SimpleNamespace(video=False, fps=20),
    )
    pads = fake_pads()
    assert _schema_options(
        cfg, SimpleNamespace(config=SimpleNamespace(cameras={}, tactile=pads))
    ).include_taxels
    pads["left"] = fake_pads(rows=6, cols=8)["left"]  # same 144 values, rows and columns swapped
    with pytest.raises(ValueError, match=r"--robot.tactile.left is 6 x 8 taxels.*\(8, 6, 3\)"):
        _schema_options(cfg, SimpleNamespace(config=SimpleNamespace(cameras={}, tactile=pads)))
