"""Gym wrapper: registration, spaces, determinism per seed, rendering, bad input."""

import gymnasium as gym
import numpy as np
import pytest

import lerobot_torl.envs as sim
from lerobot_torl.data import schema
from lerobot_torl.envs.latchbox_env import ENV_STATE_NAMES


def _rollout(env, seed, steps=25):
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(123)  # the same action sequence for every call
    trace = [obs]
    for _ in range(steps):
        action = obs["agent_pos"] + rng.normal(0, 0.02, size=7).astype(np.float32)
        action[6] = 0.07
        obs, *_ = env.step(action)
        trace.append(obs)
    return trace


@pytest.mark.parametrize("task", list(sim.TASK_IDS))
def test_gym_ids_registered_with_episode_limit(task):
    spec = gym.spec(sim.gym_id(task))
    assert spec.max_episode_steps == sim.EPISODE_STEPS[task]
    assert spec.id == f"lerobot_torl/{sim.TASK_IDS[task]}"


def test_same_seed_same_episode_different_seed_different_start(make_env):
    env_a, env_b = make_env("full_task"), make_env("full_task")
    _rollout(env_b, seed=5, steps=10)  # a previous episode must not leak into the next one
    a, b = _rollout(env_a, seed=3), _rollout(env_b, seed=3)
    for obs_a, obs_b in zip(a, b):
        for key in ("agent_pos", "wrench", "environment_state"):
            np.testing.assert_array_equal(obs_a[key], obs_b[key])
    c = _rollout(env_a, seed=4, steps=0)
    assert not np.array_equal(a[0]["environment_state"], c[0]["environment_state"])


def test_observation_layout_and_rendering(make_env):
    env = make_env(
        "coffee_cup",
        obs_type="pixels_agent_pos",
        image_size=(48, 64),
        include_tactile=True,
        render_size=(60, 80),
    )
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert set(obs["pixels"]) == set(schema.CAMERAS)
    for image in obs["pixels"].values():
        assert image.dtype == np.uint8 and image.shape == (48, 64, 3)
        assert image.std() > 5  # a real picture, not a blank buffer
    assert obs["agent_pos"].shape == (schema.STATE_DIM,) and obs["wrench"].shape == (schema.WRENCH_DIM,)
    assert obs["tactile"]["left"].shape == schema.TAXEL_SHAPE
    assert obs["environment_state"].shape == (len(ENV_STATE_NAMES),)
    assert env.render().shape == (60, 80, 3)
    assert env.task == "coffee_cup" and "cup" in env.task_description
    for key in ("is_success", "failure", "stage", "contact_window", "max_fingertip_force"):
        assert key in info
    assert schema.DEFAULT_STAGE_LABELS[info["stage"]] == info["stage_name"]
    obs, reward, terminated, truncated, info = env.step(obs["agent_pos"])
    assert env.observation_space.contains(obs) and reward == 0.0 and not terminated


def test_action_is_absolute_target_in_state_units(make_env):
    env = make_env("latch", randomize=False)
    obs, _ = env.reset(seed=0)
    target = obs["agent_pos"].copy()
    target[0] += 0.15
    target[6] = 0.02
    for _ in range(30):
        obs, *_ = env.step(target)
    assert obs["agent_pos"][0] == pytest.approx(target[0], abs=0.01)
    assert obs["agent_pos"][6] == pytest.approx(0.02, abs=0.002)


def test_bad_inputs_name_the_problem(make_env):
    with pytest.raises(ValueError, match="task='cupboard'"):
        make_env("cupboard")
    with pytest.raises(ValueError, match="cameras"):
        make_env("egg", cameras=("global", "top"))
    env = make_env("egg")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="7 values"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="non-finite"):
        env.step(np.full(7, np.nan))


def test_sim_modules_import_without_torch_or_lerobot():
    import subprocess
    import sys

    code = (
        "import sys; import lerobot_torl.envs, lerobot_torl.envs.expert, lerobot_torl.envs.supervisor, "
        "lerobot_torl.envs.cli; bad = [m for m in ('torch', 'lerobot') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
