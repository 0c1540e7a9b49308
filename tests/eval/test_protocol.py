"""The evaluation protocol: held-out seeds, per-trial success/failure, throughput and the paper tables."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_torl.eval.protocol import (
    ScoringSplit,
    TaskResult,
    TrialResult,
    load_split,
    main_table,
    results_to_json,
    run_protocol,
)


def trial(success: bool, seconds: float, failure: str | None = None) -> TrialResult:
    return TrialResult("full_task", 0, success, failure, int(seconds * 20), seconds, 0.0, 0.0)


def test_shipped_split_is_held_out_from_training_seeds():
    split = load_split()
    assert split.trials == 30 and split.throughput_window_s == 3600
    seeds = {s for task in ("coffee_cup", "latch", "egg", "full_task") for s in split.seeds(task)}
    assert len(seeds) == 4 * 30 and min(seeds) >= 1_000_000  # training data uses seeds < 1,000,000


def test_throughput_counts_successes_inside_the_window_including_resets():
    split = ScoringSplit(trials=5, reset_time_s=30.0, throughput_window_s=600.0)
    result = TaskResult(
        "full_task", [trial(True, 170), trial(False, 200, "drop"), trial(True, 150), trial(True, 100)]
    )
    # clock: 170 ok(1) +30 -> 200; +200 = 400 (fail) +30 -> 430; +150 = 580 ok(2) +30 -> 610; +100 = 710 > 600
    assert result.throughput(split) == 2
    assert result.failure_counts() == {"drop": 1}
    assert result.mean_success_time_s() == pytest.approx((170 + 150 + 100) / 3)


def test_main_table_has_our_rows_and_the_paper_rows():
    split = ScoringSplit(trials=2)
    results = {
        "latch": TaskResult(
            "latch",
            [
                TrialResult("latch", 1, True, None, 100, 5.0, 3.0, 0.1),
                TrialResult("latch", 2, False, "incomplete_lock", 400, 20.0, 3.0, 0.1),
            ],
        )
    }
    table = main_table([results_to_json("TORL-VLA (sim)", results, split)])
    assert "| TORL-VLA (sim) | — | 1/2 | — | — | — | — |" in table
    assert "| TORL-VLA | 30/30 | 29/30 | 30/30 | 28/30 | 165.45 | 21 |" in table
    assert "different setting" in table


@pytest.mark.slow
def test_protocol_scores_the_scripted_expert_on_the_sim_twin():
    from lerobot_torl.eval.scripted import ScriptedExpertActor

    split = ScoringSplit(trials=3)
    results = run_protocol(
        ScriptedExpertActor,
        ("latch",),
        split,
        progress=False,
        env_kwargs={"obs_type": "agent_pos", "include_environment_state": True},
    )
    latch = results["latch"]
    assert [t.seed for t in latch.trials] == split.seeds("latch")
    assert latch.successes >= 2, [(t.success, t.failure) for t in latch.trials]
    assert all(t.steps > 20 and np.isfinite(t.max_normal_force) for t in latch.trials)
    # the expert grips the bar at ~8 N: the recorded peak pad force must see it (it read a missing info key, always 0)
    assert all(t.max_normal_force > 2.0 for t in latch.trials if t.success), [
        t.max_normal_force for t in latch.trials
    ]


def test_newest_learner_checkpoint_is_found_in_a_torl_online_run(tmp_path):
    from lerobot_torl.policies.torl.cli import newest_checkpoint

    for step in ("000000100", "000001000", "000000999"):
        (tmp_path / "run" / "checkpoints" / step).mkdir(parents=True)
    assert newest_checkpoint(tmp_path / "run").name == "000001000"
    assert newest_checkpoint(tmp_path / "run" / "checkpoints" / "000000100").name == "000000100"
    (tmp_path / "empty" / "checkpoints").mkdir(parents=True)
    with pytest.raises(FileNotFoundError, match="no learner checkpoint"):
        newest_checkpoint(tmp_path / "empty")


def test_protocol_prompts_the_policy_with_the_envs_task_description_as_lerobot_eval_does(monkeypatch):
    """The policy was trained on the dataset's task string (the env's description): the task id is not a prompt."""
    import gymnasium as gym

    from lerobot_torl.envs import gym_id
    from lerobot_torl.eval import actors, cli

    prompts = {}
    monkeypatch.setattr(
        actors,
        "LeRobotPolicyActor",
        lambda path, task_description, **kw: prompts.setdefault(path, task_description),
    )
    make_actor = cli.protocol_actor_factory("ckpt", "cpu", "method")
    for task in ("coffee_cup", "latch", "egg", "full_task"):
        prompts.clear()
        make_actor(task)
        env = gym.make(gym_id(task), obs_type="agent_pos", disable_env_checker=True).unwrapped
        assert prompts["ckpt"] == env.task_description != task
        env.close()
