import pytest

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.rl.config import (
    LearnerConfig,
    RefinerConfig,
    ScheduleConfig,
    load_refiner_config,
    load_stage2_config,
)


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


def test_stage2_yaml_is_table_5():
    learner, schedule, estimator = load_stage2_config()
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
    assert (estimator.window, estimator.confidence_threshold, estimator.consecutive_chunks) == (8, 0.9, 2)
    assert (
        learner == LearnerConfig() and schedule == ScheduleConfig()
    )  # the dataclass defaults are the same numbers


def test_bad_config_names_file_and_key(tmp_path):
    bad = tmp_path / "r.yaml"
    bad.write_text("stage: latch_lock\nhidden: 3\n")
    with pytest.raises(ValueError, match=r"r\.yaml.*unknown keys \['hidden'\]"):
        load_refiner_config("latch_lock", bad)
    with pytest.raises(FileNotFoundError, match="nonexistent"):
        load_refiner_config("nonexistent")
    with pytest.raises(ConfigError, match="variant"):
        RefinerConfig(variant="sac")
