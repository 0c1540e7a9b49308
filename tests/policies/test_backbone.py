"""The pi05-size backbone on the meta device (no weights, no download) and strict pi0.5 weight loading."""

from __future__ import annotations

import pytest
import torch
from lerobot.configs import FeatureType, PolicyFeature

from lerobot_torl.policies.torl_reference.backbone import (
    BackboneKeyMismatchError,
    load_pretrained_backbone,
    pi05_checkpoint_to_backbone_keys,
)
from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig
from lerobot_torl.policies.torl_reference.modeling_torl_reference import TorlReferencePolicy

CAMERAS = ("global", "fisheye", "wrist")
# lerobot/pi05_base stores 812 tensors (3,616,757,520 parameters): LeRobot's PI05Policy state dict minus the
# PaliGemma lm_head, which is tied to embed_tokens and deduplicated by safetensors.
PI05_BASE_NUM_KEYS = 812
PI05_BASE_NUM_PARAMS = 3_616_757_520


def _features(cfg, image_size=224):
    cfg.input_features = {
        f"observation.images.{c}": PolicyFeature(FeatureType.VISUAL, (3, image_size, image_size))
        for c in CAMERAS
    }
    cfg.input_features["observation.state"] = PolicyFeature(FeatureType.STATE, (7,))
    cfg.input_features["observation.wrench"] = PolicyFeature(FeatureType.STATE, (12,))
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (7,))}
    return cfg


def _pi05_checkpoint_layout() -> dict[str, tuple[int, ...]]:
    """Key names and shapes of a pi0.5 checkpoint, from LeRobot's own PI05Policy built on the meta device."""
    from lerobot.policies.pi05.configuration_pi05 import PI05Config
    from lerobot.policies.pi05.modeling_pi05 import PI05Policy

    cfg = PI05Config(device="cpu")
    cfg.device = "meta"
    cfg.input_features = {"observation.images.base_0_rgb": PolicyFeature(FeatureType.VISUAL, (3, 224, 224))}
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (32,))}
    with torch.device("meta"):
        reference = PI05Policy(cfg)
    layout = {k: tuple(v.shape) for k, v in reference.state_dict().items()}
    layout.pop("model.paligemma_with_expert.paligemma.lm_head.weight")
    return layout


@pytest.fixture(scope="module")
def pi05_meta_policy():
    cfg = _features(TorlReferenceConfig(backbone="pi05", device="cpu"))
    cfg.device = "meta"
    with torch.device("meta"):
        return TorlReferencePolicy(cfg)


def test_pi05_size_shapes_on_meta_device(pi05_meta_policy):
    policy = pi05_meta_policy
    assert next(policy.parameters()).device.type == "meta"
    assert policy.model.vlm_width == 2048 and policy.model.expert_width == 1024
    pwe = policy.model.paligemma_with_expert
    text = pwe.paligemma.config.text_config
    assert (text.num_hidden_layers, text.intermediate_size, text.num_attention_heads, text.head_dim) == (
        18,
        16384,
        8,
        256,
    )
    expert = pwe.gemma_expert.config
    assert (expert.num_hidden_layers, expert.intermediate_size, expert.hidden_size) == (18, 4096, 1024)
    assert pwe.paligemma.config.vision_config.hidden_size == 1152
    assert tuple(policy.model.action_in_proj.weight.shape) == (1024, 32)
    g = policy.guidance
    assert g.encoder.net[0].in_features == 10 * 12 and g.encoder.net[-1].out_features == 2048
    assert tuple(g.horizon.queries.shape) == (50, 2048) and g.horizon.out.out_features == 1024
    assert len(g.moe.experts) == 4 and g.alpha.shape == ()
    backbone_params = sum(p.numel() for p in policy.model.parameters())
    wrench_params = sum(p.numel() for p in g.parameters())
    # The wrench modules are small next to the 4.1 B-parameter module (3.6 B + the untied/unused LM heads).
    assert wrench_params < 0.03 * backbone_params


def test_pi05_key_mapping_matches_pi05_checkpoint_names(pi05_meta_policy):
    layout = _pi05_checkpoint_layout()
    assert len(layout) == PI05_BASE_NUM_KEYS
    assert sum(int(torch.Size(s).numel()) for s in layout.values()) == PI05_BASE_NUM_PARAMS
    mapped = pi05_checkpoint_to_backbone_keys({k: torch.empty(s, device="meta") for k, s in layout.items()})
    ours = {k: tuple(v.shape) for k, v in pi05_meta_policy.model.state_dict().items()}
    assert set(mapped) == set(ours)
    assert {k: tuple(v.shape) for k, v in mapped.items()} == ours
    # The whole policy = backbone under "model." + wrench modules + stats buffers; nothing else.
    extra = {k for k in pi05_meta_policy.state_dict() if not k.startswith("model.")}
    assert all(k.startswith("guidance.") or k.split("_")[0] in ("action", "state", "wrench") for k in extra)


def test_openpi_style_names_are_mapped():
    state = {
        "action_time_mlp_in.weight": torch.zeros(1),
        "state_proj.weight": torch.zeros(1),
        "paligemma_with_expert.paligemma.lm_head.weight": torch.ones(1),
    }
    mapped = pi05_checkpoint_to_backbone_keys(state)
    assert set(mapped) == {
        "time_mlp_in.weight",
        "paligemma_with_expert.paligemma.lm_head.weight",
        "paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight",
    }


def _small_policy(**kw):
    cfg = _features(
        TorlReferenceConfig(
            backbone="small",
            tokenizer="torl_offline",
            device="cpu",
            chunk_size=10,
            image_resolution=(32, 32),
            **kw,
        ),
        image_size=32,
    )
    return TorlReferencePolicy(cfg)


def test_strict_backbone_loading_round_trips_and_fails_loudly(tmp_path):
    from safetensors.torch import save_file

    torch.manual_seed(0)
    source = _small_policy()
    # Save as a pi0.5 checkpoint would look: "model." prefix, LM head deduplicated.
    state = {
        f"model.{k}": v.clone()
        for k, v in source.model.state_dict().items()
        if k != "paligemma_with_expert.paligemma.lm_head.weight"
    }
    good = tmp_path / "good"
    good.mkdir()
    save_file(state, str(good / "model.safetensors"))

    torch.manual_seed(1)
    target = _small_policy(pretrained_backbone=str(good))
    for key, value in source.model.state_dict().items():
        if "lm_head" not in key:
            assert torch.equal(target.model.state_dict()[key], value), key
    assert target.guidance.alpha.item() == 0.0  # wrench modules start fresh

    bad = tmp_path / "bad"
    bad.mkdir()
    broken = dict(state)
    broken.pop("model.action_out_proj.weight")
    broken["model.unexpected.weight"] = torch.zeros(1)
    save_file(broken, str(bad / "model.safetensors"))
    with pytest.raises(
        BackboneKeyMismatchError,
        match=r"(?s)missing \(1\).*action_out_proj.weight.*unexpected \(1\).*unexpected.weight",
    ):
        load_pretrained_backbone(target.model, str(bad))

    wide = tmp_path / "wide"
    wide.mkdir()
    reshaped = dict(state)
    reshaped["model.action_in_proj.bias"] = torch.zeros(99)
    save_file(reshaped, str(wide / "model.safetensors"))
    with pytest.raises(BackboneKeyMismatchError, match=r"(?s)wrong shape \(1\).*action_in_proj.bias"):
        load_pretrained_backbone(target.model, str(wide))

    with pytest.raises(FileNotFoundError, match="--policy.pretrained_backbone"):
        load_pretrained_backbone(target.model, str(tmp_path / "nowhere"))


def test_learning_rate_defaults_follow_the_backbone_and_flags_win():
    # pi05 keeps pi0.5's fine-tuning preset; the small backbone trains from scratch at 20x that.
    pi05, small = TorlReferenceConfig(backbone="pi05"), TorlReferenceConfig(backbone="small")
    assert (pi05.get_optimizer_preset().lr, pi05.get_scheduler_preset().decay_lr) == (2.5e-5, 2.5e-6)
    assert (small.get_optimizer_preset().lr, small.get_scheduler_preset().decay_lr) == (5e-4, 5e-5)
    explicit = TorlReferenceConfig(backbone="small", optimizer_lr=1e-3, scheduler_decay_lr=1e-6)
    assert (explicit.get_scheduler_preset().peak_lr, explicit.get_scheduler_preset().decay_lr) == (1e-3, 1e-6)


def _small_backbone(state_token_init: str):
    from lerobot_torl.policies.torl_reference.backbone import TorlBackbone

    torch.manual_seed(0)
    cfg = TorlReferenceConfig(backbone="small", tokenizer="torl_offline", state_token_init=state_token_init)
    return cfg, TorlBackbone(cfg).paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight


def test_ordinal_state_tokens_vary_smoothly_with_the_bin_the_prompt_writes():
    import numpy as np
    from lerobot.policies.pi05.processor_pi05 import Pi05PrepareStateTokenizerProcessorStep
    from lerobot.processor import TransitionKey

    from lerobot_torl.policies.torl_reference.backbone import STATE_BINS, state_bin_token_ids
    from lerobot_torl.policies.torl_reference.processor_torl_reference import TorlTokenizerProcessorStep

    cfg, ordinal = _small_backbone("ordinal")
    _, random = _small_backbone("random")
    ids = state_bin_token_ids(cfg.tokenizer_name)
    assert len(set(ids)) == STATE_BINS

    # the ids are the tokens pi0.5's own prompt step writes for the state's bins, in the state's order
    bins = np.array([0, 1, 17, 128, 129, 254, 255])
    state = torch.tensor((bins + 0.5) / STATE_BINS * 2 - 1, dtype=torch.float32)[None]
    transition = {
        TransitionKey.OBSERVATION: {"observation.state": state},
        TransitionKey.COMPLEMENTARY_DATA: {"task": ["lock the latch"]},
    }
    prompt = Pi05PrepareStateTokenizerProcessorStep(max_state_dim=32)(transition)
    tokenizer = TorlTokenizerProcessorStep(tokenizer_name="torl_offline", max_length=80)
    tokens = tokenizer.input_tokenizer(prompt[TransitionKey.COMPLEMENTARY_DATA]["task"])["input_ids"][0]
    assert [ids.index(t) for t in tokens if t in ids] == bins.tolist()

    def near_and_far_similarity(weight):
        rows = torch.nn.functional.normalize(weight[ids], dim=1)
        near = (rows[:-1] * rows[1:]).sum(1)
        far = (rows[:-64] * rows[64:]).sum(1)
        return near.min().item(), far.max().item()

    near, far = near_and_far_similarity(ordinal)
    assert near > 0.8 and far < 0.2 and near > far
    random_near, _ = near_and_far_similarity(random)
    assert random_near < 0.5  # unrelated vectors: what the ordinal rows replace
    # same scale as the rows they replace, every other row untouched
    assert ordinal[ids].std().item() == pytest.approx(random[ids].std().item(), rel=0.05)
    others = torch.ones(len(ordinal), dtype=torch.bool)
    others[ids] = False
    assert torch.equal(ordinal[others], random[others])


def test_ordinal_state_tokens_refuse_pretrained_weights():
    from lerobot_torl.config_errors import ConfigError

    with pytest.raises(ConfigError, match=r"--policy.state_token_init=ordinal.*--policy.pretrained_backbone"):
        TorlReferenceConfig(state_token_init="ordinal", pretrained_backbone="lerobot/pi05_base")
    with pytest.raises(ConfigError, match="--policy.state_token_init"):
        TorlReferenceConfig(state_token_init="sorted")


def _vision_tower(patch_embedding: str):
    from lerobot_torl.policies.torl_reference.backbone import TorlBackbone

    torch.manual_seed(0)
    cfg = TorlReferenceConfig(
        backbone="small",
        tokenizer="torl_offline",
        image_resolution=(64, 64),
        small_patch_embedding=patch_embedding,
    )
    backbone = TorlBackbone(cfg)
    return backbone, backbone.paligemma_with_expert.paligemma.model.vision_tower


def test_conv_stem_gives_siglip_its_token_grid_and_sees_across_patch_borders():
    _, linear = _vision_tower("linear")
    backbone, stem = _vision_tower("conv_stem")
    embed = {
        name: tower.vision_model.embeddings.patch_embedding for name, tower in (("l", linear), ("s", stem))
    }
    pixels = torch.rand(2, 3, 64, 64)
    assert stem(pixels).last_hidden_state.shape == linear(pixels).last_hidden_state.shape == (2, 64, 32)

    # one pixel in the last column of patch (0, 0): a patch-sized kernel changes that patch's token only; the
    # 3x3 stack also its neighbour's (patch (0, 1)), the overlap that lets it read a few-pixel shift, and far
    # patches only through GroupNorm's per-picture statistics, an order of magnitude less
    changed = pixels.clone()
    changed[:, :, 3, 7] += 1.0
    with torch.no_grad():
        delta = {n: (e(changed) - e(pixels)).abs().amax(dim=(0, 1)) for n, e in embed.items()}
    assert delta["l"][0, 0] > 0 and delta["l"][0, 1] == 0 and delta["l"][4:, 4:].max() == 0
    assert delta["s"][0, 0] > 0 and delta["s"][0, 1] > 10 * delta["s"][4:, 4:].max()

    # the stem's weights are part of the checkpoint: a fresh backbone of the same config loads them strictly
    fresh, _ = _vision_tower("conv_stem")
    assert any(k.endswith("patch_embedding.convs.0.weight") for k in backbone.state_dict())
    fresh.load_state_dict(backbone.state_dict(), strict=True)


def test_conv_stem_refuses_what_it_cannot_build():
    from lerobot_torl.config_errors import ConfigError

    with pytest.raises(ConfigError, match=r"conv_stem.*--policy.backbone=pi05"):
        TorlReferenceConfig(backbone="pi05", small_patch_embedding="conv_stem")
    with pytest.raises(ConfigError, match=r"power-of-two --policy.small_patch_size.*got 6"):
        TorlReferenceConfig(backbone="small", small_patch_embedding="conv_stem", small_patch_size=6)
    with pytest.raises(ConfigError, match="--policy.small_patch_embedding"):
        TorlReferenceConfig(backbone="small", small_patch_embedding="resnet")
