"""A_ref taken from the reference's chunk for longer than K steps (``BasePlan``, ``--base_chunk_steps``)."""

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
    """A query whose whole chunk (actions and wrench) encodes its own index and step: a_plan[j] = index * 1000 + j."""
    plan = (index * 1000 + np.arange(horizon, dtype=np.float32))[:, None]
    a_plan, w_plan = plan.repeat(DIMS.action, axis=1), plan.repeat(DIMS.wrench, axis=1)
    return ReferenceQuery(
        z_vla=np.full(DIMS.z_vla, index, np.float32),
        proprio=np.zeros(DIMS.proprio, np.float32),
        a_ref=a_plan[:K],
        w_ref=w_plan[:K],
        wrench=np.zeros(DIMS.wrench, np.float32),
        wrench_history=np.zeros((DIMS.history, DIMS.wrench), np.float32),
        a_plan=a_plan,
        w_plan=w_plan,
    )


def origin(chunk: np.ndarray) -> tuple[int, int]:
    """(query index, first step) a chunk was taken from."""
    first = int(chunk[0, 0])
    return first // 1000, first % 1000


def test_the_default_plan_is_each_querys_own_a_ref():
    plan = BasePlan(K, K)
    for i in range(3):
        q = query(i)
        assert plan.apply(q) is q


def test_a_longer_plan_takes_a_ref_and_w_ref_from_one_chunk_k_steps_at_a_time_then_from_a_new_one():
    plan = BasePlan(30, K)
    planned = [plan.apply(query(i)) for i in range(7)]
    assert [origin(q.a_ref) for q in planned] == [(0, 0), (0, 10), (0, 20), (3, 0), (3, 10), (3, 20), (6, 0)]
    assert [origin(q.w_ref) for q in planned] == [origin(q.a_ref) for q in planned]
    assert [int(q.z_vla[0]) for q in planned] == list(range(7))  # the rest of each context is its own query's
    plan.reset()  # a new episode, or the supervisor took over: the next query starts a new plan
    assert origin(plan.apply(query(7)).a_ref) == (7, 0)
    assert origin(plan.apply(query(8)).a_ref) == (7, 10)


def test_plan_errors_name_the_flag():
    with pytest.raises(ValueError, match="--base_chunk_steps=25 must be a positive multiple of K=10"):
        BasePlan(25, K)
    with pytest.raises(ValueError, match="--base_chunk_steps=60: the reference gives a 50-step chunk"):
        BasePlan(60, K).apply(query(0))
    bare = query(0)
    bare.w_plan = None
    with pytest.raises(ValueError, match=r"no whole chunk \(w_plan\)"):
        BasePlan(20, K).apply(bare)
    with pytest.raises(ValueError, match="a_plan has shape"):
        ReferenceQuery(**{**query(0).as_dict(), "a_plan": np.zeros((5, 7))}).validated(DIMS)
    with pytest.raises(ValueError, match="w_plan has shape"):
        ReferenceQuery(**{**query(0).as_dict(), "w_plan": np.zeros((50, 7))}).validated(DIMS)
    checked = query(0).validated(DIMS)  # validated keeps the whole chunk
    assert checked.a_plan.shape == (50, DIMS.action) and checked.w_plan.shape == (50, DIMS.wrench)


class WindowedEnv:
    """Six chunks per episode; the refiner's window is open for chunk 2 only; the supervisor takes the chunks in
    ``human_chunks``. Records what it executed."""

    stage = "latch_lock"
    training_episodes = 0
    chunks_per_episode = 6

    def __init__(self, human_chunks=()):
        self.human_chunks = set(human_chunks)

    def reset(self, seed=None):
        self.index, self.executed = 0, []
        return {"chunk": 0}

    def in_window(self, obs):
        return obs["chunk"] == 2

    def stage_index(self, obs):
        return 2 if obs["chunk"] == 2 else 0

    def execute(self, chunk, *, allow_intervention=True):
        self.executed.append(np.asarray(chunk))
        human = np.full(K, float(allow_intervention and self.index in self.human_chunks))
        self.index += 1
        end = self.index >= self.chunks_per_episode
        outcome = ChunkOutcome(np.asarray(chunk, np.float32), human, np.zeros(K), False, end, False)
        return {"chunk": self.index}, outcome

    def close(self):
        pass


class CountingReference:
    def reset(self):
        self.calls = 0

    def query(self, obs):
        self.calls += 1
        return query(obs["chunk"])


def make_runner(env, path):
    refiner = RefinerConfig(dims=DIMS, hidden_dim=16, actor_layers=1, critic_layers=1, group_embed_dim=8)
    return OnlineRunner(
        env,
        CountingReference(),
        refiner,
        LearnerConfig(batch_size=4),
        ScheduleConfig(warmup_chunks=1, warmup_updates=1, total_chunks=1),
        path,
        progress=False,
        base_chunk_steps=30,
    )


def test_the_runner_takes_a_ref_from_the_plan_inside_and_outside_the_window(tmp_path):
    env = WindowedEnv()
    runner = make_runner(env, tmp_path / "run")
    runner.run_episode("warmup", use_actor=False)
    assert [origin(c) for c in env.executed] == [(0, 0), (0, 10), (0, 20), (3, 0), (3, 10), (3, 20)]
    # every chunk was queried (the estimator routes on each), and the time-limit cut's bootstrap context
    assert runner.reference.calls == 7
    rows = runner.replay.rows(np.arange(len(runner.replay)))
    assert len(rows["a_ref"]) == 1  # only the window's chunk is stored
    # its context and its bootstrap context hold the plan's A_ref / W_ref, the rest of their own query
    assert origin(rows["a_ref"][0]) == origin(rows["w_ref"][0]) == (0, 20) and rows["z_vla"][0, 0] == 2
    assert origin(rows["next_a_ref"][0]) == origin(rows["next_w_ref"][0]) == (3, 0)
    # the refiner refines the same A_ref: the actor is asked with the planned context
    asked = []
    act = runner._act
    runner._act = lambda q, use_actor, explore: (
        (use_actor and asked.append(origin(q.a_ref))) or act(q, use_actor, explore)
    )
    runner.run_episode("online", use_actor=True)
    assert asked == [(0, 20)]


def test_a_takeover_ends_the_plan(tmp_path):
    env = WindowedEnv(human_chunks={1})
    runner = make_runner(env, tmp_path / "run")
    runner.run_episode("warmup", use_actor=False)
    # chunk 1 was the supervisor's: the query after it starts a new plan from where the arm now is
    assert [origin(c) for c in env.executed] == [(0, 0), (0, 10), (2, 0), (2, 10), (2, 20), (5, 0)]
