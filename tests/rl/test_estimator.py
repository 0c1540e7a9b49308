import numpy as np
import torch

from lerobot_torl.rl.config import ContextDims, EstimatorConfig
from lerobot_torl.rl.stage.estimator import (
    OnlineStageRouter,
    StageEstimator,
    StageSamples,
    evaluate_estimator,
    load_estimator,
    make_windows,
    save_estimator,
    split_episodes,
    train_estimator,
)
from lerobot_torl.rl.stage.gate import RouteGate, default_route_map

DIMS = ContextDims(z_vla=8)
LABELS = ("base", "cup_insert", "latch_lock")


def synthetic_stages(rng, episodes=24, chunks=15):
    """Stages in order base -> cup_insert -> latch_lock; proprio drifts with stage, wrench jumps in contact."""
    stage = np.concatenate([np.repeat([0, 1, 2], [5, 5, 5]) for _ in range(episodes)])
    ep = np.repeat(np.arange(episodes), chunks)
    proprio = rng.normal(0, 0.3, (len(stage), 7)) + stage[:, None] * 1.0
    wrench = rng.normal(0, 0.3, (len(stage), 12)) + (stage == 2)[:, None] * 2.0
    history = wrench[:, None, :] + rng.normal(0, 0.3, (len(stage), 10, 12))
    z = rng.normal(0, 1.0, (len(stage), 8)) + stage[:, None] * 0.5
    return StageSamples(proprio, wrench, history, z, stage, ep)


def test_windows_are_causal_and_padded_per_episode(rng):
    s = synthetic_stages(rng, episodes=2, chunks=15)
    w = make_windows(s, window=8)
    assert w["proprio"].shape == (30, 8, 7)
    assert w["pad"][15].tolist() == [True] * 7 + [False]  # first chunk of episode 1: nothing before it
    np.testing.assert_array_equal(w["proprio"][15, -1], s.proprio[15])
    assert not w["pad"][29].any()
    np.testing.assert_array_equal(w["proprio"][29, 0], s.proprio[22])


def test_estimator_learns_stages_and_reports_per_stage_accuracy(tmp_path, rng):
    torch.manual_seed(0)
    s = synthetic_stages(rng)
    train, held = split_episodes(s.episode, 0.25, seed=0)
    assert not set(s.episode[train]) & set(s.episode[held])
    model = StageEstimator(EstimatorConfig(stage_labels=LABELS, dims=DIMS, d_model=32))
    losses = train_estimator(model, s.select(train), epochs=15, batch_size=64)
    assert losses[-1] < losses[0]
    metrics = evaluate_estimator(model, s.select(held))
    confusion = np.array(metrics["confusion"])
    assert confusion.sum() == held.sum() and confusion.shape == (3, 3)
    assert metrics["accuracy"] > 0.9
    assert set(metrics["per_stage_accuracy"]) == set(LABELS)
    save_estimator(model, tmp_path / "est", metrics)
    restored = load_estimator(tmp_path / "est")
    assert evaluate_estimator(restored, s.select(held))["confusion"] == metrics["confusion"]


def test_online_router_gates_predictions(rng):
    torch.manual_seed(0)
    s = synthetic_stages(rng)
    model = StageEstimator(EstimatorConfig(stage_labels=LABELS, dims=DIMS, d_model=32))
    train_estimator(model, s, epochs=15, batch_size=64)
    router = OnlineStageRouter(model, RouteGate(default_route_map(LABELS, ("latch_lock",))))
    routes = [router.route(s.proprio[i], s.wrench[i], s.wrench_history[i], s.z_vla[i])[0] for i in range(15)]
    assert routes[:6] == ["base"] * 6  # cup_insert is not refined here -> base
    assert routes[-1] == "latch_lock"
    assert routes[10] == "base"  # first latch chunk cannot be accepted yet (needs two)


def test_torl_stage_builds_the_z_vla_stream_from_the_reference(small_reference, synthetic_dataset, tmp_path):
    """torl-stage features: one reference query per chunk on the dataset frame that starts it. Row 5 (episode 1,
    frame 20) is recomputed from the frame's known content through the sim-side query, which shares no
    dataset decoding with the tool, so a wrong frame, camera or task would show."""
    import json

    from safetensors.numpy import load_file

    from lerobot_torl.data import schema
    from lerobot_torl.rl.reference import TorlReferenceSide
    from lerobot_torl.rl.stage import cli as stage_cli
    from tests.helpers.torl_testing import expected_image, expected_state, expected_wrench

    policy_dir, tok_dir, width = small_reference
    out = tmp_path / "features.safetensors"
    stage_cli.main(
        [
            "features",
            f"--dataset.root={synthetic_dataset}",
            f"--policy.path={policy_dir}",
            f"--token_encoder_path={tok_dir}",
            f"--features_path={out}",
        ]
    )
    data = load_file(str(out))
    assert data["z_vla"].shape == (6, width)  # 2 episodes x 30 frames, a chunk every K = 10
    assert data["episode"].tolist() == [0, 0, 0, 1, 1, 1] and data["stage"].tolist() == [0, 0, 2] * 2
    side = TorlReferenceSide(
        str(policy_dir), ContextDims(z_vla=width), "flip the latch and press it locked", str(tok_dir)
    )
    obs = {
        "agent_pos": expected_state(1, 20),
        "wrench": expected_wrench(1, 20),
        "wrench_history": data["wrench_history"][5],
        "pixels": {cam: expected_image(i, 1, 20, (16, 20, 3)) for i, cam in enumerate(schema.CAMERAS)},
    }
    np.testing.assert_allclose(data["z_vla"][5], side.query(obs).z_vla, rtol=1e-4, atol=1e-5)
    assert not np.allclose(data["z_vla"][5], data["z_vla"][4])  # the token follows the frame
    # the estimator trains with the stream on, at the width the deployed policy checks against its refiners
    stage_cli.main(
        [
            "train",
            f"--features_path={out}",
            f"--output_dir={tmp_path / 'est'}",
            "--epochs=1",
            "--held_out=0.5",
        ]
    )
    cfg = json.loads((tmp_path / "est" / "config.json").read_text())
    assert cfg["use_vla_token"] and cfg["dims"]["z_vla"] == width
