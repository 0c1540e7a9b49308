"""The online loop on the built-in toy task (numpy): schedule counts, checkpoints, resume, non-stalling."""

import csv
import threading

import numpy as np
import pytest

from lerobot_torl.rl.config import ContextDims, LearnerConfig, RefinerConfig, ScheduleConfig
from lerobot_torl.rl.online.runner import OnlineRunner
from lerobot_torl.rl.online.toy import ToyLatchEnv, ToyReference
from lerobot_torl.rl.refiner.replay import ChunkReplay

DIMS = ContextDims(z_vla=8)


def make_runner(out, schedule, **kw):
    env = ToyLatchEnv(DIMS, seed=0)
    refiner = RefinerConfig(dims=DIMS, hidden_dim=32, actor_layers=2, critic_layers=2, group_embed_dim=16)
    return OnlineRunner(
        env, ToyReference(env), refiner, LearnerConfig(batch_size=32), schedule, out, progress=False, **kw
    )


SCHEDULE = ScheduleConfig(
    warmup_chunks=20, warmup_updates=30, snapshot_every=10, checkpoint_every=40, total_chunks=24
)


def test_schedule_counts_snapshots_and_checkpoints(tmp_path):
    runner = make_runner(tmp_path / "run", SCHEDULE, wait_for_learner=True)
    runner.train()
    online, warm = runner.online_chunks(), runner.warmup_chunks()
    assert warm >= 20 and online >= 24
    # UTD 5 on online chunks, after the warmup updates
    assert runner.learner.step_count == 30 + 5 * online
    utd = runner.utd_report()  # waiting for the learner keeps the ratio exact while collecting
    assert utd["utd_ratio_during_collection"] == utd["utd_ratio_overall"] == 5.0
    assert utd["updates_after_collection"] == 0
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
    assert sum(int(r["chunks"]) for r in rows) == len(
        runner.replay
    )  # the toy has no window: every chunk is stored
    assert len(ChunkReplay.load(tmp_path / "run" / "replay")) == len(runner.replay)
    result = runner.evaluate(3, use_actor=True)
    assert result["trials"] == 3 and len(runner.replay) == online + warm  # evaluation stores nothing


def test_resume_continues_from_checkpoint_and_replay(tmp_path, capsys):
    first = make_runner(tmp_path / "run", SCHEDULE, wait_for_learner=True)
    first.train()
    chunks, steps = len(first.replay), first.learner.step_count
    with pytest.raises(FileExistsError, match="resume"):
        make_runner(tmp_path / "run", SCHEDULE)
    log = tmp_path / "run" / "episodes.csv"
    with log.open() as fh:
        old_rows = list(csv.DictReader(fh))
    longer = ScheduleConfig(**{**SCHEDULE.__dict__, "total_chunks": 48})
    capsys.readouterr()
    second = make_runner(tmp_path / "run", longer, resume=True, wait_for_learner=True)
    assert second.learner.step_count == steps and len(second.replay) == chunks
    # What was resumed is on stdout (LeRobot silences INFO logging), even with the progress bars off.
    resumed = capsys.readouterr().out
    assert (
        f"learner step {steps}, {chunks} chunks in replay ({first.warmup_chunks()} warmup, {first.online_chunks()} online), "
        f"{len(old_rows)} episodes logged" in resumed
    ), resumed
    assert str(first.last_checkpoint()) in resumed
    second.train()  # warmup is not repeated
    with log.open() as fh:
        rows = list(csv.DictReader(fh))
    assert "failure" in rows[0] and len(rows) == len(second.stats) > len(old_rows)
    assert [r["episode"] for r in rows[: len(old_rows)]] == [r["episode"] for r in old_rows]
    assert second.warmup_chunks() == first.warmup_chunks()
    assert second.learner.step_count == 30 + 5 * second.online_chunks()
    assert second.online_chunks() >= 48


def test_an_episode_log_with_other_columns_is_an_error_naming_the_file(tmp_path):
    from lerobot_torl.rl.online.episode_log import EPISODE_COLUMNS, read_episode_log

    log = tmp_path / "episodes.csv"
    log.write_text(",".join(c for c in EPISODE_COLUMNS if c != "failure") + "\n")
    with pytest.raises(ValueError, match=f"{log}: columns .* expected .*'failure'"):
        read_episode_log(tmp_path)


def test_quarter_statistics_compare_the_first_and_last_quarter_of_online_episodes():
    from lerobot_torl.rl.online.episode_log import EpisodeStats, quarter_statistics

    def episode(i, phase, steps, human, takeovers, success):
        return EpisodeStats(
            i, phase, 0, 0, 1, steps, human, human / steps, takeovers, takeovers == 0, success, 1.0
        )

    log = [episode(0, "warmup", 100, 100, 1, True)]  # not online: left out
    log += [episode(1, "online", 100, 60, 2, False), episode(2, "online", 300, 60, 1, True)]
    log += [episode(i, "online", 100, 50, 1, False) for i in range(3, 7)]
    log += [episode(7, "online", 200, 0, 0, True), episode(8, "online", 200, 20, 1, True)]
    quarters = quarter_statistics(log)
    assert quarters["episodes"] == 8
    first, last = quarters["first_quarter"], quarters["last_quarter"]
    assert first["episodes"] == last["episodes"] == 2
    assert first["human_step_ratio"] == 120 / 400  # pooled over steps, not the mean of 0.6 and 0.2
    assert last["human_step_ratio"] == 20 / 400
    assert (first["interventions_per_episode"], last["interventions_per_episode"]) == (1.5, 0.5)
    assert (first["success_rate"], last["success_rate"]) == (0.5, 1.0)
    assert (first["intervention_free_episodes"], last["intervention_free_episodes"]) == (0.0, 0.5)
    assert quarter_statistics(log[:1]) is None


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
    assert (
        learner_steps_when_collection_done
        and learner_steps_when_collection_done[0] <= SCHEDULE.warmup_updates + 1
    )
    assert runner.learner.step_count == 30 + 5 * runner.online_chunks()
    # the summary says so: almost none of the configured UTD was kept while collecting, the rest ran after
    utd = runner.utd_report()
    assert utd["utd_ratio_overall"] == 5.0 and utd["utd_ratio_during_collection"] < 1.0
    assert utd["updates_after_collection"] > 4 * runner.online_chunks()
    assert utd["mean_snapshot_lag"] >= 0


def test_a_window_that_never_opens_fails_loudly(tmp_path):
    runner = make_runner(tmp_path / "run", SCHEDULE, max_idle_episodes=3)
    runner.env.in_window = lambda obs: False
    with pytest.raises(RuntimeError, match="never entered the latch_lock window"):
        runner.train()
    assert len(runner.stats) == 3


class WindowedEnv:
    """Six chunks, truncated after the last; the refiner's window is open on the chunks flagged in
    ``window``; the human controls the chunks flagged in ``human``. Records every chunk it was given."""

    stage = "latch_lock"
    training_episodes = 0

    def __init__(self, window, human):
        self.window, self.human = window, human

    def reset(self, seed=None):
        self.t, self.given = 0, []
        return {"t": 0}

    def in_window(self, obs):
        return self.window[obs["t"]]

    def stage_index(self, obs):
        return 0

    def execute(self, chunk, *, allow_intervention=True):
        from lerobot_torl.rl.online.protocol import ChunkOutcome

        t, k = self.t, DIMS.chunk
        self.t += 1
        self.given.append(np.asarray(chunk, np.float32))
        human = np.full(k, float(self.human[t] and allow_intervention))
        return {"t": self.t}, ChunkOutcome(
            np.asarray(chunk, np.float32), human, np.zeros(k), False, self.t >= len(self.window), False
        )

    def close(self):
        pass


class CountingReference:
    """A reference whose query at chunk t has proprio t (and A_ref t), so rows name the chunk they came from."""

    def reset(self):
        pass

    def query(self, obs):
        from lerobot_torl.rl.refiner.context import ReferenceQuery

        t, d = float(obs["t"]), DIMS
        return ReferenceQuery(
            np.zeros(d.z_vla),
            np.full(d.proprio, t),
            np.full((d.chunk, d.action), t),
            np.zeros((d.chunk, d.wrench)),
            np.zeros(d.wrench),
            np.zeros((d.history, d.wrench)),
        )


@pytest.mark.parametrize("phase", ["warmup", "online"])
def test_only_chunks_inside_the_window_are_stored_and_a_window_exit_ends_a_segment(tmp_path, phase):
    window = [False, True, True, False, True, False]
    human = [False, False, False, False, True, False]  # the human holds the re-entered window's only chunk
    env = WindowedEnv(window, human)
    refiner = RefinerConfig(dims=DIMS, hidden_dim=32, actor_layers=2, critic_layers=2, group_embed_dim=16)
    runner = OnlineRunner(
        env,
        CountingReference(),
        refiner,
        LearnerConfig(batch_size=8),
        SCHEDULE,
        tmp_path / "run",
        progress=False,
    )
    stats = runner.run_episode(phase, use_actor=phase == "online")
    rows = runner.replay.rows(np.arange(len(runner.replay)))
    assert stats.chunks == 6 and rows["proprio"][:, 0].tolist() == [
        1.0,
        2.0,
        4.0,
    ]  # the in-window chunks only
    for t in (0, 3, 5):  # outside the window the reference chunk was executed
        np.testing.assert_array_equal(env.given[t], np.full((DIMS.chunk, DIMS.action), float(t)))
    assert rows["segment_end"].tolist() == [0, 1, 1]
    # a window exit bootstraps onto the first context past the window, undiscounted by a terminal flag
    assert rows["next_proprio"][:, 0].tolist() == [2.0, 3.0, 5.0]
    assert not rows["done"].any() and np.allclose(rows["discount"], 0.99**DIMS.chunk)
    # row 1 is policy and row 2 human-dominated, but chunk 3 came between them: no boundary across the gap
    assert rows["intervention_dominated"].tolist() == [False, False, True] and not rows["boundary"].any()
    assert runner.replay.num_sampleable == 3  # the episode ended outside the window and is closed
    versions = rows["actor_version"]
    assert (versions >= 0).all() if phase == "online" else (versions == -1).all()
    assert runner.online_chunks() == (3 if phase == "online" else 0)
    loaded = ChunkReplay.load(tmp_path / "run" / "replay")
    assert loaded.column("segment_end").tolist() == [0, 1, 1] and not loaded.labels().boundary.any()
