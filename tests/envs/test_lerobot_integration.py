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
        "--env.task=latch",
        "--dataset.num_episodes=2",
        f"--dataset.root={out}",
        "--env.observation_height=48",
        "--env.observation_width=64",
        "--taxels=true",
    ]
    result = subprocess.run(cmd, env=_hermetic_env(tmp_path), capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-3000:]
    validate = subprocess.run(
        [str(BIN / "torl-dataset"), "validate", f"--dataset.root={out}"],
        env=_hermetic_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert validate.returncode == 0, validate.stdout[-3000:] + validate.stderr[-2000:]
    info = subprocess.run(
        [str(BIN / "torl-dataset"), "info", f"--dataset.root={out}"],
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
    def torl_sim(*args):
        return subprocess.run([str(BIN / "torl-sim"), *args], capture_output=True, text=True)

    out = f"--dataset.root={tmp_path / 'x'}"
    result = torl_sim("record", "--env.task=latch", "--dataset.num_episodes=0", out)
    assert (
        result.returncode == 2 and "error: --dataset.num_episodes must be in [1, inf], got 0" in result.stderr
    )
    result = torl_sim("record", "--env.task=cups", "--dataset.num_episodes=1", out)
    assert result.returncode == 2 and "error: --env.task='cups' is not one of" in result.stderr
    result = torl_sim(
        "record", "--env.task=latch", "--dataset.num_episodes=1", out, "--env.observation_width=8"
    )
    assert result.returncode == 2 and "error: --env.observation_width must be in [16, inf]" in result.stderr
    result = torl_sim(
        "record", "--env.task=latch", "--dataset.num_episodes=1", out, "--dataset.push_to_hub=true"
    )
    assert result.returncode == 2 and "--dataset.push_to_hub=true needs --dataset.repo_id" in result.stderr
    result = torl_sim("record", "--dataset.num_episodes=1", out)
    assert result.returncode == 2 and "error: --env.task is required" in result.stderr
    result = torl_sim(
        "record", "--task", "latch", "--episodes", "1", "--out", str(tmp_path / "x")
    )  # old spelling
    assert result.returncode == 2 and "unrecognized arguments" in result.stderr
    result = torl_sim("expert", "--env.task=egg", "--eval.n_episodes=0")
    assert result.returncode == 2 and "error: --eval.n_episodes must be in [1, inf], got 0" in result.stderr
    result = torl_sim("render", "--env.task=latch")
    assert result.returncode == 2 and "error: --output_dir is required" in result.stderr
    result = torl_sim("bogus")
    assert result.returncode == 2 and "usage: torl-sim {record,render,expert}" in result.stderr
    assert not (tmp_path / "x").exists()


def test_torl_sim_help_lists_each_commands_flags():
    result = subprocess.run([str(BIN / "torl-sim"), "record", "--help"], capture_output=True, text=True)
    assert result.returncode == 0
    for flag in (
        "--env.task",
        "--env.observation_height",
        "--env.randomize",
        "--env.sensor_realism",
        "--dataset.root",
        "--dataset.repo_id",
        "--dataset.num_episodes",
        "--dataset.video",
        "--dataset.push_to_hub",
        "--max_attempts",
        "--keep_failures",
    ):
        assert flag in result.stdout, flag
    result = subprocess.run([str(BIN / "torl-sim"), "--help"], capture_output=True, text=True)
    assert result.returncode == 0 and "torl-sim expert --env.task=egg --eval.n_episodes=10" in result.stdout


def test_torl_sim_defaults_match_the_old_cli():
    from lerobot_torl.config_errors import parse_subcommand_or_exit
    from lerobot_torl.envs import cli as sim_cli

    command, cfg = parse_subcommand_or_exit(
        sim_cli.COMMANDS,
        ["record", "--env.task=egg", "--dataset.num_episodes=4", "--dataset.root=x"],
        "torl-sim",
    )
    assert command == "record" and isinstance(cfg, sim_cli.RecordConfig)
    assert (cfg.env.observation_height, cfg.env.observation_width) == (96, 128)
    assert cfg.max_attempts == 2 * 4 + 5 and cfg.repo_id == "local/latchbox_egg" and cfg.seed == 0
    assert cfg.env.randomize and cfg.env.sensor_realism and cfg.dataset.video and not cfg.dataset.push_to_hub
    assert not (cfg.taxels or cfg.clean_expert or cfg.keep_failures or cfg.overwrite)
    _, cfg = parse_subcommand_or_exit(
        sim_cli.COMMANDS, ["render", "--env.task=latch", "--output_dir=o"], "torl-sim"
    )
    assert (cfg.env.observation_height, cfg.env.observation_width, cfg.step, cfg.seed) == (240, 320, 60, 0)
    _, cfg = parse_subcommand_or_exit(sim_cli.COMMANDS, ["expert", "--env.task=egg"], "torl-sim")
    assert (cfg.eval.n_episodes, cfg.seed, cfg.clean_expert) == (10, 0, False)
