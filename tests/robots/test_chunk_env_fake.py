"""The robot as the online loop's ChunkEnv, with a human taking over mid-chunk (fakes at the transport)."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_torl.data.schema import STATE_NAMES
from tests.robots.robot_fakes import LOADED_BOX_TIMEOUT_S, fake_pads


def test_chunk_runs_policy_steps_then_human_takeover_then_success(fake_piper, fake_leader, fake_pika):
    from lerobot.robots import make_robot_from_config
    from lerobot.teleoperators import make_teleoperator_from_config

    from lerobot_torl.rl.online.robot_env import PiperPikaChunkEnv
    from lerobot_torl.robots.piper_pika.config_piper_pika import PiperPikaConfig
    from lerobot_torl.robots.teleop.config_piper_pika_teleop import PiperPikaTeleopConfig

    robot = make_robot_from_config(
        PiperPikaConfig(
            can_name=fake_piper.channel,
            can_interface="virtual",
            gripper_port=fake_pika.port,
            tactile=fake_pads(),
            feedback_timeout_s=LOADED_BOX_TIMEOUT_S,
            rest_timeout_s=2.0,
        )
    )
    teleop = make_teleoperator_from_config(
        PiperPikaTeleopConfig(
            leader_can_name=fake_leader.channel,
            leader_can_interface="virtual",
            takeover_input="none",
            leader_timeout_s=LOADED_BOX_TIMEOUT_S,
        )
    )
    env = PiperPikaChunkEnv(robot, teleop, stage="latch_lock", fps=50)
    try:
        obs = env.reset()
        start = np.array([obs[k] for k in STATE_NAMES])
        chunk = np.repeat(start[None], 10, axis=0)
        chunk[:, 0] += 0.01 * np.arange(1, 11)  # the policy nudges joint 1
        keys, real, calls = teleop.core.injected, teleop.core.get_events, {"n": 0}

        def scripted():
            calls["n"] += 1
            if calls["n"] == 4:
                keys.tap("space")  # human takes over before step 4
            if calls["n"] == 7:
                keys.tap("s")  # and declares success at step 7
            return real()

        teleop.core.get_events = scripted
        _, outcome = env.execute(chunk)
        assert outcome.is_human.tolist() == [0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
        assert outcome.terminated and outcome.success and outcome.rewards[-1] == 1.0
        np.testing.assert_allclose(
            outcome.executed[:3, 0], chunk[:3, 0], atol=1e-5
        )  # policy steps as proposed
        # human steps follow the leader, limited by max_relative_target from the measured pose
        assert np.all(np.abs(outcome.executed[3:, 1] - fake_leader.joints_rad()[1]) <= 0.05 + 1e-6)
        with pytest.raises(ValueError, match="chunk must be"):
            env.execute(np.zeros((3, 6)))
    finally:
        env.close()


class _CountingRobot:
    """No hardware: the k-th observation carries wrench k (left.fx) and -k (right.fz), so each history row
    names the control step it was sampled at."""

    def __init__(self):
        from types import SimpleNamespace

        self.observations = 0
        self.is_connected = True
        self.driver = SimpleNamespace(guard_active=False, refused_stale_steps=0, emergency_stop=lambda: None)

    def get_observation(self):
        from lerobot_torl.data.schema import WRENCH_NAMES

        obs = dict.fromkeys(STATE_NAMES, 0.0)
        obs.update(dict.fromkeys(WRENCH_NAMES, 0.0))
        obs["left.fx"], obs["right.fz"] = float(self.observations), -float(self.observations)
        self.observations += 1
        return obs

    def send_action(self, action):
        return dict(action)

    def disconnect(self):
        pass


class _IdleTeleop:
    is_connected = True

    def get_teleop_events(self):
        return {"is_intervention": False}

    def get_action(self):
        raise AssertionError("the human never takes over here")

    def disconnect(self):
        pass


def test_chunk_env_history_is_ten_samples_0p2_s_apart_at_20_hz():
    from lerobot_torl.rl.online.robot_env import PiperPikaChunkEnv

    env = PiperPikaChunkEnv(_CountingRobot(), _IdleTeleop(), stage="latch_lock", fps=20, connect=False)
    obs = env.reset()
    assert obs["wrench_history"].shape == (10, 12)
    assert (
        obs["wrench_history"][:, 0].tolist() == [0.0] * 10
    )  # before 2 s: the episode's first sample repeats
    assert env.in_window(obs) and env.stage_index(obs) == 2  # window=episode: the declared stage
    expected_start = {
        1: [0, 0, 0, 0, 0, 0, 0, 2, 6, 10],
        4: [4, 8, 12, 16, 20, 24, 28, 32, 36, 40],
        5: [14, 18, 22, 26, 30, 34, 38, 42, 46, 50],
    }
    for chunk in range(1, 6):
        start = obs["agent_pos"]
        obs, outcome = env.execute(np.repeat(start[None], 10, axis=0))
        assert not outcome.is_human.any() and len(outcome.executed) == 10
        t = 10 * chunk  # control steps so far = index of the current observation
        history = obs["wrench_history"]
        assert history[-1, 0] == t == obs["wrench"][0]  # the last row is the current wrench
        # J=10 rows, 4 control steps (0.2 s at 20 Hz) apart, oldest first, clamped at the episode start
        np.testing.assert_array_equal(history[:, 0], np.maximum(0, t - 36 + 4 * np.arange(10)))
        np.testing.assert_array_equal(history[:, 8], -history[:, 0])  # right pad's fz, same instants
        if chunk in expected_start:
            assert history[:, 0].tolist() == expected_start[chunk]
    # a new episode starts a new history
    obs = env.reset()
    assert np.all(obs["wrench_history"][:, 0] == obs["wrench"][0])


def test_chunk_env_keys_window_opens_on_the_stage_number_key():
    from types import SimpleNamespace

    from lerobot_torl.rl.online.robot_env import PiperPikaChunkEnv

    teleop = _IdleTeleop()
    teleop.core = SimpleNamespace(stage=2, estop_requested=False)  # left over from the previous episode
    env = PiperPikaChunkEnv(
        _CountingRobot(), teleop, stage="latch_lock", fps=50, connect=False, window="keys"
    )
    obs = env.reset()
    assert (
        teleop.core.stage is None and not env.in_window(obs) and env.stage_index(obs) == 0
    )  # reset clears it
    teleop.core.stage = 2  # the operator pressed "2" (latch_lock in the default stage labels)
    obs, _ = env.execute(np.repeat(obs["agent_pos"][None], 10, axis=0))
    assert env.in_window(obs) and env.stage_index(obs) == 2
    teleop.core.stage = 0  # "0": back to base
    obs, _ = env.execute(np.repeat(obs["agent_pos"][None], 10, axis=0))
    assert not env.in_window(obs)
    estimator_env = PiperPikaChunkEnv(
        _CountingRobot(), teleop, stage="latch_lock", fps=50, connect=False, window="estimator"
    )
    with pytest.raises(RuntimeError, match="estimator"):
        estimator_env.in_window(estimator_env.reset())
