"""The online loop on the built-in toy task (numpy): schedule counts, checkpoints, resume, non-stalling."""

import csv
import threading

import numpy as np
import pytest

from lerobot_torl.rl.config import ContextDims, LearnerConfig, RefinerConfig, ScheduleConfig
from lerobot_torl.rl.online import OnlineRunner
from lerobot_torl.rl.replay import ChunkReplay
from lerobot_torl.rl.toy_env import ToyLatchEnv, ToyReference

DIMS = ContextDims(z_vla=8)


def make_runner(out, schedule, **kw):
    env = ToyLatchEnv(DIMS, seed=0)
    refiner = RefinerConfig(dims=DIMS, hidden_dim=32, actor_layers=2, critic_layers=2, group_embed_dim=16)
    return OnlineRunner(env, ToyReference(env), refiner, LearnerConfig(batch_size=32), schedule, out, progress=False, **kw)


SCHEDULE = ScheduleConfig(warmup_chunks=20, warmup_updates=30, snapshot_every=10, checkpoint_every=40, total_chunks=24)


def test_schedule_counts_snapshots_and_checkpoints(tmp_path):
    runner = make_runner(tmp_path / "run", SCHEDULE, wait_for_learner=True)
    runner.train()
    online, warm = runner.online_chunks(), runner.warmup_chunks()
    assert warm >= 20 and online >= 24
    # UTD 5 on online chunks, after the warmup updates
    assert runner.learner.step_count == 30 + 5 * online
    assert runner.learner.critic_updates == runner.learner.step_count
    assert runner.learner.actor_updates == runner.learner.step_count // 2
    versions = runner.replay.column("actor_version")
    assert (versions[:warm] == -1).all()
    online_versions = versions[versions >= 0]
    # the collector only ever acts with published snapshots: the warmup end or a multiple of snapshot_every
    assert set(np.unique(online_versions)) <= {30} | set(range(0, 10_000, 10))
    steps = sorted(int(p.name) for p in (tmp_path / "run" / "checkpoints").iterdir())
    assert steps[:-1] == list(range(40, runner.learner.step_count + 1, 40))[: len(steps) - 1]
    assert steps[-1] == runner.learner.step_count
    with open(tmp_path / "run" / "episodes.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["phase"] for r in rows} == {"warmup", "online"}
    for r in rows:  # the toy fails only by an unsafe press; a success or a timeout names no failure
        assert r["failure"] in ("", "unsafe_press") and (r["success"] == "False" or r["failure"] == "")
    assert sum(int(r["chunks"]) for r in rows) == len(runner.replay)  # the toy has no window: every chunk is stored
    assert len(ChunkReplay.load(tmp_path / "run" / "replay")) == len(runner.replay)
    result = runner.evaluate(3, use_actor=True)
    assert result["trials"] == 3 and len(runner.replay) == online + warm  # evaluation stores nothing


def test_resume_continues_from_checkpoint_and_replay(tmp_path):
    first = make_runner(tmp_path / "run", SCHEDULE, wait_for_learner=True)
    first.train()
    chunks, steps = len(first.replay), first.learner.step_count
    with pytest.raises(FileExistsError, match="resume"):
        make_runner(tmp_path / "run", SCHEDULE)
    # An episode log written before the failure column existed is read and upgraded, not misaligned.
    log = tmp_path / "run" / "episodes.csv"
    with log.open() as fh:
        old_rows = [{k: v for k, v in r.items() if k != "failure"} for r in csv.DictReader(fh)]
    with log.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(old_rows[0]))
        writer.writeheader()
        writer.writerows(old_rows)
    longer = ScheduleConfig(**{**SCHEDULE.__dict__, "total_chunks": 48})
    second = make_runner(tmp_path / "run", longer, resume=True, wait_for_learner=True)
    assert second.learner.step_count == steps and len(second.replay) == chunks
    second.train()  # warmup is not repeated
    with log.open() as fh:
        rows = list(csv.DictReader(fh))
    assert "failure" in rows[0] and len(rows) == len(second.stats) > len(old_rows)
    assert [r["episode"] for r in rows[: len(old_rows)]] == [r["episode"] for r in old_rows]
    assert second.warmup_chunks() == first.warmup_chunks()
    assert second.learner.step_count == 30 + 5 * second.online_chunks()
    assert second.online_chunks() >= 48


def test_slow_learner_never_stalls_collection(tmp_path):
    release = threading.Event()
    learner_steps_when_collection_done = []
    runner = None

    def blocked_learner():
        if runner is not None and runner.learner.step_count > SCHEDULE.warmup_updates:
            release.wait()

    runner = make_runner(tmp_path / "run", SCHEDULE, learner_step_hook=blocked_learner)
    env_execute = runner.env.execute

    def execute(chunk, allow_intervention=True):
        out = env_execute(chunk, allow_intervention=allow_intervention)
        if runner.online_chunks() + 1 >= SCHEDULE.total_chunks and not release.is_set():
            learner_steps_when_collection_done.append(runner.learner.step_count)
            release.set()
        return out

    runner.env.execute = execute
    runner.train()
    # the whole online budget was collected while the learner was stuck after its first online update
    assert learner_steps_when_collection_done and learner_steps_when_collection_done[0] <= SCHEDULE.warmup_updates + 1
    assert runner.learner.step_count == 30 + 5 * runner.online_chunks()


def test_a_window_that_never_opens_fails_loudly(tmp_path):
    runner = make_runner(tmp_path / "run", SCHEDULE, max_idle_episodes=3)
    runner.env.in_window = lambda obs: False
    with pytest.raises(RuntimeError, match="never entered the latch_lock window"):
        runner.train()
    assert len(runner.stats) == 3
