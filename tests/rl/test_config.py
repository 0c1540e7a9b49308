import pytest

from lerobot_torl.config_errors import ConfigError, parse_or_exit
from lerobot_torl.configs import config_path
from lerobot_torl.rl.config import (
    LearnerConfig,
    RefinerConfig,
    load_estimator_config,
    load_refiner_config,
)
from lerobot_torl.rl.online.cli import TorlOnlineConfig


@pytest.mark.parametrize(
    "stage, layers", [("cup_insert", 3), ("egg_grasp", 3), ("egg_place", 3), ("latch_lock", 4)]
)
def test_refiner_configs_have_the_papers_depths(stage, layers):
    cfg = load_refiner_config(stage)
    assert (cfg.stage, cfg.hidden_dim, cfg.actor_layers, cfg.critic_layers, cfg.variant) == (
        stage,
        256,
        layers,
        layers,
        "torl",
    )


def test_shipped_stage2_yaml_is_torl_online_config_layout_with_table_5():
    # configs/stage2.yaml is read by draccus as TorlOnlineConfig (torl-online --config_path=...), not by a
    # hand-written loader: a key in the old or a wrong layout fails here.
    cfg = parse_or_exit(
        TorlOnlineConfig, args=[f"--config_path={config_path('stage2.yaml')}", "--env.type=toy_latch"]
    )
    learner, schedule = cfg.learner, cfg.schedule
    assert (
        learner.gamma,
        learner.tau,
        learner.utd_ratio,
        learner.actor_update_every,
        learner.c_int,
        learner.rho_int,
    ) == (0.99, 0.005, 5, 2, 1.0, 0.5)
    assert (
        schedule.warmup_chunks,
        schedule.warmup_updates,
        schedule.snapshot_every,
        schedule.checkpoint_every,
    ) == (300, 5000, 100, 1000)
    # without --config_path the defaults are the dataclasses' (the same Table 5)
    assert parse_or_exit(TorlOnlineConfig, args=["--env.type=toy_latch"]) == cfg
    estimator = load_estimator_config()
    assert (estimator.window, estimator.confidence_threshold, estimator.consecutive_chunks) == (8, 0.9, 2)


def test_torl_online_config_path_values_reach_the_config_and_flags_win(tmp_path):
    settings = tmp_path / "mine.yaml"
    settings.write_text(
        "env:\n  type: torl_latchbox\n  task: latch\n  observation_height: 48\n  routing: ground_truth\n"
        "learner:\n  gamma: 0.9\n  batch_size: 64\nschedule:\n  total_chunks: 123\n  warmup_chunks: 7\n"
        "variant: rlt\n"
    )
    cfg = parse_or_exit(
        TorlOnlineConfig, args=[f"--config_path={settings}", "--schedule.total_chunks=40", "--seed=3"]
    )
    assert (cfg.learner.gamma, cfg.learner.batch_size, cfg.learner.tau) == (0.9, 64, LearnerConfig().tau)
    assert (cfg.schedule.total_chunks, cfg.schedule.warmup_chunks) == (40, 7)  # the flag wins over the file
    assert (cfg.variant, cfg.seed, cfg.env.task, cfg.env.observation_height) == ("rlt", 3, "latch", 48)
    assert cfg.env.observation_width == 128  # lerobot-eval's default for --env.type=torl_latchbox


@pytest.mark.parametrize(
    "text, message",
    [
        ("learner:\n  gama: 0.5\n", "The fields `gama` are not valid for LearnerConfig"),
        ("schedule:\n  total_chunks: -5\n", "--schedule.total_chunks must be in [1, inf], got -5"),
        ("learner: [1, 2\n", "--config_path="),
        (None, "no such file"),
    ],
)
def test_bad_config_path_file_is_one_error_line(tmp_path, capsys, text, message):
    settings = tmp_path / "bad.yaml"
    if text is not None:
        settings.write_text(text)
    with pytest.raises(SystemExit) as excinfo:
        parse_or_exit(
            TorlOnlineConfig, args=["--env.type=toy_latch", f"--config_path={settings}"], prog="torl-online"
        )
    assert excinfo.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("torl-online: error: ") and message in err, err


def test_bad_config_names_file_and_key(tmp_path):
    bad = tmp_path / "r.yaml"
    bad.write_text("stage: latch_lock\nhidden: 3\n")
    with pytest.raises(ValueError, match=r"r\.yaml.*unknown keys \['hidden'\]"):
        load_refiner_config("latch_lock", bad)
    with pytest.raises(FileNotFoundError, match="nonexistent"):
        load_refiner_config("nonexistent")
    with pytest.raises(ConfigError, match="variant"):
        RefinerConfig(variant="sac")
