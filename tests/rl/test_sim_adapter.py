"""The online loop's adapters on the real MuJoCo sim twin with its scripted supervisor."""

import numpy as np

from lerobot_torl.data.schema import DEFAULT_STAGE_LABELS

from lerobot_torl.rl.config import ContextDims, LearnerConfig, RefinerConfig, ScheduleConfig
from lerobot_torl.rl.online import OnlineRunner
from lerobot_torl.rl.sim_adapter import LatchboxChunkEnv, ScriptedChunkReference

DIMS = ContextDims(z_vla=16)


def test_supervisor_takes_over_a_wild_chunk_and_labels_the_steps():
    env = LatchboxChunkEnv(dims=DIMS, seed=0)
    obs = env.reset(seed=3)
    target = np.asarray(obs["agent_pos"], np.float32).copy()
    target[0] += 0.8  # a base-joint jump beyond the operator's 0.6 rad tolerance
    wild = np.repeat(target[None], DIMS.chunk, axis=0)
    obs, outcome = env.execute(wild)
    assert outcome.is_human.shape == (DIMS.chunk,) and outcome.executed.shape == (DIMS.chunk, 7)
    # the operator reacts after a delay (2-6 steps), then every later step is theirs
    first = int(np.argmax(outcome.is_human))
    assert outcome.is_human[0] == 0.0 and outcome.is_human[first:].all() and 1 <= first <= 8
    assert not np.allclose(outcome.executed[-1], wild[-1])
    assert obs["wrench_history"].shape == (DIMS.history, 12)
    _, autonomous = env.execute(wild, allow_intervention=False)
    assert not autonomous.is_human.any()
    env.close()


def test_online_runner_on_the_sim_twin_stores_from_the_contact_window(tmp_path):
    env = LatchboxChunkEnv(dims=DIMS, seed=0)
    reference = ScriptedChunkReference("latch", DIMS, seed=0)
    refiner = RefinerConfig(dims=DIMS, hidden_dim=32, actor_layers=2, critic_layers=2, group_embed_dim=16)
    schedule = ScheduleConfig(warmup_chunks=10, warmup_updates=10, snapshot_every=5, checkpoint_every=50, total_chunks=5)
    runner = OnlineRunner(env, reference, refiner, LearnerConfig(batch_size=16), schedule, tmp_path / "run", progress=False, wait_for_learner=True)
    runner.train()
    assert runner.online_chunks() >= 5 and runner.learner.step_count == 10 + 5 * runner.online_chunks()
    stored = sum(len(rows) for rows in runner.replay.episodes().values())
    executed = sum(s.chunks for s in runner.stats if s.episode >= 0)
    assert stored < executed  # the approach before the latch window is executed but not stored
    for rows in runner.replay.episodes().values():
        first = runner.replay.rows(rows[:1])
        assert first["stage"][0] == DEFAULT_STAGE_LABELS.index("latch_lock")  # storing starts inside the window
    env.close()


def test_a_resumed_run_draws_new_training_scenes_and_scored_trials_keep_their_seed(tmp_path):
    env = LatchboxChunkEnv(dims=DIMS, seed=5)
    scenes = [env.reset()["environment_state"].copy() for _ in range(3)]  # object poses, latch angle
    env.reset(seed=10_000)  # an explicitly seeded (scored) trial is not a training scene
    assert env.training_episodes == 3
    later = LatchboxChunkEnv(dims=DIMS, seed=5)
    later.training_episodes = 2
    np.testing.assert_array_equal(later.reset()["environment_state"], scenes[2])
    assert not np.array_equal(scenes[0], scenes[1])
    later.close()

    reference = ScriptedChunkReference("latch", DIMS, seed=0)
    refiner = RefinerConfig(dims=DIMS, hidden_dim=32, actor_layers=2, critic_layers=2, group_embed_dim=16)
    schedule = ScheduleConfig(warmup_chunks=10, warmup_updates=4, snapshot_every=5, checkpoint_every=50, total_chunks=3)
    first = OnlineRunner(env, reference, refiner, LearnerConfig(batch_size=16), schedule, tmp_path / "run", progress=False, wait_for_learner=True)
    first.train()
    trained = sum(s.phase in ("warmup", "online") for s in first.stats)
    assert trained >= 2
    env.training_episodes = 0  # what a fresh process would start from
    resumed = OnlineRunner(env, reference, refiner, LearnerConfig(batch_size=16), schedule, tmp_path / "run", progress=False, resume=True)
    assert env.training_episodes == trained

    import torch

    draws = []  # what a sampling reference would draw from torch's global generator at the start of a trial
    reset = reference.reset
    reference.reset = lambda: (draws.append(float(torch.rand(()))), reset())[1]
    resumed.evaluate(2, use_actor=False)
    first_draws, draws[:] = list(draws), []
    torch.rand(5)  # whatever ran in between
    resumed.evaluate(2, use_actor=False)
    assert draws == first_draws and draws[0] != draws[1]  # reseeded per scored trial, by the trial's seed
    env.close()
