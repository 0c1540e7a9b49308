"""torl_reference on the `small` backbone: the numerical contracts of paper App. A.3, docs/reference.md."""

from __future__ import annotations

from contextlib import nullcontext
from unittest import mock

import numpy as np
import pytest
import torch

from lerobot_torl.config_errors import ConfigError
from lerobot_torl.data import schema
from tests.helpers.policy_helpers import build_small, training_batch
from tests.helpers.torl_testing import expected_action, expected_state, expected_wrench

LENGTH = 30  # frames per episode of the shared synthetic dataset
FPS = 20
HISTORY_STEP_FRAMES = 4  # 0.2 s spacing at 20 fps


def _episode_frame(index: int) -> tuple[int, int]:
    return index // LENGTH, index % LENGTH


def _wrench_std(meta) -> np.ndarray:
    return np.maximum(np.asarray(meta.stats[schema.WRENCH]["std"], dtype=np.float64).reshape(-1), 1e-6)


def _capture_windows(policy):
    captured = []
    original = policy.wrench_window

    def recording(batch):
        window = original(batch)
        captured.append(window.detach().clone())
        return window

    policy.wrench_window = recording
    return captured


def test_history_reaching_forward_equals_hand_computed_centred_history(
    small_policy_bundle, synthetic_dataset
):
    policy, pre, _, meta = small_policy_bundle
    indices = (0, 7, 29, 45)
    batch = pre(training_batch(synthetic_dataset, policy, indices))
    captured = _capture_windows(policy)
    policy.train()
    policy.forward(batch)
    del policy.wrench_window
    assert len(captured) == 1
    std = _wrench_std(meta)
    for row, index in enumerate(indices):
        episode, frame = _episode_frame(index)
        expected = np.stack(
            [
                (
                    expected_wrench(episode, max(frame - HISTORY_STEP_FRAMES * (9 - j), 0))
                    - expected_wrench(episode, frame)
                )
                / std
                for j in range(10)
            ]
        )
        np.testing.assert_allclose(captured[0][row].numpy(), expected, rtol=1e-5, atol=1e-5)
    # The newest sample is the current wrench itself, so its centred value is exactly zero.
    assert torch.all(captured[0][:, -1] == 0)
    # Frame 7: only t-0.2 s (frame 3) and t lie inside the episode; older samples are clamped and flagged.
    assert (
        torch.all(batch["observation.wrench_history_is_pad"][1, :8])
        and not batch["observation.wrench_history_is_pad"][1, 8:].any()
    )


def test_future_wrench_targets_are_residuals_and_actions_are_deltas(small_policy_bundle, synthetic_dataset):
    policy, pre, _, meta = small_policy_bundle
    indices = (3, 25, 40)
    batch = pre(training_batch(synthetic_dataset, policy, indices))
    target = policy.joint_target(batch)
    horizon = policy.config.chunk_size
    assert target.shape == (3, horizon, policy.config.max_action_dim)
    std = _wrench_std(meta)
    for row, index in enumerate(indices):
        episode, frame = _episode_frame(index)
        residual = np.stack(
            [
                (expected_wrench(episode, min(frame + k, LENGTH - 1)) - expected_wrench(episode, frame)) / std
                for k in range(horizon)
            ]
        )
        np.testing.assert_allclose(target[row, :, 7:19].numpy(), residual, rtol=1e-5, atol=1e-5)
        # dims 0..6: delta chunk a_{t+k} - s_t in action-scale units
        delta = np.stack(
            [
                expected_action(episode, min(frame + k, LENGTH - 1)) - expected_state(episode, frame)
                for k in range(horizon)
            ]
        )
        np.testing.assert_allclose(
            (target[row, :, :7] * policy.action_scale).numpy(), delta, rtol=1e-4, atol=1e-5
        )
        assert torch.all(target[row, :, 19:] == 0)
    # Past the episode end the residual steps are flagged as padding (and masked in the loss).
    assert batch["wrench_future_residual_is_pad"][1].tolist() == [k > LENGTH - 1 - 25 for k in range(horizon)]


def test_delta_round_trip_is_identity(small_policy_bundle, synthetic_dataset):
    policy, pre, _, _ = small_policy_bundle
    batch = pre(training_batch(synthetic_dataset, policy, (5, 33)))
    delta = policy.to_delta(batch["action"], batch["observation.state"])
    normalised, absolute = policy.from_delta(delta, batch["observation.state"])
    torch.testing.assert_close(normalised, batch["action"], rtol=0, atol=1e-5)
    assert not torch.allclose(delta, batch["action"], atol=1e-2)  # deltas are not the absolute chunk


def test_gripper_delta_false_models_the_gripper_as_its_absolute_command(synthetic_dataset):
    """The joints stay deltas from the query state; the gripper channel is the normalised command itself, whatever
    the state, and the round trip gives the chunk back (per_horizon units, where the gripper's is the action's)."""
    policy, pre, _, _ = build_small(synthetic_dataset, delta_scale="per_horizon", gripper_delta=False)
    batch = pre(training_batch(synthetic_dataset, policy, (5, 33)))
    state = batch["observation.state"]
    delta = policy.to_delta(batch["action"], state)
    torch.testing.assert_close(delta[..., 6], batch["action"][..., 6], rtol=0, atol=1e-5)
    moved = state.clone()
    moved[:, :6] += 0.3
    moved[:, 6] -= 0.3
    shifted = policy.to_delta(batch["action"], moved)
    torch.testing.assert_close(shifted[..., 6], delta[..., 6], rtol=0, atol=1e-6)
    # the joints still follow the state
    assert not torch.allclose(shifted[..., :6], delta[..., :6], atol=1e-2)
    normalised, _ = policy.from_delta(delta, state)
    torch.testing.assert_close(normalised, batch["action"], rtol=0, atol=1e-5)
    paper, _, _, _ = build_small(synthetic_dataset, delta_scale="per_horizon")
    assert not torch.allclose(paper.to_delta(batch["action"], state)[..., 6], delta[..., 6], atol=1e-2)


def test_joint_delta_false_models_the_arm_joints_as_their_absolute_commands(synthetic_dataset):
    """The six joints are the normalised commands themselves, whatever the state; the gripper stays a delta."""
    policy, pre, _, _ = build_small(synthetic_dataset, delta_scale="per_horizon", joint_delta=False)
    batch = pre(training_batch(synthetic_dataset, policy, (5, 33)))
    state = batch["observation.state"]
    delta = policy.to_delta(batch["action"], state)
    torch.testing.assert_close(delta[..., :6], batch["action"][..., :6], rtol=0, atol=1e-5)
    moved = state + 0.3
    shifted = policy.to_delta(batch["action"], moved)
    torch.testing.assert_close(shifted[..., :6], delta[..., :6], rtol=0, atol=1e-6)
    assert not torch.allclose(shifted[..., 6], delta[..., 6], atol=1e-2)  # the gripper follows the state
    normalised, _ = policy.from_delta(delta, state)
    torch.testing.assert_close(normalised, batch["action"], rtol=0, atol=1e-5)


def test_per_horizon_delta_scale_divides_step_h_by_its_own_std_and_survives_save_load(
    synthetic_dataset, tmp_path
):
    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

    policy, pre, _, _ = build_small(synthetic_dataset, delta_scale="per_horizon")
    horizon = policy.config.chunk_size
    # hand-computed: every frame of both episodes, the chunk padded past the episode end with its last action
    deltas = np.stack(
        [
            [
                expected_action(episode, min(frame + k, LENGTH - 1))[:7] - expected_state(episode, frame)[:7]
                for k in range(horizon)
            ]
            for episode in range(2)
            for frame in range(LENGTH)
        ]
    )
    floor = 0.01 * policy.action_scale.numpy()[None]
    np.testing.assert_allclose(
        policy.delta_unit.numpy(), np.maximum(deltas.std(axis=0), floor), rtol=1e-4, atol=1e-6
    )
    assert (
        policy.delta_unit[0, 0] < 0.5 * policy.delta_unit[-1, 0]
    )  # near steps get a finer unit than far ones
    batch = pre(training_batch(synthetic_dataset, policy, (5, 33)))
    delta = policy.to_delta(batch["action"], batch["observation.state"])
    normalised, _ = policy.from_delta(delta, batch["observation.state"])
    torch.testing.assert_close(normalised, batch["action"], rtol=0, atol=1e-5)
    policy.save_pretrained(tmp_path / "ckpt")
    loaded = TorlReferencePolicy.from_pretrained(tmp_path / "ckpt")
    torch.testing.assert_close(loaded.delta_unit, policy.delta_unit)


@pytest.mark.parametrize(
    "fusion, injection",
    [("torl", "velocity"), ("torl", "expert_input"), ("ta_vla", "expert_input"), ("forcevla", "velocity")],
)
def test_freshly_built_wrench_path_leaves_the_backbone_exactly_unchanged(
    fusion, injection, synthetic_dataset
):
    """Step 0 is exactly the backbone (zero-init Pi_tac / TA-VLA projection, alpha = 0): with pi0.5 weights, pi0.5."""
    torch.manual_seed(1)
    policy, pre, _, _ = build_small(synthetic_dataset, fusion=fusion, wrench_injection=injection)
    assert policy.config.wrench_injection_effective == injection
    batch = pre(training_batch(synthetic_dataset, policy, (2, 31)))
    policy.eval()
    x = policy.joint_target(batch)
    noise = torch.randn_like(x)
    time = torch.tensor([0.3, 0.8])
    ours = policy.flow_losses(batch, x, noise, time)
    images, img_masks = policy._preprocess_images(batch)
    tokens, masks = batch["observation.language.tokens"], batch["observation.language.attention_mask"]
    backbone = policy.model.forward(
        images, img_masks, tokens, masks, x, noise, time
    )  # LeRobot's PI05Pytorch.forward
    assert torch.equal(ours, backbone)

    sample_noise = torch.randn(2, policy.config.chunk_size, policy.config.max_action_dim)
    query = policy.reference_query(batch, noise=sample_noise)
    pi05_x = policy.model.sample_actions(
        images, img_masks, tokens, masks, noise=sample_noise
    )  # LeRobot's sampler
    assert torch.equal(query.actions, policy.from_delta(pi05_x[..., :7], batch["observation.state"])[0])
    if policy.config.predict_future_wrench_effective:
        assert torch.equal(query.wrench_residual_normalised, pi05_x[..., 7:19])

    # The identity is not vacuous: once the wrench path's last projection is non-zero, loss and sample change.
    with torch.no_grad():
        last = (
            policy.guidance.horizon.out
            if policy.guidance.horizon is not None
            else policy.guidance.bypass.proj
        )
        last.bias.fill_(0.5)
    assert not torch.allclose(policy.flow_losses(batch, x, noise, time), backbone)
    assert not torch.allclose(policy.reference_query(batch, noise=sample_noise).actions, query.actions)


def _velocity_shift_from_guidance(policy, batch, x_t, time, guidance):
    """v(x_s, s; G) - v(x_s, s; 0) through the injection the config names (one denoise step, one prefix pass)."""
    if policy.config.wrench_injection_effective == "velocity":
        return policy._as_velocity(guidance)
    prefix, valid, cache = policy.prefix_features(batch)
    plain = policy.model.denoise_step(prefix_pad_masks=valid, past_key_values=cache, x_t=x_t, timestep=time)
    with policy.model.expert_input_guidance(guidance):
        guided = policy.model.denoise_step(
            prefix_pad_masks=valid, past_key_values=cache, x_t=x_t, timestep=time
        )
    return guided - plain


def test_expert_input_guidance_acts_through_the_noisy_chunk_and_time(synthetic_dataset):
    """The paper-literal G_t shifts the velocity by the same amount whatever x_s and s; on the expert's input
    tokens its effect depends on both (the expert's layers combine them), and it still reaches the velocity."""
    torch.manual_seed(2)
    policy, pre, _, _ = build_small(synthetic_dataset, fusion="torl", wrench_injection="expert_input")
    policy.eval()
    batch = pre(training_batch(synthetic_dataset, policy, (3, 40)))
    shape = (2, policy.config.chunk_size, policy.config.max_action_dim)
    guidance = torch.randn(2, policy.config.chunk_size, policy.model.expert_width)

    def early_and_late():
        with torch.no_grad():
            return [
                _velocity_shift_from_guidance(
                    policy, batch, torch.randn(shape), torch.tensor([s, s]), guidance
                )
                for s in (0.9, 0.2)
            ]

    early, late = early_and_late()
    assert early.abs().mean() > 1e-3
    assert not torch.allclose(early, late, atol=1e-4)
    policy.config.wrench_injection = "velocity"
    early, late = early_and_late()
    torch.testing.assert_close(early, late)


VARIANTS = {
    "torl": {"fusion": "torl"},
    "torl_expert_input": {"fusion": "torl", "wrench_injection": "expert_input"},
    "torl_no_history": {"fusion": "torl", "use_history_token": False},
    "torl_no_future_wrench": {"fusion": "torl", "predict_future_wrench": False},
    "torl_no_moe": {"fusion": "torl", "use_moe": False},
    "torl_no_bypass": {"fusion": "torl", "use_bypass": False},
    "ta_vla": {"fusion": "ta_vla"},
    "forcevla": {"fusion": "forcevla"},
    "none": {"fusion": "none"},
}


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_variant_trains_with_every_parameter_used(variant, synthetic_dataset):
    torch.manual_seed(0)
    policy, pre, _, _ = build_small(synthetic_dataset, **VARIANTS[variant])
    batch = pre(training_batch(synthetic_dataset, policy, (12, 50)))
    policy.train()
    optimizer = torch.optim.AdamW([p for p in policy.parameters() if p.requires_grad], lr=1e-3)
    losses = []
    for _ in range(2):
        loss, info = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        unused = [n for n, p in policy.named_parameters() if p.requires_grad and p.grad is None]
        assert not unused, f"{variant}: parameters without gradient (would break DDP): {unused}"
        optimizer.step()
        losses.append(loss.item())
    assert all(np.isfinite(losses))
    names = {n for n, _ in policy.named_parameters()}
    cfg = policy.config
    has = lambda part: any(part in n for n in names)  # noqa: E731
    assert has("guidance.") == (variant != "none")
    assert has("guidance.moe.router") == (
        variant
        in (
            "torl",
            "torl_expert_input",
            "torl_no_history",
            "torl_no_future_wrench",
            "torl_no_bypass",
            "forcevla",
        )
    )
    assert has("guidance.alpha") == (
        variant in ("torl", "torl_expert_input", "torl_no_history", "torl_no_future_wrench", "torl_no_moe")
    )
    assert has("guidance.fusion.") == (variant not in ("ta_vla", "none"))
    assert ("wrench_loss" in info) == (
        variant in ("torl", "torl_expert_input", "torl_no_history", "torl_no_moe", "torl_no_bypass", "ta_vla")
    )
    if variant != "none":
        encoder_in = policy.guidance.encoder.net[0].in_features
        assert encoder_in == (12 if variant in ("torl_no_history", "forcevla") else 10 * 12)
    assert cfg.joint_dim == (19 if "wrench_loss" in info else 7)


def test_forcevla_routing_is_sparse_top_k(synthetic_dataset):
    policy, *_ = build_small(synthetic_dataset, fusion="forcevla", forcevla_top_k=1)
    rho = policy.guidance.moe.routing(torch.randn(2, 5, policy.model.vlm_width))
    assert torch.all((rho > 0).sum(-1) == 1)
    torl, *_ = build_small(synthetic_dataset, fusion="torl")
    rho = torl.guidance.moe.routing(torch.randn(2, 5, torl.model.vlm_width))
    torch.testing.assert_close(rho.sum(-1), torch.ones(2, 5))
    assert torch.all(rho > 0)


def test_save_load_round_trip_gives_identical_actions(small_policy_bundle, synthetic_dataset, tmp_path):
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

    policy, pre, post, _ = small_policy_bundle
    with torch.no_grad():
        policy.guidance.alpha.fill_(0.25)  # make the bypass matter, so its weight must round-trip too
    policy.save_pretrained(tmp_path)
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    loaded = TorlReferencePolicy.from_pretrained(tmp_path)
    pre2, post2 = make_pre_post_processors(loaded.config, pretrained_path=str(tmp_path))
    raw = training_batch(synthetic_dataset, policy, (4, 44))
    raw.pop("index")  # inference batches carry no dataset index
    noise = torch.randn(2, policy.config.chunk_size, policy.config.max_action_dim)
    for p in (policy, loaded):
        p.reset()
    a = post(policy.predict_action_chunk(pre(dict(raw)), noise=noise))
    b = post2(loaded.predict_action_chunk(pre2(dict(raw)), noise=noise))
    assert torch.equal(a, b)
    assert loaded.guidance.alpha.item() == 0.25
    torch.testing.assert_close(loaded.action_scale, policy.action_scale)


def test_from_pretrained_is_strict_about_keys(small_policy_bundle, tmp_path):
    from safetensors.torch import load_file, save_file

    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

    policy, *_ = small_policy_bundle
    policy.save_pretrained(tmp_path)
    state = load_file(str(tmp_path / "model.safetensors"))
    state.pop("guidance.alpha")
    save_file(state, str(tmp_path / "model.safetensors"))
    with pytest.raises(RuntimeError, match="guidance.alpha"):
        TorlReferencePolicy.from_pretrained(tmp_path)


def test_deployment_history_buffer_matches_training_history(small_policy_bundle, synthetic_dataset):
    """select_action (no dataset index) builds the history from its rolling buffer exactly as training does."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    policy, pre, _, _ = small_policy_bundle
    dataset = LeRobotDataset("local/synthetic", root=synthetic_dataset)
    policy.reset()
    captured = _capture_windows(policy)
    query_frames = []
    for frame in range(21):  # n_action_steps=5 -> chunks are predicted at frames 0, 5, 10, 15, 20
        item = dict(dataset[LENGTH + frame])  # episode 1
        item.pop("index")
        for key in ("action", "next.reward", "next.done"):
            item.pop(key, None)
        before = len(captured)
        policy.select_action(pre(item))
        if len(captured) > before:
            query_frames.append(frame)
    del policy.wrench_window
    assert query_frames == [0, 5, 10, 15, 20]
    train = pre(training_batch(synthetic_dataset, policy, (LENGTH + 20, LENGTH + 10)))
    torch.testing.assert_close(captured[-1][0], train["observation.wrench_history"][0], rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(captured[2][0], train["observation.wrench_history"][1], rtol=1e-4, atol=1e-4)
    policy.reset()
    assert len(policy._wrench_buffer) == 0


def test_predict_future_wrench_absolute_is_current_plus_residual(small_policy_bundle, synthetic_dataset):
    policy, pre, _, meta = small_policy_bundle
    raw = training_batch(synthetic_dataset, policy, (6, 36))
    raw.pop("index")
    batch = pre(raw)
    noise = torch.randn(2, policy.config.chunk_size, policy.config.max_action_dim)
    out = policy.predict_future_wrench(batch, noise=noise)
    current = torch.stack([torch.from_numpy(expected_wrench(*_episode_frame(i))) for i in (6, 36)])
    torch.testing.assert_close(
        out["absolute"] - out["residual"], current[:, None].expand_as(out["absolute"]), rtol=1e-4, atol=1e-3
    )
    query = policy.reference_query(batch, noise=noise)
    assert torch.equal(query.wrench_future, out["absolute"])
    assert query.prefix_pooled.shape == (2, policy.model.vlm_width)
    assert query.wrench_token.shape == (2, policy.model.vlm_width)
    assert query.z_vla is None


def test_bad_config_names_the_flag():
    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig

    with pytest.raises(ConfigError, match="--policy.fusion='late'"):
        TorlReferenceConfig(fusion="late")
    with pytest.raises(ConfigError, match="--policy.backbone"):
        TorlReferenceConfig(backbone="tiny")
    with pytest.raises(ConfigError, match="--policy.use_relative_actions"):
        TorlReferenceConfig(use_relative_actions=True)
    with pytest.raises(ConfigError, match="--policy.tokenizer"):
        TorlReferenceConfig(tokenizer="gpt2")
    with pytest.raises(ConfigError, match="--policy.wrench_injection='input'"):
        TorlReferenceConfig(wrench_injection="input")


def test_validate_features_keeps_only_policy_inputs(synthetic_dataset):
    from lerobot.configs import FeatureType

    policy, *_ = build_small(synthetic_dataset)
    features = policy.config.input_features
    assert set(features) == {
        "observation.images.global",
        "observation.images.fisheye",
        "observation.images.wrist",
        "observation.state",
        "observation.wrench",
    }
    assert (
        features["observation.wrench"].type is FeatureType.ENV
    )  # normalised MEAN_STD, state stays QUANTILES
    baseline, *_ = build_small(synthetic_dataset, fusion="none")
    assert "observation.wrench" not in baseline.config.input_features


def test_missing_stats_is_a_clear_error(synthetic_dataset):
    from lerobot.configs import FeatureType, PolicyFeature

    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig
    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy
    from tests.helpers.policy_helpers import SMALL

    cfg = TorlReferenceConfig(**SMALL, fusion="none")
    cfg.input_features = {
        "observation.images.wrist": PolicyFeature(FeatureType.VISUAL, (3, 32, 32)),
        "observation.state": PolicyFeature(FeatureType.STATE, (7,)),
    }
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (7,))}
    policy = TorlReferencePolicy(cfg)
    with pytest.raises(RuntimeError, match="no dataset statistics"):
        policy.to_delta(torch.zeros(1, 10, 7), torch.zeros(1, 7))


def test_bf16_backbone_trains_and_samples(synthetic_dataset):
    """--policy.dtype=bfloat16 (the GPU setting): pi0.5 keeps vision/norms fp32, the wrench modules stay fp32."""
    torch.manual_seed(0)
    policy, pre, _, _ = build_small(synthetic_dataset, dtype="bfloat16")
    layer_dtypes = {p.dtype for n, p in policy.model.named_parameters() if "language_model.layers.0.mlp" in n}
    assert layer_dtypes == {torch.bfloat16}
    assert {p.dtype for p in policy.guidance.parameters()} == {torch.float32}
    batch = pre(training_batch(synthetic_dataset, policy, (3, 50)))
    policy.train()
    with torch.autocast("cpu", dtype=torch.bfloat16):  # what accelerate's bf16 mixed precision does
        loss, _ = policy.forward(batch)
    loss.backward()
    assert torch.isfinite(loss)
    assert not [n for n, p in policy.named_parameters() if p.requires_grad and p.grad is None]
    raw = training_batch(synthetic_dataset, policy, (3, 50))
    raw.pop("index")
    actions = policy.predict_action_chunk(pre(raw))
    assert actions.dtype == torch.float32 and torch.isfinite(actions).all()


def test_missing_paligemma_tokenizer_is_an_error_not_a_fallback(monkeypatch):
    from lerobot_torl.policies.torl_reference.processor_torl_reference import TorlTokenizerProcessorStep

    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    with pytest.raises(RuntimeError, match="--policy.tokenizer=torl_offline"):
        TorlTokenizerProcessorStep(tokenizer_name="google/paligemma-3b-pt-224", max_length=16)
    step = TorlTokenizerProcessorStep(tokenizer_name="torl_offline", max_length=16)
    assert step.get_config()["tokenizer_name"] == "torl_offline"  # symbolic name saved, not an install path
    ids = step.input_tokenizer("Task: flip the latch, State: 12 255;\nAction: ")["input_ids"]
    assert 0 < len(ids) <= 16


def test_shipped_offline_tokenizer_is_reproducible(tmp_path):
    from lerobot_torl.policies.torl_reference.backbone import OFFLINE_TOKENIZER_DIR
    from lerobot_torl.policies.torl_reference.offline_tokenizer.build import build

    build(tmp_path)
    assert (tmp_path / "tokenizer.json").read_text() == (OFFLINE_TOKENIZER_DIR / "tokenizer.json").read_text()


def _prompt_step(max_length: int):
    """pi0.5's state-in-prompt step followed by our tokenizer step, as in the torl_reference preprocessor."""
    from lerobot.policies.pi05.processor_pi05 import Pi05PrepareStateTokenizerProcessorStep
    from lerobot.processor import DataProcessorPipeline, TransitionKey

    from lerobot_torl.policies.torl_reference.processor_torl_reference import TorlTokenizerProcessorStep

    pipeline = DataProcessorPipeline(
        [
            Pi05PrepareStateTokenizerProcessorStep(),
            TorlTokenizerProcessorStep(tokenizer_name="torl_offline", max_length=max_length),
        ],
        to_transition=lambda t: t,
        to_output=lambda t: t,
    )

    def tokens(task: str, state: torch.Tensor) -> torch.Tensor:
        out = pipeline(
            {
                TransitionKey.OBSERVATION: {"observation.state": state},
                TransitionKey.COMPLEMENTARY_DATA: {"task": [task] * state.shape[0]},
            }
        )
        return out[TransitionKey.OBSERVATION]["observation.language.tokens"]

    return tokens


def test_default_prompt_length_keeps_the_state_of_every_task():
    from lerobot_torl.envs.tasks import TASK_DESCRIPTIONS
    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig

    length = TorlReferenceConfig(backbone="small", tokenizer="torl_offline").tokenizer_max_length
    tokens = _prompt_step(length)
    # Out-of-range normalised states bin to -1 / 256, the longest prompts.
    states = torch.tensor([[-1.5] * 7, [1.5] * 7, [0.0, 0.1, -0.2, 0.3, -0.4, 0.5, -0.6]])
    for description in TASK_DESCRIPTIONS.values():
        ids = tokens(description, states)
        assert ids.shape == (3, length)
        # The state is at the end of the prompt: a truncated prompt would give three equal rows.
        assert (
            not torch.equal(ids[0], ids[1])
            and not torch.equal(ids[1], ids[2])
            and not torch.equal(ids[0], ids[2])
        )


def test_prompt_longer_than_tokenizer_max_length_is_an_error_naming_the_flag():
    from lerobot_torl.envs.tasks import TASK_DESCRIPTIONS

    tokens = _prompt_step(32)
    with pytest.raises(ValueError, match=r"--policy.tokenizer_max_length=32.*>=62"):
        tokens(TASK_DESCRIPTIONS["latch"], torch.zeros(1, 7))


def _query_frames(policy, pre, dataset, frames, contact_from=None, contact_force=3.0, shear=None):
    """Frames of episode 1 at which select_action queried the model; from ``contact_from`` on, both pads read
    ``contact_force`` N of normal force (a grip); ``shear(frame)``, when given, is every pad's fx then."""
    policy.reset()
    captured = _capture_windows(policy)
    queried = []
    for frame in range(frames):
        item = dict(dataset[LENGTH + frame])
        for key in ("index", "action", "next.reward", "next.done"):
            item.pop(key, None)
        wrench = torch.zeros(schema.WRENCH_DIM)
        if contact_from is not None and frame >= contact_from:
            wrench[list(schema.PAD_NORMAL_INDICES)] = contact_force
        if shear is not None:
            wrench[list(schema.PAD_SHEAR_INDICES)[::2]] = shear(frame)
        item[schema.WRENCH] = wrench
        before = len(captured)
        policy.select_action(pre(item))
        if len(captured) > before:
            queried.append(frame)
    del policy.wrench_window
    return queried


def test_contact_replanning_cuts_the_chunk_only_while_a_pad_is_in_contact(
    small_policy_bundle, synthetic_dataset
):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    policy, pre, _, _ = small_policy_bundle
    dataset = LeRobotDataset("local/synthetic", root=synthetic_dataset)
    assert policy.config.n_action_steps == 5
    try:
        policy.config.contact_n_action_steps = 2
        assert _query_frames(policy, pre, dataset, 13) == [0, 5, 10]  # free space: whole chunks
        assert _query_frames(policy, pre, dataset, 13, contact_from=7) == [0, 5, 7, 9, 11]
        below = policy.config.contact_force_threshold * 0.5
        assert _query_frames(policy, pre, dataset, 13, contact_from=7, contact_force=below) == [0, 5, 10]
        policy.config.contact_n_action_steps = None
        assert _query_frames(policy, pre, dataset, 13, contact_from=7) == [0, 5, 10]
    finally:
        policy.config.contact_n_action_steps = None


def test_shear_replanning_cuts_the_chunk_when_the_pads_shear_moves(small_policy_bundle, synthetic_dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    policy, pre, _, _ = small_policy_bundle
    dataset = LeRobotDataset("local/synthetic", root=synthetic_dataset)
    assert policy.config.n_action_steps == 5
    catch = lambda frame: 2.0 if frame >= 7 else 0.0  # noqa: E731 - both pads' fx step by 2 N at frame 7
    try:
        policy.config.shear_replan_threshold = 3.0
        assert _query_frames(policy, pre, dataset, 13) == [0, 5, 10]  # nothing moves: whole chunks
        assert _query_frames(policy, pre, dataset, 13, shear=catch) == [0, 5, 7, 12]  # 4 N > 3 N: cut at 7
        policy.config.shear_replan_threshold = 5.0
        assert _query_frames(policy, pre, dataset, 13, shear=catch) == [0, 5, 10]  # 4 N is below 5 N
        policy.config.shear_replan_threshold = None
        assert _query_frames(policy, pre, dataset, 13, shear=catch) == [0, 5, 10]
    finally:
        policy.config.shear_replan_threshold = None


def test_contact_replanning_flags_are_checked():
    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig

    with pytest.raises(ConfigError, match="--policy.contact_n_action_steps"):
        TorlReferenceConfig(
            backbone="small", tokenizer="torl_offline", n_action_steps=5, contact_n_action_steps=6
        )
    with pytest.raises(ConfigError, match="touch-blind"):
        TorlReferenceConfig(
            backbone="small", tokenizer="torl_offline", fusion="none", contact_n_action_steps=5
        )
    with pytest.raises(ConfigError, match="--policy.contact_force_threshold"):
        TorlReferenceConfig(backbone="small", tokenizer="torl_offline", contact_force_threshold=0.0)
    with pytest.raises(ConfigError, match="--policy.shear_replan_threshold"):
        TorlReferenceConfig(backbone="small", tokenizer="torl_offline", shear_replan_threshold=0.0)
    with pytest.raises(ConfigError, match="touch-blind"):
        TorlReferenceConfig(
            backbone="small", tokenizer="torl_offline", fusion="none", shear_replan_threshold=2.5
        )


def test_squeeze_loss_weight_scales_only_touching_frames_whose_gripper_still_closes(
    small_policy_bundle, synthetic_dataset
):
    from lerobot.utils.constants import ACTION

    from lerobot_torl.data.wrench import SQUEEZE_CLOSING_M
    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig

    policy, pre, _, _ = small_policy_bundle
    batch = pre(training_batch(synthetic_dataset, policy))
    ahead, horizon = policy.config.n_action_steps, policy.config.chunk_size
    step = np.arange(horizon)
    closes = 0.05 - 5 * SQUEEZE_CLOSING_M * np.minimum(step, ahead) / ahead  # by 5x the threshold within K
    gripper_m = np.stack(
        [
            closes,  # touching and closing: a squeeze frame
            np.full(horizon, 0.05),  # touching, holding its width
            closes,  # closing in free air
            0.05 - 5 * SQUEEZE_CLOSING_M * (step > ahead),  # touching, closes only after the K executed steps
        ]
    )
    pad_n = np.array([2.0, 2.0, 0.0, 2.0]) * policy.config.contact_force_threshold
    g = schema.GRIPPER_INDEX
    batch[ACTION][..., g] = (torch.tensor(gripper_m, dtype=torch.float32) - policy.action_offset[g]) / (
        policy.action_scale[g]
    )
    for i in schema.PAD_NORMAL_INDICES:
        batch[schema.WRENCH][:, i] = (torch.tensor(pad_n, dtype=torch.float32) - policy.wrench_offset[i]) / (
            policy.wrench_scale[i]
        )
    assert policy.squeeze_frames(batch).tolist() == [True, False, False, False]

    x = policy.joint_target(batch)
    noise, time = torch.randn(x.shape, generator=torch.Generator().manual_seed(0)), torch.full((4,), 0.4)
    try:
        plain, _ = policy.forward(batch, reduction="none", noise=noise, time=time)
        policy.config.squeeze_loss_weight = 4.0
        weighted, info = policy.forward(batch, reduction="none", noise=noise, time=time)
        torch.testing.assert_close(weighted, plain * torch.tensor([4.0, 1.0, 1.0, 1.0]))
        assert info["squeeze_share"] == 0.25
    finally:
        policy.config.squeeze_loss_weight = 1.0
    blind, blind_pre, _, _ = build_small(synthetic_dataset, fusion="none", squeeze_loss_weight=4.0)
    blind_batch = blind_pre(training_batch(synthetic_dataset, blind))
    del blind_batch[schema.WRENCH]
    with pytest.raises(KeyError, match="--policy.squeeze_loss_weight"):
        blind.forward(blind_batch)
    with pytest.raises(ConfigError, match="--policy.squeeze_loss_weight"):
        TorlReferenceConfig(backbone="small", tokenizer="torl_offline", squeeze_loss_weight=0.0)


def test_temporal_ensembling_executes_the_weighted_mean_of_every_queued_prediction(
    small_policy_bundle, synthetic_dataset
):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    policy, pre, _, _ = small_policy_bundle
    dataset = LeRobotDataset("local/synthetic", root=synthetic_dataset)
    cfg, coeff = policy.config, 0.5
    saved = cfg.n_action_steps
    chunks, sample = [], policy.predict_action_chunk

    def capture(batch, **kwargs):
        chunks.append(sample(batch, **kwargs))
        return chunks[-1]

    try:
        cfg.n_action_steps, cfg.temporal_ensemble_coeff = 1, coeff
        policy.predict_action_chunk = capture
        policy.reset()
        executed = []
        for frame in range(3):
            item = dict(dataset[LENGTH + frame])
            for key in ("index", "action", "next.reward", "next.done"):
                item.pop(key, None)
            executed.append(policy.select_action(pre(item)))
        assert len(chunks) == 3  # a chunk sampled at every step
        w = torch.exp(-coeff * torch.arange(3.0))  # oldest prediction first
        assert torch.allclose(executed[0], chunks[0][:, 0])
        assert torch.allclose(executed[1], (w[0] * chunks[0][:, 1] + w[1] * chunks[1][:, 0]) / w[:2].sum())
        expected = (w[0] * chunks[0][:, 2] + w[1] * chunks[1][:, 1] + w[2] * chunks[2][:, 0]) / w.sum()
        assert torch.allclose(executed[2], expected, atol=1e-6)
        assert not torch.allclose(executed[2], chunks[2][:, 0])
    finally:
        del policy.predict_action_chunk
        cfg.n_action_steps, cfg.temporal_ensemble_coeff = saved, None
        policy.reset()


def test_temporal_ensembling_flags_are_checked():
    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig

    with pytest.raises(ConfigError, match="needs --policy.n_action_steps=1"):
        TorlReferenceConfig(backbone="small", tokenizer="torl_offline", temporal_ensemble_coeff=0.01)
    with pytest.raises(ConfigError, match="contact_n_action_steps and --policy.shear_replan_threshold unset"):
        TorlReferenceConfig(
            backbone="small",
            tokenizer="torl_offline",
            n_action_steps=1,
            temporal_ensemble_coeff=0.01,
            contact_n_action_steps=1,
        )


def test_inference_noise_scale_zero_samples_the_central_chunk(small_policy_bundle, synthetic_dataset):
    policy, pre, _, _ = small_policy_bundle
    raw = training_batch(synthetic_dataset, policy, (6, 36))
    raw.pop("index")
    batch = pre(raw)
    try:
        policy.config.inference_noise_scale = 0.0
        zero = torch.zeros(2, policy.config.chunk_size, policy.config.max_action_dim)
        central = policy.predict_action_chunk(batch, noise=zero)
        assert torch.equal(policy.predict_action_chunk(batch), central)
        assert torch.equal(policy.predict_action_chunk(batch), central)
        policy.config.inference_noise_scale = 1.0
        assert not torch.equal(policy.predict_action_chunk(batch), central)
    finally:
        policy.config.inference_noise_scale = 1.0


def test_regression_objective_is_the_l1_error_of_the_one_pass_chunk_and_ignores_noise(synthetic_dataset):
    from lerobot.utils.constants import OBS_STATE

    torch.manual_seed(0)
    policy, pre, _, _ = build_small(synthetic_dataset, action_objective="regression")
    batch = pre(training_batch(synthetic_dataset, policy))
    policy.eval()
    target = policy.joint_target(batch)
    loss, info = policy.forward(batch, reduction="none")
    other, _ = policy.forward(
        batch, reduction="none", noise=torch.randn_like(target), time=torch.full((4,), 0.3)
    )
    torch.testing.assert_close(other, loss)  # the objective has no noise and no flow time

    chunk = policy.predict_action_chunk(batch, noise=torch.randn_like(target))
    torch.testing.assert_close(policy.predict_action_chunk(batch), chunk)
    delta = policy.to_delta(chunk, batch[OBS_STATE].float())
    valid = (~batch["action_is_pad"]).float()[..., None].expand_as(delta)
    by_hand = ((delta - target[..., :7]).abs() * valid).sum(dim=(1, 2)) / valid.sum(dim=(1, 2))
    torch.testing.assert_close(torch.tensor(info["action_loss"]), by_hand.mean(), atol=1e-5, rtol=1e-4)

    policy.train()
    policy.forward(batch)[0].backward()
    unused = [n for n, p in policy.named_parameters() if p.requires_grad and p.grad is None]
    assert not unused, f"parameters without gradient: {unused}"
    with pytest.raises(ConfigError, match="--policy.action_objective"):
        build_small(synthetic_dataset, action_objective="diffusion")


@pytest.mark.parametrize("injection", ["velocity", "expert_input"])
def test_state_to_expert_gives_the_expert_the_continuous_state_the_prompt_bins(injection, synthetic_dataset):
    from lerobot.utils.constants import OBS_STATE

    torch.manual_seed(0)
    plain, pre, _, _ = build_small(synthetic_dataset, wrench_injection=injection)
    torch.manual_seed(0)
    fed, _, _, _ = build_small(synthetic_dataset, wrench_injection=injection, state_to_expert=True)
    batch = pre(
        training_batch(synthetic_dataset, plain)
    )  # prompt tokens fixed below: only the float state moves
    moved = {**batch, OBS_STATE: batch[OBS_STATE] + 0.05}
    zero = torch.zeros(4, plain.config.chunk_size, plain.config.max_action_dim)

    def delta(policy, b):
        return policy.to_delta(policy.predict_action_chunk(b, noise=zero), b[OBS_STATE].float())

    torch.testing.assert_close(delta(plain, moved), delta(plain, batch))  # pi0.5: the state is the prompt's
    assert (delta(fed, moved) - delta(fed, batch)).abs().max() > 1e-4

    fed.train()
    fed.forward(batch)[0].backward()
    unused = [n for n, p in fed.named_parameters() if p.requires_grad and p.grad is None]
    assert not unused, f"parameters without gradient: {unused}"
    assert fed.expert_state_proj.weight.grad.abs().sum() > 0


def test_state_to_expert_noise_perturbs_the_experts_state_in_training_only(synthetic_dataset):
    from lerobot.utils.constants import OBS_STATE

    torch.manual_seed(0)
    exact, pre, _, _ = build_small(synthetic_dataset, state_to_expert=True)
    torch.manual_seed(0)
    noised, _, _, _ = build_small(synthetic_dataset, state_to_expert=True, state_to_expert_noise=0.5)
    batch = pre(training_batch(synthetic_dataset, exact))
    zero = torch.zeros(4, exact.config.chunk_size, exact.config.max_action_dim)
    # deployed (eval mode) the noise is off: the same weights give the same chunk
    torch.testing.assert_close(
        noised.predict_action_chunk(batch, noise=zero), exact.predict_action_chunk(batch, noise=zero)
    )

    # in training, what the expert is given is the projection of a state moved by ~0.5, different every call
    def added_to_expert(policy):
        capture = mock.patch.object(policy.model, "expert_input_guidance", side_effect=nullcontext)
        with capture, policy._expert_input(batch, guidance=None) as offset:
            return offset

    noised.train()
    w, b = noised.expert_state_proj.weight, noised.expert_state_proj.bias
    first, second = added_to_expert(noised), added_to_expert(noised)
    assert (first - second).abs().max() > 1e-3
    state = batch[OBS_STATE].float()
    recovered = torch.linalg.lstsq(w, (first[:, 0] - b).T).solution.T  # the state the expert was given
    assert 0.2 < (recovered - state).std() < 1.0
    exact.train()
    torch.testing.assert_close(added_to_expert(exact)[:, 0], exact.expert_state_proj(state))
    with pytest.raises(
        ConfigError, match="--policy.state_to_expert_noise=0.1 .* needs --policy.state_to_expert=true"
    ):
        build_small(synthetic_dataset, state_to_expert_noise=0.1)


def test_state_to_expert_dropout_leaves_whole_samples_without_the_state_in_training_only(synthetic_dataset):
    from lerobot.utils.constants import OBS_STATE

    torch.manual_seed(0)
    policy, pre, _, _ = build_small(synthetic_dataset, state_to_expert=True, state_to_expert_dropout=0.5)
    batch = pre(training_batch(synthetic_dataset, policy))
    projected = policy.expert_state_proj(batch[OBS_STATE].float()).detach()

    def added_to_expert():
        capture = mock.patch.object(policy.model, "expert_input_guidance", side_effect=nullcontext)
        with capture, policy._expert_input(batch, guidance=None) as offset:
            return offset.detach()

    # in training each sample gets either its whole projected state on every action token or nothing
    policy.train()
    kept = []
    for _ in range(10):
        offset = added_to_expert()
        assert torch.equal(offset, offset[:, :1].expand_as(offset))
        for row, full in zip(offset[:, 0], projected, strict=True):
            assert torch.equal(row, full) or torch.equal(row, torch.zeros_like(row))
            kept.append(torch.equal(row, full))
    assert 0.2 < sum(kept) / len(kept) < 0.8
    # deployed, every sample has its state
    policy.eval()
    torch.testing.assert_close(added_to_expert()[:, 0], projected)
    with pytest.raises(
        ConfigError, match="--policy.state_to_expert_dropout=0.5 .* needs --policy.state_to_expert=true"
    ):
        build_small(synthetic_dataset, state_to_expert_dropout=0.5)
    with pytest.raises(ConfigError, match="--policy.state_to_expert_dropout"):
        build_small(synthetic_dataset, state_to_expert=True, state_to_expert_dropout=1.0)


def test_ema_decay_acts_with_the_average_in_eval_mode_and_keeps_the_trained_weights(
    synthetic_dataset, tmp_path
):
    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

    torch.manual_seed(0)
    policy, pre, _, _ = build_small(synthetic_dataset, ema_decay=0.99)
    batch = pre(training_batch(synthetic_dataset, policy, (12, 50)))
    policy.train()
    optimizer = torch.optim.SGD([p for p in policy.parameters() if p.requires_grad], lr=1.0)
    loss, _ = policy.forward(batch)
    loss.backward()
    name = "model.action_out_proj.weight"
    weight = dict(policy.named_parameters())[name]
    start = weight.detach().clone()
    optimizer.step()
    policy.update()
    trained = weight.detach().clone()
    assert not torch.equal(trained, start)
    average = 0.1 * start + 0.9 * trained  # the warm-up's first decay, (1 + 0) / (10 + 0), below ema_decay
    torch.testing.assert_close(policy.ema.get_buffer(name.replace(".", "__")), average)
    policy.ema.updates.fill_(10_000)  # past the warm-up the decay is ema_decay itself
    with torch.no_grad():
        weight.add_(1.0)
    policy.update()
    average = 0.99 * average + 0.01 * (trained + 1.0)
    trained = weight.detach().clone()
    torch.testing.assert_close(policy.ema.get_buffer(name.replace(".", "__")), average)

    policy.eval()  # acts with the average ...
    torch.testing.assert_close(weight, average)
    with pytest.raises(RuntimeError, match="eval mode"):
        policy.update()
    policy.save_pretrained(tmp_path)  # ... but a checkpoint saved now still holds the trained weights
    policy.train()
    torch.testing.assert_close(weight, trained)

    loaded = TorlReferencePolicy.from_pretrained(tmp_path)  # eval mode: the average
    torch.testing.assert_close(dict(loaded.named_parameters())[name], average)
    loaded.train()  # --resume trains on from the trained weights
    torch.testing.assert_close(dict(loaded.named_parameters())[name], trained)


def test_ema_decay_starts_the_average_of_a_checkpoint_trained_without_it(synthetic_dataset, tmp_path):
    from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

    torch.manual_seed(0)
    plain, *_ = build_small(synthetic_dataset)
    with torch.no_grad():
        plain.guidance.alpha.fill_(0.25)
    plain.save_pretrained(tmp_path)
    config = TorlReferencePolicy.config_class.from_pretrained(tmp_path)
    config.ema_decay = 0.99
    tuned = TorlReferencePolicy.from_pretrained(tmp_path, config=config)
    assert tuned.ema.get_buffer("guidance__alpha").item() == 0.25
    assert tuned.ema.updates.item() == 0
    with pytest.raises(ConfigError, match="--policy.ema_decay must be in"):
        build_small(synthetic_dataset, ema_decay=1.0)
