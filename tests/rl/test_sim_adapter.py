"""The online loop's adapters on the real MuJoCo sim twin with its scripted supervisor."""

import numpy as np
import pytest

from lerobot_torl.data.schema import DEFAULT_STAGE_LABELS
from lerobot_torl.rl.config import ContextDims, LearnerConfig, RefinerConfig, ScheduleConfig
from lerobot_torl.rl.online.runner import OnlineRunner
from lerobot_torl.rl.online.sim import LatchboxChunkEnv, ScriptedChunkReference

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


@pytest.mark.slow
def test_online_runner_on_the_sim_twin_stores_from_the_contact_window(tmp_path):
    env = LatchboxChunkEnv(dims=DIMS, seed=0)
    reference = ScriptedChunkReference("latch", DIMS, seed=0)
    refiner = RefinerConfig(dims=DIMS, hidden_dim=32, actor_layers=2, critic_layers=2, group_embed_dim=16)
    schedule = ScheduleConfig(
        warmup_chunks=10, warmup_updates=10, snapshot_every=5, checkpoint_every=50, total_chunks=5
    )
    runner = OnlineRunner(
        env,
        reference,
        refiner,
        LearnerConfig(batch_size=16),
        schedule,
        tmp_path / "run",
        progress=False,
        wait_for_learner=True,
    )
    runner.train()
    assert runner.online_chunks() >= 5 and runner.learner.step_count == 10 + 5 * runner.online_chunks()
    stored = sum(len(rows) for rows in runner.replay.episodes().values())
    executed = sum(s.chunks for s in runner.stats if s.episode >= 0)
    assert stored < executed  # the approach before the latch window is executed but not stored
    for rows in runner.replay.episodes().values():
        first = runner.replay.rows(rows[:1])
        assert first["stage"][0] == DEFAULT_STAGE_LABELS.index(
            "latch_lock"
        )  # storing starts inside the window
    env.close()


@pytest.mark.slow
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
    schedule = ScheduleConfig(
        warmup_chunks=10, warmup_updates=4, snapshot_every=5, checkpoint_every=50, total_chunks=3
    )
    first = OnlineRunner(
        env,
        reference,
        refiner,
        LearnerConfig(batch_size=16),
        schedule,
        tmp_path / "run",
        progress=False,
        wait_for_learner=True,
    )
    first.train()
    trained = sum(s.phase in ("warmup", "online") for s in first.stats)
    assert trained >= 2
    env.training_episodes = 0  # what a fresh process would start from
    resumed = OnlineRunner(
        env,
        reference,
        refiner,
        LearnerConfig(batch_size=16),
        schedule,
        tmp_path / "run",
        progress=False,
        resume=True,
    )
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


def saved_estimator(path, z_vla=16):
    from lerobot_torl.rl.config import EstimatorConfig
    from lerobot_torl.rl.stage.estimator import StageEstimator, save_estimator

    cfg = EstimatorConfig(
        stage_labels=tuple(DEFAULT_STAGE_LABELS),
        d_model=16,
        num_layers=1,
        num_heads=2,
        use_vla_token=False,
        dims=ContextDims(z_vla=z_vla),
    )
    return save_estimator(StageEstimator(cfg), path)


def scripted_predictions(router, sequence):
    """Replace the estimator's output by (label, confidence) per query, in order; the real gate still decides."""
    calls = iter(sequence)

    def predict(*_):
        label, confidence = next(calls)
        return np.array([DEFAULT_STAGE_LABELS.index(label)]), np.array([confidence])

    router.model.predict = predict


def test_torl_online_on_the_twin_routes_by_the_estimator_and_gate(tmp_path):
    import pytest

    from lerobot_torl.rl.online.cli import LatchboxEnvConfig
    from lerobot_torl.rl.stage.routing import EstimatorRoutedReference

    with pytest.raises(ValueError, match="--env.estimator_path=.*--env.routing=ground_truth"):
        LatchboxEnvConfig(task="latch").build("latch_lock")  # neither: no silent ground-truth routing
    estimator = saved_estimator(tmp_path / "estimator")
    env, reference, dims = LatchboxEnvConfig(task="latch", estimator_path=str(estimator), z_vla_dim=16).build(
        "latch_lock"
    )
    assert isinstance(reference, EstimatorRoutedReference) and env.routing == "estimator"
    # confident latch_lock from the first query (accepted at the second), unsure from the 7th on
    scripted_predictions(reference.router, [("latch_lock", 0.95)] * 6 + [("latch_lock", 0.3)] * 100)
    refiner = RefinerConfig(dims=dims, hidden_dim=32, actor_layers=2, critic_layers=2, group_embed_dim=16)
    schedule = ScheduleConfig(
        warmup_chunks=10, warmup_updates=4, snapshot_every=5, checkpoint_every=50, total_chunks=3
    )
    runner = OnlineRunner(
        env, reference, refiner, LearnerConfig(batch_size=16), schedule, tmp_path / "run", progress=False
    )
    stats = runner.run_episode("warmup", use_actor=False, allow_intervention=False)
    assert stats.chunks > 8
    rows = runner.replay.rows(np.arange(len(runner.replay)))
    # queries 1-6 are the refiner's (the 7th is the first unsure one: the route holds), the 8th falls back to base
    assert len(rows["stage"]) == 6 and rows["segment_end"].tolist() == [0] * 5 + [1]
    # the stored stage is the twin's ground truth: the estimator routed chunks the true window does not hold
    assert rows["stage"][0] == DEFAULT_STAGE_LABELS.index("base")

    # torl-online's scored trials route the same way: an estimator that never names the stage keeps the refiner out
    scripted_predictions(reference.router, [("base", 0.99)] * 1000)
    routed = []
    act = runner._act
    runner._act = lambda query, use_actor, explore: routed.append(use_actor) or act(query, use_actor, explore)
    runner.evaluate(1, use_actor=True)
    assert routed and not any(routed)
    env.close()


def test_online_twin_takes_lerobot_evals_twin_fields_and_honours_them():
    """--env.type=torl_latchbox means the same twin settings in torl-online and lerobot-eval: one set of fields
    (envs.twin_config.LatchBoxTwinFields), same names and defaults, and the online twin builds with them."""
    import dataclasses

    import pytest

    from lerobot_torl.envs.configuration_latchbox import TorlLatchBoxEnv
    from lerobot_torl.envs.twin_config import LatchBoxTwinFields
    from lerobot_torl.rl.online.cli import LatchboxEnvConfig

    shared = {f.name: f.default for f in dataclasses.fields(LatchBoxTwinFields)}
    for cls in (LatchboxEnvConfig, TorlLatchBoxEnv):
        assert {f.name: f.default for f in dataclasses.fields(cls) if f.name in shared} == shared, cls
    assert "image_height" not in {f.name for f in dataclasses.fields(LatchboxEnvConfig)}
    env, _, _ = LatchboxEnvConfig(
        task="latch", routing="ground_truth", episode_length=12, randomize=False, sensor_realism=False
    ).build("latch_lock", seed=5)
    assert env.max_steps == 12 and env._seed == 5
    assert not env.env.task_logic.randomization.enabled and not env.env.physics.stream.realism.enabled
    env.close()
    with pytest.raises(ValueError, match="--env.task=coffee_cup has no latch_lock stage"):
        LatchboxEnvConfig(routing="ground_truth").build("latch_lock")  # lerobot-eval's default task
