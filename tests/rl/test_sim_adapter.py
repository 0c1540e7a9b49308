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
