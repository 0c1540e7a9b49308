"""TORL-VLA Stage I reference policy (the paper's Stage I, appendix A.3.2) on LeRobot's pi0.5, plus its baselines (A.3.1).

What is LeRobot's and what is ours:
- LeRobot (reused unchanged): ``PI05Pytorch.embed_prefix``/``embed_suffix``/``denoise_step``, the joint-attention
  ``PaliGemmaWithExpertModel.forward``, adaRMS time conditioning, mask helpers, ``euler_integrate`` over the
  prefix KV cache, ``PI05Policy._preprocess_images``/``select_action`` queueing.
- Ours: the wrench guidance G_t (``wrench_modules.WrenchGuidance``), the joint action+wrench flow variable,
  delta-chunk actions, the masked loss with lambda_w, strict pi0.5 weight loading, ``reference_query``; and two
  ladder switches that are not the paper's: a continuous state input to the expert (``state_to_expert``) and a
  one-pass L1 regression objective (``action_objective=regression``).

Where the guidance enters [a decision where the paper is silent, docs/reference.md]: with the paper-literal
``wrench_injection=velocity``, S is the action expert's final (normed) hidden states and G_t is added before the
joint head: v = action_out_proj(S + G_t). Since the head is linear this equals ``denoise_step(...) + G_t W_out^T``,
so LeRobot's sampler and KV cache run unchanged and G_t (which depends on the observation only) is computed once
per query. ``wrench_injection=expert_input`` adds G_t to the expert's input tokens instead (``TorlBackbone.embed_suffix``),
so the expert's layers combine it with the noisy chunk and the flow time; it too is computed once per query.

The joint variable lives in pi0.5's padded 32-dim action slot: dims 0..6 = delta action chunk (normalised),
dims 7..18 = future wrench residuals (w_{t+k} - w_t) / std. The pi0.5 ``action_in_proj``/``action_out_proj``
are therefore the joint input/output heads and their checkpoint keys load unchanged.
"""

from __future__ import annotations

import builtins
import logging
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.configs import NormalizationMode
from lerobot.policies.act.modeling_act import ACTTemporalEnsembler
from lerobot.policies.common.flow_matching import euler_integrate
from lerobot.policies.common.vla_utils import make_att_2d_masks, pad_vector, prepare_attention_masks_4d
from lerobot.policies.pi05.modeling_pi05 import PI05Policy
from lerobot.policies.pretrained import PreTrainedPolicy, T
from lerobot.utils.constants import ACTION, OBS_LANGUAGE_ATTENTION_MASK, OBS_LANGUAGE_TOKENS, OBS_STATE
from torch import Tensor, nn

from lerobot_torl.data.processor_steps import (
    WRENCH_FUTURE_RESIDUAL,
    WRENCH_FUTURE_RESIDUAL_IS_PAD,
    WRENCH_HISTORY,
    register_training_dataset,
)
from lerobot_torl.data.schema import GRIPPER_INDEX, PAD_NORMAL_INDICES, PAD_SHEAR_INDICES
from lerobot_torl.data.wrench import WrenchHistoryBuffer, centred_history, squeeze_frames

from .backbone import TorlBackbone, load_pretrained_backbone
from .configuration_torl_reference import STATE_DIM, WRENCH_KEY, TorlReferenceConfig
from .processor_torl_reference import check_dataset_fps  # also registers torl_tokenizer_processor for loading
from .wrench_modules import WrenchGuidance

logger = logging.getLogger(__name__)


@dataclass
class ReferenceOutputs:
    """Everything one reference-model query yields (one VLA forward; Stage II reuses it, paper App. A.3, docs/online.md).

    Shapes: B batch, H = chunk_size, N prefix length, d_vl VLM width. ``None`` where the variant lacks it.
    """

    actions: Tensor  # (B, H, 7) absolute targets, normalised as LeRobot's postprocessor expects
    actions_absolute: Tensor  # (B, H, 7) absolute targets in rad / m
    wrench_residual: Tensor | None  # (B, H, 12) predicted w_{t+k} - w_t in N / N·m
    wrench_future: Tensor | None  # (B, H, 12) predicted absolute w_{t+k} in N / N·m (residual + w_t)
    wrench_residual_normalised: Tensor | None  # (B, H, 12) the same residual in dataset-std units
    prefix_hidden: Tensor  # (B, N, d_vl) final VLM prefix hidden states P_t
    prefix_valid: Tensor  # (B, N) bool, False on padding
    prefix_pooled: Tensor  # (B, d_vl) masked mean of P_t
    wrench_token: Tensor | None  # (B, d_vl) z_tac
    z_vla: Tensor | None  # (B, d_vl) compact VLA token (needs a trained token encoder)


def _mode(value) -> NormalizationMode:
    return value if isinstance(value, NormalizationMode) else NormalizationMode(value)


def affine_from_stats(stats: dict | None, key: str, mode, dim: int) -> tuple[Tensor, Tensor]:
    """(scale, offset) with raw = normalised * scale + offset, exactly LeRobot's inverse normalisation."""
    nan = torch.full((dim,), float("nan"))
    if not stats or key not in stats:
        return nan, nan.clone()
    entry = {
        k: torch.as_tensor(np.asarray(v), dtype=torch.float32).reshape(-1)
        for k, v in stats[key].items()
        if k in ("mean", "std", "min", "max", "q01", "q99", "q10", "q90")
    }
    mode = _mode(mode)

    def span(lo, hi):
        d = entry[hi] - entry[lo]
        return torch.where(d == 0, torch.full_like(d, 1e-8), d) / 2.0

    try:
        if mode is NormalizationMode.IDENTITY:
            return torch.ones(dim), torch.zeros(dim)
        if mode is NormalizationMode.MEAN_STD:
            return entry["std"], entry["mean"]
        if mode is NormalizationMode.MIN_MAX:
            return span("min", "max"), entry["min"] + span("min", "max")
        if mode is NormalizationMode.QUANTILES:
            return span("q01", "q99"), entry["q01"] + span("q01", "q99")
        if mode is NormalizationMode.QUANTILE10:
            return span("q10", "q90"), entry["q10"] + span("q10", "q90")
    except KeyError as exc:
        raise KeyError(
            f"dataset stats for '{key}' lack '{exc.args[0]}' needed by {mode.value} normalisation"
        ) from None
    raise ValueError(f"unsupported normalisation mode {mode} for '{key}'")


class TorlReferencePolicy(PI05Policy):
    """``--policy.type=torl_reference``: the wrench-aware pi0.5 reference model and its baselines."""

    config_class = TorlReferenceConfig
    name = "torl_reference"

    def __init__(self, config: TorlReferenceConfig, dataset_stats: dict | None = None, **kwargs):
        PreTrainedPolicy.__init__(self, config)  # PI05Policy.__init__ would build the fixed-size backbone
        config.validate_features()
        self.config = config
        self.init_rtc_processor()
        self.model = TorlBackbone(config)
        self.model.rtc_processor = self.rtc_processor
        if config.gradient_checkpointing:
            self.model.gradient_checkpointing_enable()
        self.guidance = None
        if config.uses_wrench:
            self.guidance = WrenchGuidance(config, self.model.vlm_width, self.model.expert_width)
        # outside the backbone, so pi0.5 checkpoints still load strictly into it
        self.expert_state_proj = (
            nn.Linear(STATE_DIM, self.model.expert_width) if config.state_to_expert else None
        )
        if not config.late_fusion_effective:
            self._freeze_unread_prefix_tail()
        self._register_stats(dataset_stats)
        dataset_meta = kwargs.get("dataset_meta")
        if config.delta_scale == "per_horizon":
            # (H, 7): filled from the training dataset here, read from the checkpoint when loaded
            self.register_buffer("delta_unit", torch.full((config.chunk_size, STATE_DIM), float("nan")))
            if getattr(dataset_meta, "root", None) is not None:
                self.delta_unit.copy_(
                    per_horizon_delta_std(dataset_meta.root, config.chunk_size, self.action_scale)
                )
        if config.uses_wrench and getattr(dataset_meta, "root", None) is not None:
            # lerobot-train: the wrench windows come from the dataset being trained on, also when the
            # preprocessor is loaded from a checkpoint trained elsewhere (fine-tuning, resume).
            check_dataset_fps(dataset_meta.fps, config)
            register_training_dataset(dataset_meta.root, dataset_meta.fps)
        logger.info(
            "torl_reference: backbone=%s fusion=%s tokenizer=%s joint_dim=%d wrench params=%d",
            config.backbone,
            config.fusion,
            config.tokenizer,
            config.joint_dim,
            sum(p.numel() for p in self.guidance.parameters()) if self.guidance is not None else 0,
        )
        if config.pretrained_backbone and not config.pretrained_path:
            load_pretrained_backbone(self.model, config.pretrained_backbone)
        self._init_weight_average()
        if next(self.parameters()).device.type != "meta":
            self.to(config.device)
        self.reset()

    def _freeze_unread_prefix_tail(self) -> None:
        """Freeze the VLM weights whose output nothing reads when P_t is not fused.

        The action expert reads only the prefix keys/values of each layer, so the last VLM layer's query and
        attention output projections, MLP, post-attention norm and the final norm never change the loss in pi0.5
        (LeRobot runs DDP with find_unused_parameters=True for this; the joint pass gives the query projection a
        zero gradient, the prefix-then-suffix pass of ``wrench_injection=expert_input`` none). Freezing them
        changes no output and leaves no unused trainable parameter.
        """
        language_model = self.model.paligemma_with_expert.paligemma.model.language_model
        last = language_model.layers[-1]
        unread = (last.self_attn.q_proj, last.self_attn.o_proj, last.mlp, last.post_attention_layernorm)
        for module in (*unread, language_model.norm):
            for p in module.parameters():
                p.requires_grad_(False)

    # --- weight average (config.ema_decay; openpi's EMA) ------------------------------------------------------

    def _init_weight_average(self) -> None:
        """One buffer per trainable weight under ``ema.``, saved with the checkpoint; starts at the initial weights."""
        # the trained weights, held aside while the average acts (eval mode)
        self._trained_weights: dict[str, Tensor] | None = None
        self._averaged_names: tuple[str, ...] = ()
        if self.config.ema_decay is None:
            return
        trainable = [(n, p) for n, p in self.named_parameters() if p.requires_grad]
        self._averaged_names = tuple(n for n, _ in trainable)
        self.ema = nn.Module()
        self.ema.register_buffer("updates", torch.zeros((), dtype=torch.long))
        for name, param in trainable:
            self.ema.register_buffer(_ema_key(name), param.detach().clone())

    def _averaged_pairs(self) -> tuple[list[Tensor], list[Tensor]]:
        params = dict(self.named_parameters())
        return [params[n] for n in self._averaged_names], [
            getattr(self.ema, _ema_key(n)) for n in self._averaged_names
        ]

    @torch.no_grad()
    def update(self) -> None:
        """Called by lerobot-train after every optimiser step: average <- d * average + (1 - d) * weights, with
        d = min(ema_decay, (1 + n) / (10 + n)) after n updates, so a randomly initialised start is forgotten within
        the first steps (the warm-up of timm's and diffusers' EMA; openpi averages from pretrained weights)."""
        if self.config.ema_decay is None:
            return
        if self._trained_weights is not None:
            raise RuntimeError(
                "torl_reference.update() in eval mode would average the averaged weights; call train()"
            )
        n = int(self.ema.updates)
        decay = min(self.config.ema_decay, (1 + n) / (10 + n))
        weights, averages = self._averaged_pairs()
        torch._foreach_lerp_(averages, [w.detach() for w in weights], 1.0 - decay)
        self.ema.updates += 1

    @torch.no_grad()
    def _act_with_average(self, on: bool) -> None:
        """Swap the average in (on) or the trained weights back; a no-op when already so (train() runs every step)."""
        if on == (self._trained_weights is not None):
            return
        weights, averages = self._averaged_pairs()
        if on:
            self._trained_weights = {
                n: w.detach().clone() for n, w in zip(self._averaged_names, weights, strict=True)
            }
            torch._foreach_copy_(weights, averages)
        else:
            torch._foreach_copy_(weights, [self._trained_weights[n] for n in self._averaged_names])
            self._trained_weights = None

    def train(self, mode: bool = True):
        """Eval mode acts with the averaged weights (``ema_decay``), train mode trains the others."""
        if self.config.ema_decay is not None:
            self._act_with_average(not mode)
        return super().train(mode)

    def _save_pretrained(self, save_directory: Path, state_dict: dict[str, Tensor] | None = None) -> None:
        """A checkpoint always holds the trained weights (and their average), also when saved in eval mode."""
        acting_with_average = self._trained_weights is not None
        self._act_with_average(False)
        try:
            super()._save_pretrained(save_directory, state_dict)
        finally:
            self._act_with_average(acting_with_average)

    @classmethod
    def _load_as_safetensor(cls, model: T, model_file: str, map_location: str, strict: bool) -> T:
        """A checkpoint trained without ``ema_decay`` loads into a policy with it (fine-tuning with an average):
        every other key strictly, and the average starts at the loaded weights."""
        from safetensors import safe_open

        with safe_open(model_file, framework="pt") as f:
            has_average = any(k.startswith("ema.") for k in f.keys())  # noqa: SIM118 (safe_open has no __iter__)
        if model.config.ema_decay is None or has_average:
            return super()._load_as_safetensor(model, model_file, map_location, strict)
        from lerobot.utils.device_utils import resolve_safetensors_device
        from safetensors.torch import load_file

        weights = load_file(model_file, device=resolve_safetensors_device(map_location))
        missing, unexpected = model.load_state_dict(weights, strict=False)
        left = [k for k in missing if not k.startswith("ema.")]
        if strict and (left or unexpected):
            raise RuntimeError(f"{model_file}: missing keys {left}, unexpected keys {unexpected}")
        with torch.no_grad():
            weights, averages = model._averaged_pairs()
            torch._foreach_copy_(averages, weights)
        return model

    # --- statistics (saved with the checkpoint, so evaluation needs no dataset) ----------------------------

    def _register_stats(self, stats: dict | None) -> None:
        mapping = self.config.normalization_mapping
        for name, key, kind, dim in (
            ("action", ACTION, "ACTION", STATE_DIM),
            ("state", OBS_STATE, "STATE", STATE_DIM),
            ("wrench", WRENCH_KEY, "ENV", self.config.wrench_dim),
        ):
            scale, offset = affine_from_stats(stats, key, mapping.get(kind, NormalizationMode.IDENTITY), dim)
            self.register_buffer(f"{name}_scale", scale)
            self.register_buffer(f"{name}_offset", offset)

    def _check_stats(self, *names: str) -> None:
        for name in names:
            if torch.isnan(getattr(self, f"{name}_scale")).any():
                raise RuntimeError(
                    f"torl_reference has no dataset statistics for '{name}' (built without dataset_stats and not "
                    "loaded from a checkpoint); build it through make_policy(cfg, ds_meta=...) or from_pretrained"
                )

    # --- delta chunks (paper App. A.2, docs/dataset.md) -----------------------------------------------------

    def _state_raw(self, state: Tensor) -> Tensor:
        return state[..., :STATE_DIM] * self.state_scale + self.state_offset

    def _action_raw(self, actions: Tensor) -> Tensor:
        """Normalised absolute chunk (B, H, 7) -> rad / m."""
        return actions * self.action_scale + self.action_offset

    def _absolute_dims(self) -> Tensor:
        """(7,) bool: the dimensions modelled as absolute commands, not deltas (``config.joint_delta``,
        ``config.gripper_delta``)."""
        absolute = torch.full((STATE_DIM,), not self.config.joint_delta, device=self.action_scale.device)
        absolute[GRIPPER_INDEX] = not self.config.gripper_delta
        return absolute

    def _delta_unit(self, horizon: int) -> Tensor:
        """(7,) or (horizon, 7): what one unit of the delta chunk is in rad / m (``config.delta_scale``); an absolute
        dimension's unit is the action's normalisation scale."""
        if self.config.delta_scale == "action":
            return self.action_scale
        if torch.isnan(self.delta_unit).any():
            raise RuntimeError(
                "torl_reference with --policy.delta_scale=per_horizon has no delta statistics (built "
                "without dataset_meta and not loaded from a checkpoint)"
            )
        return torch.where(self._absolute_dims(), self.action_scale, self.delta_unit[:horizon])

    def _delta_origin(self, state: Tensor) -> Tensor:
        """(B, 1, 7) rad / m the chunk is measured from: the query state, the action's centre on an absolute dim."""
        return torch.where(self._absolute_dims(), self.action_offset, self._state_raw(state))[:, None]

    def to_delta(self, actions: Tensor, state: Tensor) -> Tensor:
        """Normalised absolute chunk (B, H, 7) -> delta chunk relative to the query state (``config.delta_scale``);
        with ``gripper_delta=False`` the gripper channel is its normalised absolute command."""
        self._check_stats("action", "state")
        raw = self._action_raw(actions)
        return (raw - self._delta_origin(state)) / self._delta_unit(actions.shape[1])

    def from_delta(self, delta: Tensor, state: Tensor) -> tuple[Tensor, Tensor]:
        """Delta chunk -> (normalised absolute chunk, absolute chunk in rad / m)."""
        self._check_stats("action", "state")
        raw = delta * self._delta_unit(delta.shape[1]) + self._delta_origin(state)
        return (raw - self.action_offset) / self.action_scale, raw

    # --- wrench input ------------------------------------------------------------------------------------

    def reset(self):
        super().reset()
        self._wrench_buffer = WrenchHistoryBuffer(
            self.config.control_fps, self.config.wrench_history_len, self.config.wrench_history_window_s
        )
        self._buffer_batch = None
        self._chunk_shear = None  # the pads' shear when the queued chunk was planned (shear re-planning)
        coeff = self.config.temporal_ensemble_coeff
        self._temporal_ensembler = (
            None if coeff is None else ACTTemporalEnsembler(coeff, self.config.chunk_size)
        )

    @staticmethod
    def current_wrench(batch: dict[str, Tensor]) -> Tensor:
        """Normalised w_t as (B, 12); LeRobot's AddBatchDimension step leaves an unbatched (12,) wrench as is."""
        wrench = batch[WRENCH_KEY].float()
        return wrench.unsqueeze(0) if wrench.dim() == 1 else wrench

    def observe_wrench(self, batch: dict[str, Tensor]) -> None:
        """Push this control step's normalised ``observation.wrench`` into the rolling history (deployment).

        ``select_action`` calls it every step; code that calls ``predict_action_chunk``/``reference_query``
        directly either calls it every control step or passes ``observation.wrench_history`` itself.
        """
        if self.guidance is None or WRENCH_KEY not in batch:
            return
        wrench = self.current_wrench(batch).detach().cpu().numpy()
        if self._buffer_batch is not None and wrench.shape[0] != self._buffer_batch:
            raise ValueError(
                f"batch size changed from {self._buffer_batch} to {wrench.shape[0]} without policy.reset()"
            )
        self._buffer_batch = wrench.shape[0]
        self._wrench_buffer.push(wrench)

    def wrench_window(self, batch: dict[str, Tensor]) -> Tensor:
        """The encoder input: centred history (B, J, 12) or, without the history token, w_t (B, 1, 12)."""
        if WRENCH_KEY not in batch:
            raise KeyError(
                f"--policy.fusion={self.config.fusion} needs '{WRENCH_KEY}' in the batch; got {sorted(batch)}"
            )
        if not self.config.history_token_effective:
            return self.current_wrench(batch).unsqueeze(1)
        if WRENCH_HISTORY in batch:
            history = batch[WRENCH_HISTORY].float()
        else:
            if self.training:
                raise KeyError(
                    f"training batch lacks '{WRENCH_HISTORY}': the preprocessor's torl_wrench_windows step did not "
                    "run (is the batch missing 'index', or was the step built without dataset_root?)"
                )
            if len(self._wrench_buffer) == 0:
                self.observe_wrench(batch)
            samples, _ = self._wrench_buffer.history()
            current = self.current_wrench(batch).detach().cpu().numpy()
            history = torch.from_numpy(
                np.ascontiguousarray(centred_history(samples, current), dtype=np.float32)
            )
        device = batch[WRENCH_KEY].device
        if history.shape[1:] != (self.config.wrench_history_len, self.config.wrench_dim):
            raise ValueError(
                f"'{WRENCH_HISTORY}' must be (B, {self.config.wrench_history_len}, "
                f"{self.config.wrench_dim}), got {tuple(history.shape)}"
            )
        return history.to(device)

    def _guidance(self, prefix: Tensor, prefix_valid: Tensor, batch) -> tuple[Tensor | None, Tensor | None]:
        """(G_t (B, H, d_ae), z_tac (B, 1, d_vl)) or (None, None) for fusion=none."""
        if self.guidance is None:
            return None, None
        return self.guidance(prefix.float(), prefix_valid, self.wrench_window(batch))

    def _expert_input(self, batch: dict[str, Tensor], guidance: Tensor | None):
        """Context that adds (B, H, d_ae) to the expert's input tokens in every ``embed_suffix`` inside it: G_t with
        ``wrench_injection=expert_input``, plus the projected continuous state with ``state_to_expert`` (noised
        by ``state_to_expert_noise`` and dropped per sample by ``state_to_expert_dropout``, both in training only)."""
        parts = []
        if guidance is not None and self.config.wrench_injection_effective == "expert_input":
            parts.append(guidance)
        if self.expert_state_proj is not None:
            state = batch[OBS_STATE].float()
            if self.training and self.config.state_to_expert_noise > 0:
                state = state + self.config.state_to_expert_noise * torch.randn_like(state)
            state = self.expert_state_proj(state)
            if self.training and self.config.state_to_expert_dropout > 0:
                kept = (
                    torch.rand(state.shape[0], 1, device=state.device) >= self.config.state_to_expert_dropout
                )
                state = state * kept.to(state.dtype)
            parts.append(state[:, None].expand(-1, self.config.chunk_size, -1))
        return self.model.expert_input_guidance(sum(parts)) if parts else nullcontext()

    def _as_velocity(self, guidance: Tensor) -> Tensor:
        """G_t W_out^T padded to max_action_dim: the velocity offset of ``wrench_injection=velocity``."""
        return F.linear(guidance, self.model.action_out_proj.weight.float())

    # --- training ---------------------------------------------------------------------------------------

    def joint_target(self, batch: dict[str, Tensor]) -> Tensor:
        """Flow-matching target x (B, H, max_action_dim): [delta actions | future wrench residuals | 0-pad]."""
        parts = [self.to_delta(batch[ACTION].float(), batch[OBS_STATE].float())]
        if self.config.predict_future_wrench_effective:
            if WRENCH_FUTURE_RESIDUAL not in batch:
                raise KeyError(
                    f"training batch lacks '{WRENCH_FUTURE_RESIDUAL}' (the torl_wrench_windows step adds it)"
                )
            residual = batch[WRENCH_FUTURE_RESIDUAL].float()
            if residual.shape[1] != self.config.chunk_size:
                raise ValueError(
                    f"'{WRENCH_FUTURE_RESIDUAL}' has horizon {residual.shape[1]}, chunk_size is "
                    f"{self.config.chunk_size}"
                )
            parts.append(residual)
        return pad_vector(torch.cat(parts, dim=-1), self.config.max_action_dim)

    def flow_losses(self, batch, x: Tensor, noise: Tensor, time: Tensor) -> Tensor:
        """Per-element squared error (B, H, max_action_dim) of the velocity at x_s = s*noise + (1-s)*x."""
        s = time[:, None, None]
        x_t = s * noise + (1 - s) * x
        u_t = noise - x
        if self.config.wrench_injection_effective == "expert_input":
            return self._element_loss(u_t, self._expert_input_velocity(batch, x_t, time))
        images, img_masks = self._preprocess_images(batch)
        tokens, masks = batch[OBS_LANGUAGE_TOKENS], batch[OBS_LANGUAGE_ATTENTION_MASK]
        model = self.model
        prefix_embs, prefix_pad, prefix_att = model.embed_prefix(images, img_masks, tokens, masks)
        with self._expert_input(batch, None):  # G_t is read from this pass's prefix output: velocity only
            suffix_embs, suffix_pad, suffix_att, adarms_cond = model.embed_suffix(x_t, time)
        if (
            model.paligemma_with_expert.paligemma.model.language_model.layers[0].self_attn.q_proj.weight.dtype
            == torch.bfloat16
        ):
            suffix_embs = suffix_embs.to(dtype=torch.bfloat16)
            prefix_embs = prefix_embs.to(dtype=torch.bfloat16)
        pad_masks = torch.cat([prefix_pad, suffix_pad], dim=1)
        att_masks = torch.cat([prefix_att, suffix_att], dim=1)
        att_4d = prepare_attention_masks_4d(make_att_2d_masks(pad_masks, att_masks))
        position_ids = torch.cumsum(pad_masks, dim=1) - 1

        def joint_pass(prefix_embs, suffix_embs, att_4d, position_ids, adarms_cond):
            # LeRobot's PI05Pytorch.forward discards the prefix output; the wrench fusion needs it.
            (prefix_out, suffix_out), _ = model.paligemma_with_expert.forward(
                attention_mask=att_4d,
                position_ids=position_ids,
                past_key_values=None,
                inputs_embeds=[prefix_embs, suffix_embs],
                use_cache=False,
                adarms_cond=[None, adarms_cond],
            )
            return prefix_out, suffix_out

        prefix_out, suffix_out = model._apply_checkpoint(
            joint_pass, prefix_embs, suffix_embs, att_4d, position_ids, adarms_cond
        )
        v_t = model.action_out_proj(suffix_out[:, -self.config.chunk_size :].to(torch.float32))
        guidance, _ = self._guidance(prefix_out, prefix_pad, batch)
        if guidance is not None:
            v_t = v_t + self._as_velocity(guidance)
        return self._element_loss(u_t, v_t)

    def _element_loss(self, target: Tensor, prediction: Tensor) -> Tensor:
        """Per-element loss (B, H, max_action_dim): the flow's squared velocity error, or for
        ``action_objective=regression`` the absolute error of the one-pass prediction (ACT's L1)."""
        if self.config.action_objective == "regression":
            return F.l1_loss(prediction, target, reduction="none")
        return F.mse_loss(prediction, target, reduction="none")

    @staticmethod
    def _regression_input(shape: tuple[int, ...], device) -> tuple[Tensor, Tensor]:
        """(noise, time) of ``action_objective=regression``: zero noise at flow time 1, so x_1 = 0 and the target
        velocity u = noise - x is -x; one Euler step from 0 (dt = -1) then returns the prediction itself."""
        return torch.zeros(shape, device=device), torch.ones(shape[0], dtype=torch.float32, device=device)

    def _expert_input_velocity(self, batch, x_t: Tensor, time: Tensor) -> Tensor:
        """v(x_s, s) with G_t on the expert's input tokens: the prefix pass first (G_t reads its output), then
        LeRobot's ``denoise_step`` over the prefix KV cache, as at inference (the same attention as the joint pass)."""
        prefix, valid, past_key_values = self.prefix_features(batch)
        guidance, _ = self._guidance(prefix, valid, batch)
        with self._expert_input(batch, guidance):
            return self.model.denoise_step(
                prefix_pad_masks=valid, past_key_values=past_key_values, x_t=x_t, timestep=time
            )

    def forward(
        self,
        batch: dict[str, Tensor],
        reduction: str = "mean",
        noise: Tensor | None = None,
        time: Tensor | None = None,
    ) -> tuple[Tensor, dict]:
        """L = masked mean action MSE + lambda_w * masked mean future-wrench MSE (paper App. A.3, docs/reference.md).

        With ``action_objective=regression`` the terms are L1 errors of the one-pass prediction and ``noise`` /
        ``time`` are ignored."""
        x = self.joint_target(batch)
        if self.config.action_objective == "regression":
            noise, time = self._regression_input(x.shape, x.device)
        noise = self.model.sample_noise(x.shape, x.device) if noise is None else noise
        time = self.model.sample_time(x.shape[0], x.device) if time is None else time
        losses = self.flow_losses(batch, x, noise, time)
        action_valid = (
            ~batch["action_is_pad"]
            if "action_is_pad" in batch
            else torch.ones(losses.shape[:2], dtype=torch.bool, device=x.device)
        )
        action_loss = _masked_mean(losses[..., :STATE_DIM], action_valid)
        per_sample = action_loss
        loss_dict = {"action_loss": action_loss.mean().item()}
        if self.config.predict_future_wrench_effective:
            wrench_valid = (
                ~batch[WRENCH_FUTURE_RESIDUAL_IS_PAD]
                if WRENCH_FUTURE_RESIDUAL_IS_PAD in batch
                else torch.ones_like(action_valid)
            )
            wrench_loss = _masked_mean(
                losses[..., STATE_DIM : STATE_DIM + self.config.wrench_dim], wrench_valid
            )
            per_sample = per_sample + self.config.lambda_w * wrench_loss
            loss_dict["wrench_loss"] = wrench_loss.mean().item()
        if self.config.squeeze_loss_weight != 1.0:
            squeeze = self.squeeze_frames(batch)
            per_sample = per_sample * torch.where(squeeze, self.config.squeeze_loss_weight, 1.0)
            loss_dict["squeeze_share"] = squeeze.float().mean().item()
        if self.guidance is not None and self.guidance.alpha is not None:
            loss_dict["bypass_alpha"] = self.guidance.alpha.item()
        loss_dict["loss"] = per_sample.mean().item()
        if reduction == "none":
            return per_sample, loss_dict
        return per_sample.mean(), loss_dict

    def squeeze_frames(self, batch: dict[str, Tensor]) -> Tensor:
        """(B,) True at a squeeze frame (``lerobot_torl.data.wrench.squeeze_frames``, the chunk's command
        ``n_action_steps`` ahead), the samples ``config.squeeze_loss_weight`` weighs."""
        if WRENCH_KEY not in batch:
            raise KeyError(
                f"--policy.squeeze_loss_weight={self.config.squeeze_loss_weight} finds squeeze frames by the "
                f"fingertip wrench; the batch has no '{WRENCH_KEY}' (got {sorted(batch)})"
            )
        self._check_stats("action")
        gripper = self._action_raw(batch[ACTION].float())[..., GRIPPER_INDEX]
        ahead = min(self.config.n_action_steps, gripper.shape[1] - 1)
        return squeeze_frames(
            gripper[:, 0],
            gripper[:, ahead],
            self.pad_normal_force(batch),
            self.config.contact_force_threshold,
        )

    # --- inference ---------------------------------------------------------------------------------------

    def prefix_features(self, batch: dict[str, Tensor]):
        """(P_t (B, N, d_vl), valid (B, N), KV cache) from one VLM prefix pass, as pi0.5's sampler runs it."""
        images, img_masks = self._preprocess_images(batch)
        tokens, masks = batch[OBS_LANGUAGE_TOKENS], batch[OBS_LANGUAGE_ATTENTION_MASK]
        pwe = self.model.paligemma_with_expert
        prefix_embs, prefix_pad, prefix_att = self.model.embed_prefix(images, img_masks, tokens, masks)
        att_4d = prepare_attention_masks_4d(make_att_2d_masks(prefix_pad, prefix_att))
        position_ids = torch.cumsum(prefix_pad, dim=1) - 1
        pwe.paligemma.model.language_model.config._attn_implementation = "eager"  # noqa: SLF001 - as pi05 does
        (prefix_out, _), past_key_values = pwe.forward(
            attention_mask=att_4d,
            position_ids=position_ids,
            past_key_values=None,
            inputs_embeds=[prefix_embs, None],
            use_cache=True,
        )
        return prefix_out, prefix_pad, past_key_values

    @torch.no_grad()
    def reference_query(
        self, batch: dict[str, Tensor], noise: Tensor | None = None, token_encoder=None, **rtc_kwargs
    ) -> ReferenceOutputs:
        """One reference-model query: action chunk, future wrench and the features Stage II reuses.

        ``batch`` is a preprocessed batch (after the policy preprocessor). ``noise`` (B, H, max_action_dim)
        fixes the flow's starting point (same noise -> same output; ignored by ``action_objective=regression``).
        ``token_encoder`` (a trained, frozen ``VLATokenEncoder``) adds z_vla.
        """
        self.eval()
        prefix, valid, past_key_values = self.prefix_features(batch)
        guidance, z_tac = self._guidance(prefix, valid, batch)
        injection = self.config.wrench_injection_effective
        guidance_v = self._as_velocity(guidance) if injection == "velocity" else None
        bsize = prefix.shape[0]
        shape = (bsize, self.config.chunk_size, self.config.max_action_dim)
        num_steps = self.config.num_inference_steps
        if self.config.action_objective == "regression":
            (noise, _), num_steps = self._regression_input(shape, prefix.device), 1
        elif noise is None:
            noise = self.model.sample_noise(shape, prefix.device) * self.config.inference_noise_scale

        def velocity(x_t, timestep):
            v_t = self.model.denoise_step(
                prefix_pad_masks=valid, past_key_values=past_key_values, x_t=x_t, timestep=timestep
            )
            return v_t if guidance_v is None else v_t + guidance_v

        with self._expert_input(batch, guidance):
            x = euler_integrate(
                velocity,
                noise,
                num_steps,
                rtc_processor=self.rtc_processor,
                rtc_enabled=self._rtc_enabled(),
                inference_delay=rtc_kwargs.get("inference_delay"),
                prev_chunk_left_over=rtc_kwargs.get("prev_chunk_left_over"),
                execution_horizon=rtc_kwargs.get("execution_horizon"),
            )
        state = batch[OBS_STATE].float()
        actions, actions_abs = self.from_delta(x[..., :STATE_DIM], state)
        residual_n = residual = future = None
        if self.config.predict_future_wrench_effective:
            self._check_stats("wrench")
            residual_n = x[..., STATE_DIM : STATE_DIM + self.config.wrench_dim]
            residual = residual_n * self.wrench_scale
            future = self.current_wrench_newtons(batch)[:, None] + residual
        mask = valid.unsqueeze(-1).to(prefix.dtype)
        pooled = ((prefix * mask).sum(1) / mask.sum(1).clamp(min=1)).float()
        z_vla = token_encoder.encode(prefix.float(), valid) if token_encoder is not None else None
        return ReferenceOutputs(
            actions=actions,
            actions_absolute=actions_abs,
            wrench_residual=residual,
            wrench_future=future,
            wrench_residual_normalised=residual_n,
            prefix_hidden=prefix.float(),
            prefix_valid=valid,
            prefix_pooled=pooled,
            wrench_token=None if z_tac is None else z_tac.squeeze(1),
            z_vla=z_vla,
        )

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None, **kwargs) -> Tensor:
        """(B, H, 7) absolute action chunk, normalised (the postprocessor returns rad / m)."""
        return self.reference_query(batch, noise=noise, **kwargs).actions

    @torch.no_grad()
    def predict_future_wrench(
        self, batch: dict[str, Tensor], noise: Tensor | None = None
    ) -> dict[str, Tensor]:
        """Predicted future wrench for the H steps: {"absolute": (B, H, 12), "residual": (B, H, 12)} in N / N·m.

        Raises for variants that do not predict it (fusion=none/forcevla, predict_future_wrench=false).
        """
        if not self.config.predict_future_wrench_effective:
            raise ValueError(
                f"fusion={self.config.fusion} predict_future_wrench={self.config.predict_future_wrench} "
                "does not predict future wrench"
            )
        query = self.reference_query(batch, noise=noise)
        return {"absolute": query.wrench_future, "residual": query.wrench_residual}

    def current_wrench_newtons(self, batch: dict[str, Tensor]) -> Tensor:
        """w_t as (B, 12) in N / N m: ``current_wrench`` with the dataset's wrench normalisation undone."""
        self._check_stats("wrench")
        return self.current_wrench(batch) * self.wrench_scale + self.wrench_offset

    def pad_normal_force(self, batch: dict[str, Tensor]) -> Tensor:
        """(B,) the larger of the two fingertips' normal forces (N) of this step's ``observation.wrench``."""
        return self.current_wrench_newtons(batch)[:, list(PAD_NORMAL_INDICES)].amax(dim=-1)

    def pad_shear(self, batch: dict[str, Tensor]) -> Tensor:
        """(B, 4) the two fingertips' fx, fy (N) of this step's ``observation.wrench``."""
        return self.current_wrench_newtons(batch)[:, list(PAD_SHEAR_INDICES)]

    def _shear_replan_due(self, shear: Tensor | None) -> bool:
        """True when the queued chunk should be cut: this step's pad ``shear`` (None when shear re-planning is
        off or the batch has no wrench) has moved by more than ``shear_replan_threshold`` since the chunk was
        planned (any env of the batch)."""
        if shear is None or self._chunk_shear is None or len(self._action_queue) == 0:
            return False
        change = (shear - self._chunk_shear).abs().sum(dim=-1)
        return bool((change > self.config.shear_replan_threshold).any())

    def _contact_replan_due(self, batch: dict[str, Tensor]) -> bool:
        """True when the queued chunk should be cut: contact re-planning is on, ``contact_n_action_steps`` of
        the chunk have run and a fingertip is in contact (any env of the batch: they share one queue)."""
        steps = self.config.contact_n_action_steps
        if steps is None or len(self._action_queue) == 0 or WRENCH_KEY not in batch:
            return False
        executed = self.config.n_action_steps - len(self._action_queue)
        return executed >= steps and bool(
            (self.pad_normal_force(batch) > self.config.contact_force_threshold).any()
        )

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor]) -> Tensor:
        self.observe_wrench(batch)
        if self._temporal_ensembler is not None:
            self.eval()
            return self._temporal_ensembler.update(self.predict_action_chunk(batch))
        shear_on = self.config.shear_replan_threshold is not None and WRENCH_KEY in batch
        shear = self.pad_shear(batch) if shear_on else None
        if self._contact_replan_due(batch) or self._shear_replan_due(shear):
            self._action_queue.clear()
        if shear is not None and len(self._action_queue) == 0:
            self._chunk_shear = shear  # the chunk about to be planned starts from this
        return super().select_action(batch)

    def get_optim_params(self):
        return self.parameters()

    # --- loading --------------------------------------------------------------------------------------------

    @classmethod
    def from_pretrained(
        cls: builtins.type[T], pretrained_name_or_path: str | Path, *, strict: bool = True, **kwargs
    ) -> T:
        """LeRobot's generic loader, strict by default (our checkpoints hold exactly our keys)."""
        return PreTrainedPolicy.from_pretrained.__func__(
            cls, pretrained_name_or_path, strict=strict, **kwargs
        )


def _ema_key(name: str) -> str:
    """Buffer name of a parameter's average (buffer names cannot hold dots)."""
    return name.replace(".", "__")


def _masked_mean(losses: Tensor, valid: Tensor) -> Tensor:
    """Per-sample mean over the valid steps of (B, H, D) losses -> (B,)."""
    weights = valid.to(losses.dtype).unsqueeze(-1).expand_as(losses)
    return (losses * weights).sum(dim=(1, 2)) / weights.sum(dim=(1, 2)).clamp(min=1.0)


def per_horizon_delta_std(root, horizon: int, action_scale: Tensor) -> Tensor:
    """(horizon, 7) std of a_{t+h} - s_t over every frame t of the dataset at ``root``, with the chunk padded past an
    episode's end by its last action (as LeRobot pads the training targets). Floored at 1 % of the action scale so
    a dimension that never moves (the gripper early in a chunk) is not blown up."""
    import numpy as np

    from lerobot_torl.data import schema
    from lerobot_torl.data.io import load_columns

    cols = load_columns(root, [schema.ACTION, schema.STATE, "episode_index"])
    episode = cols["episode_index"].reshape(-1)
    deltas = []
    for k in np.unique(episode):
        actions = cols[schema.ACTION][episode == k][:, :STATE_DIM]
        states = cols[schema.STATE][episode == k][:, :STATE_DIM]
        steps = np.minimum(np.arange(len(actions))[:, None] + np.arange(horizon)[None], len(actions) - 1)
        deltas.append(actions[steps] - states[:, None])
    std = torch.as_tensor(np.concatenate(deltas).std(axis=0), dtype=torch.float32)
    return torch.maximum(std, 0.01 * action_scale.detach().cpu().reshape(1, -1)).to(action_scale.device)
