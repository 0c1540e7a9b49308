"""The scripted expert succeeds on >= 90% of seeds per task; the supervisor rescues a stalled policy."""

from dataclasses import replace

import numpy as np
import pytest

from lerobot_torl.envs.cli import (
    RecordConfig,
    RecordEnvConfig,
    SimDatasetConfig,
    execution_noise,
    run_episode,
)
from lerobot_torl.envs.expert import Imperfection, ScriptedExpert
from lerobot_torl.envs.latchbox_env import ENV_STATE_NAMES
from lerobot_torl.envs.supervisor import ScriptedSupervisor, SupervisorConfig

SEEDS = range(10)


@pytest.mark.slow
@pytest.mark.parametrize("task", ["coffee_cup", "latch", "egg", "full_task"])
def test_imperfect_expert_success_rate(make_env, task):
    env = make_env(task)  # randomised physics and start poses, sensor realism on
    expert = ScriptedExpert(task, Imperfection())
    outcomes = [run_episode(env, expert, seed) for seed in SEEDS]
    successes = sum(o["is_success"] for o in outcomes)
    failures = [o["failure"] for o in outcomes if not o["is_success"]]
    assert successes >= 0.9 * len(SEEDS), f"{task}: {successes}/{len(SEEDS)} (failures: {failures})"


def test_imperfection_is_seeded_and_changes_the_demonstration(make_env):
    env = make_env("latch", randomize=False)

    def actions(imperfection, expert_seed, steps=80):
        expert = ScriptedExpert("latch", imperfection)
        obs, _ = env.reset(seed=0)
        expert.reset(expert_seed)
        trace = []
        for _ in range(steps):
            trace.append(expert.act(obs))
            obs, *_ = env.step(trace[-1])
        return np.array(trace)

    clean_a, clean_b = actions(Imperfection.none(), 0), actions(Imperfection.none(), 1)
    np.testing.assert_array_equal(clean_a, clean_b)  # the clean expert has no randomness
    noisy_a, noisy_a_again, noisy_b = (
        actions(Imperfection(), 0),
        actions(Imperfection(), 0),
        actions(Imperfection(), 1),
    )
    np.testing.assert_array_equal(noisy_a, noisy_a_again)  # reproducible per seed
    assert np.abs(noisy_a - noisy_b).max() > 1e-3  # different seeds, different demonstrations
    assert np.abs(noisy_a - clean_a).max() > 1e-3


def test_cup_grasp_offset_carries_an_off_centre_grasp_to_the_holder(make_env):
    """The offset moves where the cup sits in the grasp, and the transfer still brings it into the holder."""
    env = make_env("coffee_cup")
    names = list(ENV_STATE_NAMES)
    cup_x = names.index("cup.x")

    def in_hand_offsets(imperfection, seeds):
        expert = ScriptedExpert("coffee_cup", imperfection)
        offsets, outcomes = [], []

        def at_lift(obs, action, info, reward, done):
            if expert.phase == "cup/lift" and len(offsets) < len(outcomes) + 1:
                cup = obs["environment_state"][cup_x : cup_x + 2]
                offsets.append(cup - expert.kin.forward(np.asarray(obs["agent_pos"][:6], float))[0][:2])

        for seed in seeds:
            outcomes.append(run_episode(env, expert, seed, at_lift))
        return np.array(offsets), outcomes

    seeds = range(2000, 2004)
    centred, _ = in_hand_offsets(Imperfection.none(), seeds)
    offset, outcomes = in_hand_offsets(replace(Imperfection.none(), cup_grasp_offset=0.012), seeds)
    assert [o["is_success"] for o in outcomes] == [True] * len(seeds), [o["failure"] for o in outcomes]
    assert np.abs(centred - centred.mean(axis=0)).max() < 0.0015  # the clean expert grasps the cup centred
    assert np.abs(offset - centred).max() > 0.003  # the offset grasps land several mm away from those


def test_cup_place_error_catches_the_rim_and_the_pads_tell_the_retry(make_env):
    """A planned miss of the seat lands the cup on the rim; the pads' shear says so and the retry seats it."""
    env = make_env("coffee_cup")

    def phases(imperfection, seed):
        expert = ScriptedExpert("coffee_cup", imperfection)
        seen = []
        outcome = run_episode(env, expert, seed, lambda *_: seen.append(expert.phase))
        return seen, outcome

    for seed in range(2000, 2003):
        clean, clean_outcome = phases(Imperfection.none(), seed)
        missed, missed_outcome = phases(replace(Imperfection.none(), cup_place_error=0.008), seed)
        assert clean_outcome["is_success"] and "cup/retry" not in clean, (seed, clean_outcome["failure"])
        assert "cup/retry" in missed, seed  # the first descent caught the rim, and touch told the expert
        assert missed_outcome["is_success"], (seed, missed_outcome["failure"])
        assert len(missed) > len(clean)  # the retry costs time: the demonstration shows it


@pytest.mark.slow
def test_rim_retries_leave_noisy_demonstrations_time_to_seat_the_cup(make_env):
    """DART-style execution noise makes the cup touch the rim often; retrying every touch ran the episode out of
    time (14 of 24 such demonstrations succeeded), one retry then pushing on seats it."""
    env = make_env("coffee_cup")
    record = RecordConfig(
        env=RecordEnvConfig(task="coffee_cup"),
        dataset=SimDatasetConfig(root="unused", num_episodes=1),
        execution_noise=0.01,  # the corrective-demonstration recipes' value (docs/reference.md)
    )

    def phases(expert, seed):
        seen = []
        outcome = run_episode(
            env, expert, seed, lambda *_: seen.append(expert.phase), execution_noise(record, seed)
        )
        return seen, outcome

    expert = ScriptedExpert("coffee_cup", replace(Imperfection.none(), cup_grasp_offset=0.012))
    runs = {seed: phases(expert, seed) for seed in range(2000, 2012)}
    retried = [seed for seed, (seen, _) in runs.items() if "cup/retry" in seen]
    successes = sum(outcome["is_success"] for _, outcome in runs.values())
    assert len(retried) >= 3  # the pads still tell the catches, and the expert answers them
    pushing_on = ScriptedExpert("coffee_cup", replace(expert.imperfection, cup_rim_retries=0))
    no_lift, _ = phases(pushing_on, retried[0])
    assert "cup/retry" not in no_lift  # --cup_rim_retries=0: the demonstration pushes on
    assert successes >= 10, [outcome["failure"] for _, outcome in runs.values() if not outcome["is_success"]]


@pytest.mark.slow
def test_supervisor_takes_over_a_stalled_policy_and_hands_back(make_env):
    env = make_env("full_task")
    config = SupervisorConfig(stall_steps=30, reaction_delay=(2, 4))
    supervisor = ScriptedSupervisor("full_task", config, seed=0)
    obs, info = env.reset(seed=2)
    supervisor.reset(seed=2)
    sources = []
    for _ in range(1200):
        frozen_policy = obs["agent_pos"].copy()  # a policy that never moves
        action, human = supervisor.act(obs, info, frozen_policy)
        sources.append(human)
        obs, _, terminated, _, info = env.step(action)
        if terminated:
            break
    assert info["is_success"], info
    assert supervisor.interventions >= 3  # once per subtask: the policy never does anything itself
    assert sources[0] is False and any(sources)  # policy first, then the scripted human
    assert not all(sources[sources.index(True) :])  # ... and control was handed back at least once


def test_supervisor_reacts_to_force_near_the_egg_limit():
    supervisor = ScriptedSupervisor("egg", seed=0)
    wrench = np.zeros(12)
    wrench[[2, 8]] = 8.0  # above the 7 N egg alarm, below the ~12 N break force
    obs = {"agent_pos": np.zeros(7), "wrench": wrench, "environment_state": np.zeros(31)}
    assert supervisor.check(obs, {"subtask": "egg", "stage": 3}, np.zeros(7)) == "force"
    wrench[[2, 8]] = 3.0
    assert supervisor.check(obs, {"subtask": "egg", "stage": 3}, np.zeros(7)) is None
