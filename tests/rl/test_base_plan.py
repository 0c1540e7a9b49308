"""The base route running the reference's chunk for longer than K steps (``BasePlan``, ``--base_chunk_steps``)."""

import numpy as np
import pytest

from lerobot_torl.rl.config import ContextDims, LearnerConfig, RefinerConfig, ScheduleConfig
from lerobot_torl.rl.online.protocol import ChunkOutcome
from lerobot_torl.rl.online.runner import OnlineRunner
from lerobot_torl.rl.reference import BasePlan
from lerobot_torl.rl.refiner.context import ReferenceQuery

DIMS = ContextDims(z_vla=8)
K = DIMS.chunk


def query(index: int, horizon: int = 50) -> ReferenceQuery:
    """A query whose whole chunk encodes its own index and step: a_plan[j] = index * 1000 + j."""
    plan = (index * 1000 + np.arange(horizon, dtype=np.float32))[:, None].repeat(DIMS.action, axis=1)
    return ReferenceQuery(
        z_vla=np.zeros(DIMS.z_vla, np.float32),
        proprio=np.zeros(DIMS.proprio, np.float32),
        a_ref=plan[:K],
        w_ref=np.zeros((K, DIMS.wrench), np.float32),
        wrench=np.zeros(DIMS.wrench, np.float32),
        wrench_history=np.zeros((DIMS.history, DIMS.wrench), np.float32),
        a_plan=plan,
    )


def origin(chunk: np.ndarray) -> tuple[int, int]:
    """(query index, first step) a chunk was taken from."""
    first = int(chunk[0, 0])
    return first // 1000, first % 1000


def test_the_default_plan_is_each_querys_a_ref():
    plan = BasePlan(K, K)
    for i in range(3):
        assert origin(plan.next_chunk(query(i))) == (i, 0)


def test_a_longer_plan_runs_one_chunk_k_steps_at_a_time_then_takes_a_new_one():
    plan = BasePlan(30, K)
    got = [origin(plan.next_chunk(query(i))) for i in range(7)]
    assert got == [(0, 0), (0, 10), (0, 20), (3, 0), (3, 10), (3, 20), (6, 0)]
    plan.reset()  # e.g. a refiner chunk ran: the next base chunk starts from the query at hand
    assert origin(plan.next_chunk(query(7))) == (7, 0)
    assert origin(plan.next_chunk(query(8))) == (7, 10)


def test_plan_errors_name_the_flag():
    with pytest.raises(ValueError, match="--base_chunk_steps=25 must be a positive multiple of K=10"):
        BasePlan(25, K)
    with pytest.raises(ValueError, match="--base_chunk_steps=60: the reference gives a 50-step chunk"):
        BasePlan(60, K).next_chunk(query(0))
    bare = query(0)
    bare.a_plan = None
    with pytest.raises(ValueError, match="no whole chunk"):
        BasePlan(20, K).next_chunk(bare)
    with pytest.raises(ValueError, match="a_plan has shape"):
        ReferenceQuery(**{**query(0).as_dict(), "a_plan": np.zeros((5, 7))}).validated(DIMS)
    assert query(0).validated(DIMS).a_plan.shape == (50, DIMS.action)  # validated keeps the whole chunk


class WindowedEnv:
    """Six chunks per episode; the refiner's window is open for chunk 2 only. Records what it executed."""

    stage = "latch_lock"
    training_episodes = 0
    chunks_per_episode = 6

    def reset(self, seed=None):
        self.index, self.executed = 0, []
        return {"chunk": 0}

    def in_window(self, obs):
        return obs["chunk"] == 2

    def stage_index(self, obs):
        return 2 if obs["chunk"] == 2 else 0

    def execute(self, chunk, *, allow_intervention=True):
        self.executed.append(np.asarray(chunk))
        self.index += 1
        end = self.index >= self.chunks_per_episode
        outcome = ChunkOutcome(np.asarray(chunk, np.float32), np.zeros(K), np.zeros(K), False, end, False)
        return {"chunk": self.index}, outcome

    def close(self):
        pass


class CountingReference:
    def reset(self):
        self.calls = 0

    def query(self, obs):
        self.calls += 1
        return query(obs["chunk"])


def test_the_runner_executes_the_base_plan_outside_the_window_and_a_fresh_chunk_inside(tmp_path):
    env = WindowedEnv()
    refiner = RefinerConfig(dims=DIMS, hidden_dim=16, actor_layers=1, critic_layers=1, group_embed_dim=8)
    runner = OnlineRunner(
        env,
        CountingReference(),
        refiner,
        LearnerConfig(batch_size=4),
        ScheduleConfig(warmup_chunks=1, warmup_updates=1, total_chunks=1),
        tmp_path / "run",
        progress=False,
        base_chunk_steps=30,
    )
    # collecting (warmup): inside the window the query's own A_ref runs and ends the base's plan
    runner.run_episode("warmup", use_actor=False)
    assert [origin(c) for c in env.executed] == [(0, 0), (0, 10), (2, 0), (3, 0), (3, 10), (3, 20)]
    assert len(runner.replay) == 1  # only the window's chunk is stored
    # every chunk was queried (the estimator routes on each), and the time-limit cut's bootstrap context
    assert runner.reference.calls == 7
    # the reference's own trials have no refiner: the base's plan runs through the window
    runner.run_episode("eval_reference", use_actor=False, allow_intervention=False, store=False)
    assert [origin(c) for c in env.executed] == [(0, 0), (0, 10), (0, 20), (3, 0), (3, 10), (3, 20)]
