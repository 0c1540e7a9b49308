"""LeRobot glue: the EnvConfig, the real lerobot-eval CLI with the scripted policy, and torl-sim record."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.data import schema

BIN = Path(sys.executable).parent


def test_env_config_features_follow_the_schema():
    from lerobot.envs.utils import env_to_policy_features

    from lerobot_torl.envs.configuration_latchbox import TorlLatchBoxEnv

    cfg = TorlLatchBoxEnv(task="egg")
    assert cfg.type == "torl_latchbox" and cfg.gym_id == "lerobot_torl/LatchBox-Egg-v0"
    features = env_to_policy_features(cfg)
    expected = {schema.image_key(c) for c in schema.CAMERAS} | {schema.STATE, schema.WRENCH, schema.ACTION}
    assert set(features) == expected
    assert features[schema.STATE].shape == (schema.STATE_DIM,)
    assert features[schema.WRENCH].shape == (schema.WRENCH_DIM,)
    assert features[schema.image_key("wrist")].shape == (3, 96, 128)
    assert cfg.gym_kwargs["max_episode_steps"] == 400
    from lerobot_torl.envs.latchbox_env import ENV_STATE_NAMES

    privileged = env_to_policy_features(TorlLatchBoxEnv(task="egg", include_environment_state=True))
    assert privileged["observation.environment_state"].shape == (len(ENV_STATE_NAMES),)
    with pytest.raises(ConfigError, match="--env.task"):
        TorlLatchBoxEnv(task="LatchBoxCup-v0")


def test_env_config_makes_vector_env_with_schema_keys():
    from lerobot.envs.utils import preprocess_observation

    from lerobot_torl.envs.configuration_latchbox import TorlLatchBoxEnv

    cfg = TorlLatchBoxEnv(task="latch", observation_height=32, observation_width=48)
    envs = cfg.create_envs(n_envs=1)
    vec = envs["torl_latchbox"][0]
    try:
        obs, info = vec.reset(seed=0)
        batch = preprocess_observation(obs)
        assert set(batch) == {schema.image_key(c) for c in schema.CAMERAS} | {schema.STATE, schema.WRENCH}
        assert tuple(batch[schema.image_key("global")].shape) == (1, 3, 32, 48)
        assert vec.call("task_description")[0].startswith("Grip the latch")
    finally:
        vec.close()


def _hermetic_env(tmp_path):
    env = dict(os.environ)
    env.update(
        HF_HUB_OFFLINE="1",
        HF_LEROBOT_HOME=str(tmp_path / "lerobot"),
        MUJOCO_GL=env.get("MUJOCO_GL", "egl"),
        WANDB_MODE="disabled",
    )
    return env


@pytest.mark.slow
@pytest.mark.parametrize(
    "episodes, batch, use_async", [(2, 2, "true"), (1, 1, "false")], ids=["async", "sync"]
)
@pytest.mark.slow
def test_lerobot_eval_runs_the_scripted_policy(tmp_path, episodes, batch, use_async):
    from lerobot_torl.policies.scripted.modeling_scripted import save_scripted_policy

    policy_dir = save_scripted_policy(tmp_path / "policy", task="latch")
    out = tmp_path / "eval"
    cmd = [
        str(BIN / "lerobot-eval"),
        f"--policy.path={policy_dir}",
        "--env.type=torl_latchbox",
        "--env.task=latch",
        "--env.include_environment_state=true",
        "--env.observation_height=48",
        "--env.observation_width=64",
        f"--eval.n_episodes={episodes}",
        f"--eval.batch_size={batch}",
        f"--eval.use_async_envs={use_async}",
        f"--output_dir={out}",
    ]
    result = subprocess.run(cmd, env=_hermetic_env(tmp_path), capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    overall = json.loads((out / "eval_info.json").read_text())["overall"]
    assert overall["n_episodes"] == episodes
    assert overall["pc_success"] == 100.0


def test_scripted_policy_refuses_another_tasks_env():
    import torch

    from lerobot_torl.envs.tasks import TASK_DESCRIPTIONS
    from lerobot_torl.policies.scripted.configuration_scripted import TorlScriptedConfig
    from lerobot_torl.policies.scripted.modeling_scripted import TorlScriptedPolicy

    policy = TorlScriptedPolicy(TorlScriptedConfig(task="egg"))
    batch = {
        "observation.state": torch.zeros(1, 7),
        schema.WRENCH: torch.zeros(1, 12),
        "observation.environment_state": torch.zeros(1, 31),
        "task": [TASK_DESCRIPTIONS["latch"]],
    }
    with pytest.raises(
        ValueError, match=r"--policy.task=egg but the env runs the 'latch' task \(--env.task=latch\)"
    ):
        policy.select_action(batch)


@pytest.mark.slow
def test_lerobot_eval_of_a_scripted_policy_on_another_task_names_both(tmp_path):
    # The check must see what lerobot-eval really passes (the env's task description through the processors).
    cmd = [
        str(BIN / "lerobot-eval"),
        "--policy.type=torl_scripted",
        "--policy.task=egg",
        "--env.type=torl_latchbox",
        "--env.task=latch",
        "--env.include_environment_state=true",
        "--env.observation_height=48",
        "--env.observation_width=64",
        "--eval.n_episodes=1",
        "--eval.batch_size=1",
        "--eval.use_async_envs=false",
        f"--output_dir={tmp_path / 'eval'}",
    ]
    result = subprocess.run(cmd, env=_hermetic_env(tmp_path), capture_output=True, text=True, timeout=600)
    assert result.returncode != 0
    assert "--policy.task=egg but the env runs the 'latch' task" in result.stderr, result.stderr[-3000:]


@pytest.mark.slow
def test_torl_sim_record_writes_a_valid_dataset(tmp_path):
    out = tmp_path / "demos"
    cmd = [
        str(BIN / "torl-sim"),
        "record",
        "--task",
        "latch",
        "--episodes",
        "2",
        "--out",
        str(out),
        "--image-size",
        "48",
        "64",
        "--taxels",
    ]
    result = subprocess.run(cmd, env=_hermetic_env(tmp_path), capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    validate = subprocess.run(
        [str(BIN / "torl-dataset"), "validate", str(out)],
        env=_hermetic_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert validate.returncode == 0, validate.stdout[-3000:] + validate.stderr[-2000:]
    info = subprocess.run(
        [str(BIN / "torl-dataset"), "info", str(out)],
        env=_hermetic_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert "robot piper_pika_sim (MuJoCo sim twin" in info.stdout, info.stdout + info.stderr[-2000:]

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("local/latchbox_latch", root=out)
    assert ds.num_episodes == 2 and ds.fps == schema.FPS
    assert set(schema.make_features(schema.SchemaOptions(include_taxels=True))) <= set(ds.features)
    frame = ds[5]
    assert frame[schema.image_key("fisheye")].shape == (3, 48, 64)
    assert frame[schema.tactile_key("left")].shape == schema.TAXEL_SHAPE
    columns = ds.hf_dataset.with_format("numpy")
    assert np.all(columns[schema.IS_INTERVENTION][:] == 1.0)  # demonstrations: control source = human
    stages = set(np.asarray(columns[schema.STAGE][:]).reshape(-1).tolist())
    assert schema.DEFAULT_STAGE_LABELS.index("latch_lock") in stages and 0 in stages
    rewards = np.asarray(columns[schema.REWARD][:]).reshape(-1)
    assert rewards.sum() == 2.0  # one success step per episode


def test_torl_sim_rejects_bad_arguments(tmp_path):
    result = subprocess.run(
        [str(BIN / "torl-sim"), "record", "--task", "latch", "--episodes", "0", "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2 and "--episodes" in result.stderr
    result = subprocess.run(
        [str(BIN / "torl-sim"), "record", "--task", "cups", "--episodes", "1", "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2 and "--task" in result.stderr
    assert not (tmp_path / "x").exists()
