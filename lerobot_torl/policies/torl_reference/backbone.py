"""The pi0.5 backbone in two sizes, built from LeRobot's own classes (no fork, no monkey-patching).

``pi05`` is exactly ``lerobot.policies.pi05.modeling_pi05.PI05Pytorch`` (PaliGemma-2B + Gemma-300M).
``small`` is the same classes (``PaliGemmaWithExpertModel`` methods, ``PaliGemmaForConditionalGenerationWithPiGemma``,
``PiGemmaForCausalLM``, ``embed_prefix``/``embed_suffix``/``denoise_step``/``sample_actions``) with tiny Hugging Face
configs constructed here directly, because LeRobot hard-codes the pi05 sizes inside the two ``__init__``s.
The one addition to LeRobot's methods: ``embed_suffix`` adds an expert-input guidance when one is set with
``expert_input_guidance`` (``--policy.wrench_injection=expert_input``), so LeRobot's ``denoise_step``, sampler and
KV cache run unchanged.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import torch
from lerobot.policies.pi05.modeling_pi05 import PaliGemmaWithExpertModel, PI05Pytorch
from lerobot.policies.pi_gemma import PaliGemmaForConditionalGenerationWithPiGemma, PiGemmaForCausalLM
from torch import nn

from .configuration_torl_reference import TorlReferenceConfig

logger = logging.getLogger(__name__)

PI05_VOCAB_SIZE = 257152
JOINT_ATTENTION_HEADS = 8  # compute_layer_complete reshapes to 1 * 8 * head_dim
STATE_BINS = 256  # bins per normalised state value in pi0.5's prompt (Pi05PrepareStateTokenizerProcessorStep)
OFFLINE_TOKENIZER_DIR = Path(__file__).resolve().parent / "offline_tokenizer"


def offline_tokenizer_vocab_size() -> int:
    import json

    data = json.loads((OFFLINE_TOKENIZER_DIR / "tokenizer.json").read_text())
    return len(data["model"]["vocab"]) + len(
        [t for t in data["added_tokens"] if t["content"] not in data["model"]["vocab"]]
    )


def small_hf_configs(config: TorlReferenceConfig, vocab_size: int):
    """(PaliGemmaConfig, GemmaConfig) of the small backbone, same structure as pi05's."""
    from transformers import GemmaConfig, PaliGemmaConfig, SiglipVisionConfig

    image_size = config.image_resolution[0]
    if image_size % config.small_patch_size:
        raise ValueError(
            f"--policy.image_resolution={config.image_resolution} must be a multiple of "
            f"--policy.small_patch_size={config.small_patch_size}"
        )
    common = {
        "head_dim": config.small_head_dim,
        "num_attention_heads": JOINT_ATTENTION_HEADS,
        "num_key_value_heads": 1,
        "num_hidden_layers": config.small_depth,
        "vocab_size": vocab_size,
        "hidden_activation": "gelu_pytorch_tanh",
        "dtype": "float32",
    }
    text = GemmaConfig(
        hidden_size=config.small_vlm_width,
        intermediate_size=config.small_vlm_mlp_dim,
        use_adarms=False,
        adarms_cond_dim=None,
        **common,
    )
    vision = SiglipVisionConfig(
        hidden_size=config.small_vision_width,
        intermediate_size=config.small_vision_mlp_dim,
        num_hidden_layers=config.small_vision_layers,
        num_attention_heads=config.small_vision_heads,
        patch_size=config.small_patch_size,
        image_size=image_size,
        vision_use_head=False,
        projector_hidden_act="gelu_fast",
        dtype="float32",
    )
    vlm = PaliGemmaConfig(
        vision_config=vision,
        text_config=text,
        vocab_size=vocab_size,
        image_token_index=vocab_size,
        projection_dim=config.small_vlm_width,
        hidden_size=config.small_vlm_width,
    )
    expert = GemmaConfig(
        hidden_size=config.small_expert_width,
        intermediate_size=config.small_expert_mlp_dim,
        use_adarms=True,
        adarms_cond_dim=config.small_expert_width,
        **common,
    )
    for cfg in (vlm.text_config, expert):
        cfg._attn_implementation = "eager"  # noqa: SLF001 - pi05 runs eager attention (explicit 4D masks)
    return vlm, expert


class ConvPatchStem(nn.Module):
    """Patch tokens from stride-2 3x3 convolutions instead of one patch-sized kernel (``small_patch_embedding``).

    Maps (B, 3, H, W) to (B, width, H / patch, W / patch), the shape SigLIP's ``patch_embedding`` returns.
    """

    def __init__(self, patch_size: int, width: int, base_channels: int = 32):
        super().__init__()
        layers: list[nn.Module] = []
        channels_in = 3
        for i in range(int(math.log2(patch_size))):
            channels_out = base_channels * 2**i
            layers += [
                nn.Conv2d(channels_in, channels_out, 3, stride=2, padding=1, bias=False),
                nn.GroupNorm(min(8, channels_out), channels_out),
                nn.ReLU(),
            ]
            channels_in = channels_out
        self.convs = nn.Sequential(*layers)
        self.project = nn.Conv2d(channels_in, width, 1)

    @property
    def weight(self) -> torch.Tensor:
        """SigLIP's embeddings read ``patch_embedding.weight.dtype`` to cast the pixels."""
        return self.project.weight

    def forward(self, pixels: torch.Tensor) -> torch.Tensor:
        return self.project(self.convs(pixels))


class SmallPaliGemmaWithExpertModel(PaliGemmaWithExpertModel):
    """``PaliGemmaWithExpertModel`` built from given HF configs; every method is LeRobot's."""

    def __init__(
        self,
        vlm_config_hf,
        expert_config_hf,
        precision: str = "float32",
        freeze_vision_encoder: bool = False,
        train_expert_only: bool = False,
        patch_embedding: str = "linear",
    ):
        nn.Module.__init__(self)  # the parent __init__ hard-codes the pi05 sizes
        self.freeze_vision_encoder = freeze_vision_encoder
        self.train_expert_only = train_expert_only
        self.paligemma = PaliGemmaForConditionalGenerationWithPiGemma(config=vlm_config_hf)
        if patch_embedding == "conv_stem":
            vision = vlm_config_hf.vision_config
            embeddings = self.paligemma.model.vision_tower.vision_model.embeddings
            embeddings.patch_embedding = ConvPatchStem(vision.patch_size, vision.hidden_size)
        self.gemma_expert = PiGemmaForCausalLM(config=expert_config_hf)
        self.gemma_expert.model.embed_tokens = None
        self.to_bfloat16_for_selected_params(precision)
        self._set_requires_grad()


class TorlBackbone(PI05Pytorch):
    """LeRobot's ``PI05Pytorch`` in the configured size; ``forward``/``sample_actions`` are LeRobot's."""

    def __init__(self, config: TorlReferenceConfig):
        if config.backbone == "pi05":
            super().__init__(config)
        else:
            self._init_small(config)
        # pi0.5 never calls either LM head (actions come from action_out_proj); freezing them keeps every
        # trainable parameter used in each step (DDP-safe) and spares optimizer state. Keys stay in the state dict.
        for head in (
            self.paligemma_with_expert.paligemma.lm_head,
            self.paligemma_with_expert.gemma_expert.lm_head,
        ):
            head.weight.requires_grad_(False)
        self._expert_input_guidance: torch.Tensor | None = None
        if config.state_token_init == "ordinal":
            embed = self.paligemma_with_expert.paligemma.model.language_model.embed_tokens
            ids = state_bin_token_ids(config.tokenizer_name)
            with torch.no_grad():
                rows = ordinal_embedding(STATE_BINS, embed.weight.shape[1], embed.weight[ids].std().item())
                embed.weight[ids] = rows.to(embed.weight.dtype)

    def embed_suffix(self, noisy_actions, timestep):
        """LeRobot's ``embed_suffix``, plus the guidance (B, H, d_ae) on the action tokens while one is set."""
        embs, pad_masks, att_masks, adarms_cond = super().embed_suffix(noisy_actions, timestep)
        if self._expert_input_guidance is not None:
            embs = embs + self._expert_input_guidance.to(embs.dtype)
        return embs, pad_masks, att_masks, adarms_cond

    @contextmanager
    def expert_input_guidance(self, guidance: torch.Tensor) -> Iterator[None]:
        """Every ``embed_suffix`` inside the block adds ``guidance`` to the expert's input tokens."""
        if self._expert_input_guidance is not None:
            raise RuntimeError("expert_input_guidance blocks do not nest")
        self._expert_input_guidance = guidance
        try:
            yield
        finally:
            self._expert_input_guidance = None

    def _init_small(self, config: TorlReferenceConfig) -> None:
        nn.Module.__init__(self)
        self.config = config
        self.rtc_processor = None
        vocab = offline_tokenizer_vocab_size() if config.tokenizer == "torl_offline" else PI05_VOCAB_SIZE
        vlm_hf, expert_hf = small_hf_configs(config, vocab)
        self.paligemma_with_expert = SmallPaliGemmaWithExpertModel(
            vlm_hf,
            expert_hf,
            precision=config.dtype,
            freeze_vision_encoder=config.freeze_vision_encoder,
            train_expert_only=config.train_expert_only,
            patch_embedding=config.small_patch_embedding,
        )
        width = config.small_expert_width
        self.action_in_proj = nn.Linear(config.max_action_dim, width)
        self.action_out_proj = nn.Linear(width, config.max_action_dim)
        self.time_mlp_in = nn.Linear(width, width)
        self.time_mlp_out = nn.Linear(width, width)
        self.gradient_checkpointing_enabled = False

    @property
    def vlm_width(self) -> int:
        return self.paligemma_with_expert.paligemma.config.text_config.hidden_size

    @property
    def expert_width(self) -> int:
        return self.action_in_proj.out_features


def state_bin_token_ids(tokenizer_name: str) -> list[int]:
    """Token id of each state bin " k" as pi0.5's prompt writes it ("State: 0 12 255;")."""
    from transformers import AutoTokenizer

    from .processor_torl_reference import resolve_tokenizer_name

    tokenizer = AutoTokenizer.from_pretrained(resolve_tokenizer_name(tokenizer_name))
    ids = []
    for k in range(STATE_BINS):
        encoded = tokenizer(f" {k}", add_special_tokens=False)["input_ids"]
        if len(encoded) != 1:
            raise ValueError(
                f"--policy.state_token_init=ordinal needs one token per state bin, but tokenizer "
                f"'{tokenizer_name}' writes ' {k}' as {len(encoded)} tokens"
            )
        ids.append(encoded[0])
    return ids


def ordinal_embedding(num_bins: int, dim: int, std: float) -> torch.Tensor:
    """(num_bins, dim) rows, sin/cos of the bin value at geometric frequencies, element std ``std``.

    Periods run from ~4 x the bin range (neighbours nearly equal) down to ~4 bins (each bin distinguishable), so
    a row's dot product with its neighbours falls off smoothly with the distance in bins.
    """
    value = torch.arange(num_bins, dtype=torch.float64) / (num_bins - 1)
    freqs = math.pi * torch.logspace(math.log10(0.5), math.log10(num_bins / 2), dim // 2, dtype=torch.float64)
    angles = value[:, None] * freqs[None]
    rows = torch.cat([angles.sin(), angles.cos()], dim=-1) * (std * math.sqrt(2))
    if dim % 2:
        rows = torch.cat([rows, torch.zeros(num_bins, 1, dtype=rows.dtype)], dim=-1)
    return rows.float()


# --- pi0.5 checkpoint key mapping -----------------------------------------------------------------------


def pi05_checkpoint_to_backbone_keys(state_dict: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Map a pi0.5 checkpoint (openpi-converted or LeRobot ``pi05_base``) to ``TorlBackbone`` key names.

    The same renames LeRobot's ``PI05Policy._fix_pytorch_state_dict_keys`` does (``action_time_mlp_*`` ->
    ``time_mlp_*``, ``lm_head`` -> tied ``embed_tokens``, drop ``state_proj``), plus stripping the ``model.``
    prefix LeRobot's policy wrapper adds.
    """
    out: dict[str, torch.Tensor] = {}
    for key, value in state_dict.items():
        key = key.removeprefix("model.")
        if key.startswith("state_proj."):
            continue  # pi0 only; pi0.5 tokenizes the state
        key = re.sub(r"^action_time_mlp_(in|out)\.", r"time_mlp_\1.", key)
        out[key] = value
    # PaliGemma ties lm_head to embed_tokens; safetensors stores one of the pair (pi05_base: embed_tokens).
    head, embed = TIED_VLM_KEYS
    if head in out and embed not in out:
        out[embed] = out[head]
    elif embed in out and head not in out:
        out[head] = out[embed]
    return out


TIED_VLM_KEYS = (
    "paligemma_with_expert.paligemma.lm_head.weight",
    "paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight",
)


class BackboneKeyMismatchError(RuntimeError):
    pass


def check_backbone_keys(
    backbone: nn.Module,
    checkpoint_keys: set[str],
    source: str,
    shapes: dict[str, tuple[int, ...]] | None = None,
) -> None:
    """Raise ``BackboneKeyMismatchError`` naming the keys when mapped checkpoint keys do not equal the backbone's."""
    model_state = backbone.state_dict()
    expected = set(model_state)
    missing = sorted(expected - checkpoint_keys)
    unexpected = sorted(checkpoint_keys - expected)
    wrong_shape = []
    if shapes:
        wrong_shape = [
            f"{k}: checkpoint {shapes[k]} vs model {tuple(model_state[k].shape)}"
            for k in sorted(expected & checkpoint_keys)
            if tuple(shapes[k]) != tuple(model_state[k].shape)
        ]
    if missing or unexpected or wrong_shape:

        def show(items):
            return "\n    ".join(items[:10]) + (
                f"\n    ... and {len(items) - 10} more" if len(items) > 10 else ""
            )

        raise BackboneKeyMismatchError(
            f"pi0.5 backbone weights from {source} do not match --policy.backbone (strict loading):\n"
            f"  missing ({len(missing)}):\n    {show(missing)}\n  unexpected ({len(unexpected)}):\n    {show(unexpected)}\n"
            f"  wrong shape ({len(wrong_shape)}):\n    {show(wrong_shape)}"
        )


def resolve_safetensors(path_or_repo: str) -> Path:
    """A local dir/file, or a Hub repo already in the local cache (never downloads in offline mode)."""
    path = Path(path_or_repo).expanduser()
    if path.is_file():
        return path
    if path.is_dir():
        file = path / "model.safetensors"
        if not file.is_file():
            raise FileNotFoundError(
                f"--policy.pretrained_backbone={path_or_repo}: no model.safetensors in {path}"
            )
        return file
    from huggingface_hub import hf_hub_download

    try:
        return Path(hf_hub_download(path_or_repo, "model.safetensors"))
    except Exception as exc:  # noqa: BLE001 - re-raised with the flag named
        raise FileNotFoundError(
            f"--policy.pretrained_backbone={path_or_repo}: not a local path and could not be fetched from the Hub "
            f"({type(exc).__name__}: {exc})"
        ) from exc


def load_pretrained_backbone(backbone: TorlBackbone, path_or_repo: str) -> None:
    """Load pi0.5 weights into ``backbone`` strictly: any missing, unexpected or mis-shaped key raises."""
    from safetensors.torch import load_file

    file = resolve_safetensors(path_or_repo)
    state = pi05_checkpoint_to_backbone_keys(load_file(str(file)))
    check_backbone_keys(backbone, set(state), str(file), {k: tuple(v.shape) for k, v in state.items()})
    backbone.load_state_dict(state, strict=True)
    logger.info("loaded %d pi0.5 backbone tensors from %s", len(state), file)
