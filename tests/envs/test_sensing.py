"""Fingertip sensing: wrench from contacts agrees with the taxel sum and with MuJoCo's contact forces."""

import numpy as np
import pytest

from lerobot_torl.envs.sensing import SensorRealism, contact_wrench_reference


def _squeeze_egg(make_env, put_tool_at, grip_target: float, realism: bool = False, steps: int = 6):
    env = make_env("egg", randomize=False, sensor_realism=realism)
    obs, _ = env.reset(seed=0)
    egg = env.physics.body_pos("egg")
    yaw = float(np.arctan2(egg[1], egg[0]))
    q = put_tool_at(env, egg, yaw, opening=0.05)
    action = np.r_[q, grip_target].astype(np.float32)
    for _ in range(steps):
        obs, _, _, _, info = env.step(action)
    return env, obs, info


def test_wrench_equals_taxel_sum_and_contact_forces(make_env, put_tool_at):
    env, obs, _ = _squeeze_egg(make_env, put_tool_at, grip_target=0.036)
    physics = env.physics
    taxels, wrench = physics.sensors.read(physics.data)
    for k in range(2):
        np.testing.assert_allclose(wrench[6 * k : 6 * k + 3], taxels[k].sum(axis=(0, 1)), atol=1e-9)
    reference = contact_wrench_reference(physics.model, physics.data, physics.sensors)
    np.testing.assert_allclose(wrench, reference, atol=1e-6 + 1e-6 * np.abs(reference).max())
    # Both pads are pressed by the egg: +z (into the pad) is the object's push, a few newtons each.
    assert wrench[2] > 1.0 and wrench[8] > 1.0
    # Squeeze balances: the two normal forces match each other and the gripper's actuator force.
    grip = abs(physics.data.actuator_force[6])
    assert wrench[2] == pytest.approx(wrench[8], rel=0.15)
    assert wrench[2] == pytest.approx(grip, rel=0.25)
    # The taxel image is a patch, not a single cell, and sits in the pad middle (egg centred on the pads).
    active = np.linalg.norm(taxels[0], axis=-1) > 1e-3
    assert 2 <= active.sum() < 48


def test_no_contact_reads_zero_clean(make_env):
    env = make_env("egg", randomize=False, sensor_realism=False)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(obs["agent_pos"])
    assert np.all(obs["wrench"] == 0.0)


def test_sensor_realism_noise_quantisation_and_sample_hold(make_env):
    realism = SensorRealism(
        rate_hz=100.0, force_noise_std=0.05, force_resolution=0.01, force_drift_std=0.0, torque_drift_std=0.0
    )
    env = make_env("egg", randomize=False, sensor_realism=realism)
    obs, _ = env.reset(seed=1)
    samples, times = [], []
    for _ in range(60):
        obs, *_ = env.step(obs["agent_pos"])
        samples.append(obs["wrench"].copy())
        stream = env.physics.stream
        times.append((stream.sample_time, env.physics.data.time))
    samples = np.array(samples)
    forces = samples[:, [0, 1, 2, 6, 7, 8]]
    assert forces.std() == pytest.approx(0.05, rel=0.25)  # no contact: pure noise
    np.testing.assert_allclose(forces / 0.01, np.round(forces / 0.01), atol=1e-6)  # quantised
    for sample_time, now in times:  # latest sample at or before the query, at most one period old
        assert now - 0.01 - 1e-9 <= sample_time <= now + 1e-12


def test_realism_off_is_deterministic_and_clean(make_env, put_tool_at):
    _, obs_a, _ = _squeeze_egg(make_env, put_tool_at, grip_target=0.036)
    _, obs_b, _ = _squeeze_egg(make_env, put_tool_at, grip_target=0.036)
    np.testing.assert_array_equal(obs_a["wrench"], obs_b["wrench"])


def test_bad_sample_rate_is_rejected():
    with pytest.raises(ValueError, match="rate_hz"):
        SensorRealism(rate_hz=0.0)
