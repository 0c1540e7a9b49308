"""Config of the Stage I reference policy ``torl_reference`` (TORL-VLA paper, Stage I: appendix A.3.2; baselines: A.3.1).

A subclass of LeRobot's ``PI05Config``: every pi0.5 field (chunk size, flow-matching schedule, optimizer
and scheduler presets, image resolution, tokenizer length, ...) keeps its meaning; the fields below add the
backbone size, the tokenizer choice, the wrench modules and the baseline/ablation switches.

Kept light on purpose (LeRobot imports it at plugin discovery): dataclasses only, no model code.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs import FeatureType, NormalizationMode, PolicyFeature, PreTrainedConfig
from lerobot.policies.pi05.configuration_pi05 import PI05Config
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_torl.config_errors import ConfigError, check_choice, check_range
from lerobot_torl.data.schema import FPS
from lerobot_torl.data.wrench import HISTORY_LEN, HISTORY_WINDOW_S

WRENCH_KEY = "observation.wrench"
STATE_DIM = 7  # 6 joints + gripper (lerobot_torl.data.schema.STATE_DIM)
WRENCH_DIM = 12  # [left fx..tz, right fx..tz]

BACKBONES = ("pi05", "small")
FUSIONS = ("torl", "ta_vla", "forcevla", "none")
TOKENIZERS = ("paligemma", "torl_offline")
DELTA_SCALES = ("action", "per_horizon")
WRENCH_INJECTIONS = ("velocity", "expert_input")
STATE_TOKEN_INITS = ("random", "ordinal")
ACTION_OBJECTIVES = ("flow", "regression")
PATCH_EMBEDDINGS = ("linear", "conv_stem")
PALIGEMMA_TOKENIZER = "google/paligemma-3b-pt-224"
# Prompt length in tokens when --policy.tokenizer_max_length is not given. pi0.5's prompt is
# "Task: <task>, State: <7 bins>;\nAction: "; a state outside the normalised [-1, 1] (QUANTILES leaves 1 % on each
# side) bins to "-1" or "256", three / two tokens of the shipped tokenizer instead of one. Its worst case over the
# schema's tasks is 76 tokens (latch, every joint below its 1 % quantile); PaliGemma keeps pi0.5's 200. Too short a
# length is an error in the tokenizer step, never a truncation.
TOKENIZER_MAX_LENGTHS = {"paligemma": 200, "torl_offline": 80}
# (peak, final) learning rate per backbone when --policy.optimizer_lr / --policy.scheduler_decay_lr are not given.
LEARNING_RATES = {"pi05": (2.5e-5, 2.5e-6), "small": (5e-4, 5e-5)}


@PreTrainedConfig.register_subclass("torl_reference")
@dataclass
class TorlReferenceConfig(PI05Config):
    """Wrench-aware pi0.5 (TORL-VLA Stage I) and the baselines that share its backbone.

    Shapes: d_vl = VLM width (2048 for pi05), d_ae = action-expert width (1024 for pi05),
    H = ``chunk_size`` (50), J = ``wrench_history_len`` (10).
    """

    # --- backbone -------------------------------------------------------------------------------------
    # "pi05": PaliGemma-2B + Gemma-300M (3.6 B params, what the paper fine-tunes).
    # "small": the same architecture with tiny SigLIP/Gemma towers (the ``small_*`` fields) for CPU
    # training, the sim twin and tests.
    backbone: str = "pi05"
    # pi0.5 weights (a local directory or Hub repo with model.safetensors, e.g. "lerobot/pi05_base") loaded
    # strictly into the backbone when the policy is built from scratch; the wrench modules start fresh.
    pretrained_backbone: str | None = None
    # "paligemma": PaliGemma's tokenizer (gated on the Hub; must be in the HF cache when offline).
    # "torl_offline": the small byte-level BPE shipped with this package (small backbone only).
    tokenizer: str = "paligemma"
    small_vlm_width: int = 64
    small_vlm_mlp_dim: int = 128
    small_expert_width: int = 32
    small_expert_mlp_dim: int = 64
    small_depth: int = 2  # shared by VLM and expert (pi05's joint attention pairs their layers)
    small_head_dim: int = 8  # 8 heads, 1 KV head are fixed by pi05's joint attention
    small_vision_width: int = 32
    small_vision_mlp_dim: int = 64
    small_vision_layers: int = 1
    small_vision_heads: int = 2
    small_patch_size: int = 8
    # How the small SigLIP cuts a picture into patch tokens.
    # "linear": SigLIP's own, one convolution with kernel = stride = small_patch_size (a linear map of each patch).
    # "conv_stem": a stack of 3x3 stride-2 convolutions (GroupNorm, ReLU) down to the same patch grid, then a
    #   1x1 convolution to small_vision_width (Xiao et al. 2021, "Early convolutions help transformers see
    #   better"); the same tokens leave it, so the rest of SigLIP and pi0.5 is unchanged. A deviation for
    #   from-scratch training only (docs/reference.md, learnability ladder); needs a power-of-two patch size.
    small_patch_embedding: str = "linear"
    # Initial embedding of the 256 state-bin tokens (" 0" ... " 255") of a backbone trained from scratch.
    # "random": the tokenizer's rows as Hugging Face draws them, 256 unrelated vectors, so neighbouring bins of a
    #   joint start as different as far ones and each bin is learnt only from the frames that land in it.
    # "ordinal": rows that vary smoothly with the bin (sinusoids of the bin value, the random rows' scale), the order
    #   a pretrained PaliGemma's number tokens carry; the rows still train. A deviation for from-scratch training
    #   only (docs/reference.md, learnability ladder); pretrained weights bring their own rows.
    state_token_init: str = "random"
    # Also feed the normalised continuous state (7-D) to the action expert: one linear projection added to every
    # action token, next to the state bins of the prompt (pi0 gives its expert a state token the same way; pi0.5
    # reads the state from the prompt only). A deviation measured on the learnability ladder (docs/reference.md).
    state_to_expert: bool = False
    # Std of Gaussian noise added to that continuous state during training only (normalised units, where the
    # quantile range of each joint spans 2): the expert can still find its way from the state, but cannot key its
    # chunk on each training frame's exact state. 0 feeds the exact state. A deviation measured on the
    # learnability ladder (docs/reference.md: it made the chunks hold under K = 10 re-planning, not use the images).
    state_to_expert_noise: float = 0.0
    # Probability that a training sample's expert gets no continuous state at all (its projection left out; the
    # prompt's state bins stay), so the chunk must also be found from the cameras and the wrench on those samples:
    # with the state always there, the state-fed policy stops reading its images (docs/reference.md, the cup).
    # 0 always feeds it; at inference it is always fed. A deviation measured on the learnability ladder.
    state_to_expert_dropout: float = 0.0
    # Exponential moving average of the trainable weights, updated after every optimiser step with a warm-up
    # (openpi trains pi0 / pi0.5 with ema_decay=0.99; LeRobot's pi05 port has none). The checkpoint holds both the
    # trained and the averaged weights; the policy acts with the averaged ones whenever it is in eval mode
    # (lerobot-eval, torl-eval) and trains the others, so `--resume` continues both. None: off (LeRobot's pi05).
    ema_decay: float | None = None

    # --- wrench modules (paper App. A.3, docs/reference.md) -------------------------------------------------
    # "torl": TORL-VLA (history token, late fusion, soft MoE, horizon projection, zero-init bypass).
    # "ta_vla": history token injected on the action-expert side + future-wrench prediction.
    # "forcevla": current wrench token, late fusion, sparse top-k MoE; no history/bypass/future wrench.
    # "none": the pi0.5 baseline, no wrench input at all.
    fusion: str = "torl"
    # torl ablations (paper App. A.3, docs/reference.md "Variants"); ignored by the other fusions, which fix them as documented.
    use_history_token: bool = True  # False: the wrench token encodes the current wrench only
    predict_future_wrench: bool = True  # False: the joint variable is the action chunk only
    use_moe: bool = True  # False: one dense expert MLP instead of the routed mixture
    use_bypass: bool = True  # False: G_t = Pi_tac(F_t) only (no alpha * P^H_tac(z_tac))
    wrench_history_len: int = HISTORY_LEN  # J samples over wrench_history_window_s, current-centred
    wrench_history_window_s: float = HISTORY_WINDOW_S
    control_fps: float = float(FPS)  # rate of select_action calls; the deployment history buffer assumes it
    wrench_dim: int = WRENCH_DIM
    # Where G_t (B, H, d_ae) enters the action expert (docs/reference.md "Where the guidance enters").
    # "velocity": the paper-literal form, added to the expert's final states before the joint head,
    #   v = W_out (S + G): a per-horizon velocity offset that depends on neither the noisy chunk nor the flow time.
    # "expert_input": added to the expert's input tokens, action_in_proj(x_s) + G, so every expert layer attends
    #   to it together with x_s and the time; a deviation with its own ablation row. Read by torl and forcevla;
    #   ta_vla always injects on the expert side, as TA-VLA does.
    wrench_injection: str = "velocity"
    lambda_w: float = 0.3  # weight of the future-wrench part of the flow-matching loss
    # Weight of a training sample's loss when it is a squeeze frame: a fingertip touches (normal force above
    # contact_force_threshold) while the demonstrated gripper command is still closing over the chunk's first
    # n_action_steps steps, i.e. the frames whose action the wrench decides (a few percent of a grasp dataset,
    # measured in docs/reference.md). 1.0: every frame alike (the paper). A deviation measured on the ladder; needs
    # the wrench.
    squeeze_loss_weight: float = 1.0
    wrench_encoder_hidden: int = 256
    fusion_num_heads: int = 8
    num_experts: int = 4  # M
    expert_mlp_ratio: int = 2  # expert hidden = ratio * d_vl
    forcevla_top_k: int = 1  # ForceVLA's sparse routing: top-k experts per token (dense compute, see docs)
    horizon_num_heads: int = 8

    # Receding horizon: the paper executes K=10 of the H=50 reference steps (0.5 s at 20 Hz).
    n_action_steps: int = 10
    # Scale of the flow's starting noise when sampling a chunk (training always uses unit noise). 1.0 is pi0.5's
    # sampler; below 1 narrows the sampled chunks toward the flow's central one (0 = deterministic), so successive
    # re-plans do not jump between the demonstrations' timings. An evaluation-time switch; measured in
    # docs/reference.md (learnability ladder).
    inference_noise_scale: float = 1.0
    # Re-planning near contact, an evaluation-time switch (docs/reference.md, learnability ladder): while either
    # fingertip's normal force exceeds contact_force_threshold (N), the chunk is cut and re-planned after
    # contact_n_action_steps executed steps instead of n_action_steps, so a grip or press reacts to what the
    # pads feel while free-space motion still runs whole chunks. None: off (the paper's fixed K).
    contact_n_action_steps: int | None = None
    contact_force_threshold: float = 0.5
    # Re-planning on a wrench event, an evaluation-time switch (docs/reference.md, learnability ladder): the chunk
    # is cut as soon as the pads' shear (fx, fy of both fingertips, the summed absolute change) has moved by more
    # than this many N since the chunk was planned, so a catch on a rim, a bump or a first pinch is answered by a
    # chunk planned from what the pads feel now (the scripted expert's rim detector reads the same quantity).
    # None: off.
    shear_replan_threshold: float | None = None
    # Temporal ensembling, an evaluation-time switch (ACT's Algorithm 2, LeRobot's ACTTemporalEnsembler): a chunk
    # is sampled at every control step and the executed action is the exponentially weighted mean of every
    # queued chunk's prediction for this step (w_i = exp(-coeff * i), oldest first; ACT uses 0.01). Needs
    # n_action_steps=1. None: off (chunks run from a queue, pi0.5's way).
    temporal_ensemble_coeff: float | None = None
    # Units of the delta chunk the flow models. "action": every step in the action's normalisation scale (one
    # unit per joint). "per_horizon": step h in units of std(a_{t+h} - s_t) over the training dataset (saved with
    # the checkpoint), so the first steps, which are small but are the ones executed first, are modelled as
    # finely as the last (docs/reference.md, learnability ladder: a deviation the paper does not describe).
    delta_scale: str = "action"
    # True: the gripper command is a delta from the measured opening like the joints (the paper's 7-D delta chunk).
    # False: the gripper is modelled as an absolute opening in the action's own normalisation, the joints still as
    # deltas (LeRobot pi0.5's relative_exclude_joints=["gripper"] convention): a held grip is then one target value,
    # not "this much past what the pads measure". A deviation measured on the learnability ladder (docs/reference.md).
    gripper_delta: bool = True
    # True: the six arm joints are deltas from the query state (the paper). False: they are modelled as absolute
    # commands in the action's normalisation, as ACT models them, so a goal fixed in the world (the cup holder) is
    # one target whatever the state the chunk starts from, not a state-dependent difference whose error is a bias.
    # A deviation measured on the learnability ladder (docs/reference.md, the cup).
    joint_delta: bool = True
    # How the joint variable (delta chunk [+ future wrench]) is learnt. "flow": pi0.5's flow matching (the paper).
    # "regression": the same backbone, expert and heads predict it in one pass from a fixed input (flow time 1,
    #   zero noise: the chunk tokens carry no sample), trained with ACT's L1 loss; sampling is that one pass, so
    #   num_inference_steps and inference_noise_scale do not apply. Not the paper's method: it separates the
    #   objective from the architecture, and is the shipped cup reference's objective (docs/reference.md, learnability
    #   ladder, session 24).
    action_objective: str = "flow"

    # Peak / final learning rate of pi0.5's AdamW + cosine preset. None picks by backbone (LEARNING_RATES): pi05
    # keeps pi0.5's fine-tuning values; small trains from scratch and needs ~20x more (measured: docs/reference.md).
    optimizer_lr: float | None = None
    scheduler_decay_lr: float | None = None
    # Tokens of the pi0.5 prompt (task + binned state). None picks by tokenizer (TOKENIZER_MAX_LENGTHS); a prompt
    # longer than this is an error in the tokenizer step (pi0.5 would silently cut the state off its end).
    tokenizer_max_length: int | None = None

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.QUANTILES,  # pi0.5's state tokenizer needs state in [-1, 1]
            "ACTION": NormalizationMode.QUANTILES,
            "ENV": NormalizationMode.MEAN_STD,  # observation.wrench (declared as ENV, see validate_features)
        }
    )

    def __post_init__(self):
        super().__post_init__()
        peak, final = LEARNING_RATES.get(self.backbone, LEARNING_RATES["pi05"])
        self.optimizer_lr = peak if self.optimizer_lr is None else self.optimizer_lr
        self.scheduler_decay_lr = final if self.scheduler_decay_lr is None else self.scheduler_decay_lr
        if self.tokenizer_max_length is None:
            self.tokenizer_max_length = TOKENIZER_MAX_LENGTHS.get(
                self.tokenizer, TOKENIZER_MAX_LENGTHS["paligemma"]
            )
        check_range("--policy.inference_noise_scale", self.inference_noise_scale, 0.0, 1.0)
        check_range(
            "--policy.contact_n_action_steps",
            self.contact_n_action_steps,
            1,
            self.n_action_steps,
            allow_none=True,
        )
        check_range("--policy.contact_force_threshold", self.contact_force_threshold, 0.0, low_open=True)
        check_range(
            "--policy.shear_replan_threshold",
            self.shear_replan_threshold,
            0.0,
            low_open=True,
            allow_none=True,
        )
        for flag in ("contact_n_action_steps", "shear_replan_threshold"):
            if getattr(self, flag) is not None and self.fusion == "none":
                raise ConfigError(
                    f"--policy.{flag} needs a policy that reads the fingertips; --policy.fusion=none is the "
                    "touch-blind baseline (a touch-triggered re-plan would give it touch)"
                )
        check_range("--policy.squeeze_loss_weight", self.squeeze_loss_weight, 0.0, low_open=True)
        check_range("--policy.state_to_expert_noise", self.state_to_expert_noise, 0.0)
        if self.state_to_expert_noise > 0 and not self.state_to_expert:
            raise ConfigError(
                f"--policy.state_to_expert_noise={self.state_to_expert_noise} perturbs the state fed to the "
                "expert and needs --policy.state_to_expert=true"
            )
        check_range(
            "--policy.state_to_expert_dropout", self.state_to_expert_dropout, 0.0, 1.0, high_open=True
        )
        if self.state_to_expert_dropout > 0 and not self.state_to_expert:
            raise ConfigError(
                f"--policy.state_to_expert_dropout={self.state_to_expert_dropout} drops the state fed to the "
                "expert and needs --policy.state_to_expert=true"
            )
        check_range("--policy.ema_decay", self.ema_decay, 0.0, 1.0, True, True, allow_none=True)
        if self.temporal_ensemble_coeff is not None and self.n_action_steps != 1:
            raise ConfigError(
                f"--policy.temporal_ensemble_coeff={self.temporal_ensemble_coeff} samples a chunk every step and "
                f"needs --policy.n_action_steps=1 (got {self.n_action_steps})"
            )
        if self.temporal_ensemble_coeff is not None and (
            self.contact_n_action_steps is not None or self.shear_replan_threshold is not None
        ):
            raise ConfigError(
                "--policy.temporal_ensemble_coeff re-plans at every step already; leave "
                "--policy.contact_n_action_steps and --policy.shear_replan_threshold unset"
            )
        check_range("--policy.tokenizer_max_length", self.tokenizer_max_length, 1)
        _check_choice("backbone", self.backbone, BACKBONES)
        _check_choice("fusion", self.fusion, FUSIONS)
        _check_choice("delta_scale", self.delta_scale, DELTA_SCALES)
        _check_choice("wrench_injection", self.wrench_injection, WRENCH_INJECTIONS)
        _check_choice("tokenizer", self.tokenizer, TOKENIZERS)
        _check_choice("state_token_init", self.state_token_init, STATE_TOKEN_INITS)
        _check_choice("action_objective", self.action_objective, ACTION_OBJECTIVES)
        _check_choice("small_patch_embedding", self.small_patch_embedding, PATCH_EMBEDDINGS)
        if self.small_patch_embedding == "conv_stem":
            if self.backbone != "small":
                raise ConfigError(
                    "--policy.small_patch_embedding=conv_stem changes the small backbone's vision tower; "
                    f"--policy.backbone={self.backbone} keeps SigLIP's own patch embedding"
                )
            patch = self.small_patch_size
            if patch < 2 or patch & (patch - 1):
                raise ConfigError(
                    f"--policy.small_patch_embedding=conv_stem halves the picture per layer and needs a "
                    f"power-of-two --policy.small_patch_size >= 2, got {patch}"
                )
        if self.state_token_init == "ordinal" and self.pretrained_backbone:
            raise ConfigError(
                "--policy.state_token_init=ordinal initialises a backbone trained from scratch; "
                f"--policy.pretrained_backbone={self.pretrained_backbone} brings its own token embeddings"
            )
        if self.use_relative_actions:
            raise ConfigError(
                "--policy.use_relative_actions must stay false: torl_reference converts chunks to deltas "
                "relative to the query state inside the policy (paper App. A.2, docs/dataset.md) and outputs absolute targets"
            )
        if self.tokenizer == "torl_offline" and self.backbone == "pi05" and self.pretrained_backbone:
            raise ConfigError(
                "--policy.tokenizer=torl_offline cannot drive pretrained pi0.5 weights (their embedding rows are "
                "PaliGemma token ids); use --policy.tokenizer=paligemma with --policy.pretrained_backbone"
            )
        if self.predict_future_wrench_effective and STATE_DIM + self.wrench_dim > self.max_action_dim:
            raise ConfigError(
                f"the joint variable needs {STATE_DIM}+{self.wrench_dim} dims but max_action_dim={self.max_action_dim}"
            )
        if self.num_experts < 1 or not 1 <= self.forcevla_top_k <= self.num_experts:
            raise ConfigError(
                f"need num_experts >= 1 and 1 <= forcevla_top_k <= num_experts, got "
                f"{self.num_experts}, {self.forcevla_top_k}"
            )

    # What each fusion actually switches on, in one place (the model and the docs read these).
    @property
    def uses_wrench(self) -> bool:
        return self.fusion != "none"

    @property
    def history_token_effective(self) -> bool:
        return {"torl": self.use_history_token, "ta_vla": True, "forcevla": False, "none": False}[self.fusion]

    @property
    def predict_future_wrench_effective(self) -> bool:
        return {"torl": self.predict_future_wrench, "ta_vla": True, "forcevla": False, "none": False}[
            self.fusion
        ]

    @property
    def moe_effective(self) -> bool:
        return {"torl": self.use_moe, "ta_vla": False, "forcevla": True, "none": False}[self.fusion]

    @property
    def bypass_effective(self) -> bool:
        return {"torl": self.use_bypass, "ta_vla": False, "forcevla": False, "none": False}[self.fusion]

    @property
    def wrench_injection_effective(self) -> str | None:
        """Where G_t enters the expert (``None`` for fusion=none, which has no G_t)."""
        return {
            "torl": self.wrench_injection,
            "ta_vla": "expert_input",
            "forcevla": self.wrench_injection,
        }.get(self.fusion)

    @property
    def late_fusion_effective(self) -> bool:
        return self.fusion in ("torl", "forcevla")

    @property
    def joint_dim(self) -> int:
        """Width of the flow-matching variable: action (7) [+ future wrench residual (12)]."""
        return STATE_DIM + (self.wrench_dim if self.predict_future_wrench_effective else 0)

    @property
    def tokenizer_name(self) -> str:
        """What ``AutoTokenizer.from_pretrained`` gets (the offline one resolves inside the package)."""
        return PALIGEMMA_TOKENIZER if self.tokenizer == "paligemma" else "torl_offline"

    def validate_features(self) -> None:
        """Keep only what the policy consumes: cameras, ``observation.state`` and (with wrench) the wrench.

        ``observation.wrench`` is re-declared as an ENV feature so LeRobot's single NormalizerProcessorStep
        normalises it MEAN_STD (the same statistics for every wrench-consuming method, paper App. A.2, docs/dataset.md) while the
        state stays QUANTILES. Stage labels, control source, taxels and the wrench windows the preprocessor
        adds are not policy inputs.
        """
        kept: dict[str, PolicyFeature] = {}
        for key, feature in self.input_features.items():
            if feature.type is FeatureType.VISUAL and key.startswith(OBS_IMAGES) or key == OBS_STATE:
                kept[key] = feature
            elif key == WRENCH_KEY and self.uses_wrench:
                kept[key] = PolicyFeature(type=FeatureType.ENV, shape=tuple(feature.shape))
        if self.uses_wrench and self.input_features and WRENCH_KEY not in kept:
            raise ValueError(
                f"--policy.fusion={self.fusion} needs the input feature '{WRENCH_KEY}' (shape ({self.wrench_dim},)) "
                f"but the dataset/env provides only {sorted(self.input_features)}; use --policy.fusion=none "
                "for the pi0.5 baseline without wrench"
            )
        if WRENCH_KEY in kept and tuple(kept[WRENCH_KEY].shape) != (self.wrench_dim,):
            raise ValueError(
                f"'{WRENCH_KEY}' must have shape ({self.wrench_dim},), got {kept[WRENCH_KEY].shape}"
            )
        action = self.output_features.get(ACTION)
        if action is not None and tuple(action.shape) != (STATE_DIM,):
            raise ValueError(
                f"'{ACTION}' must have shape ({STATE_DIM},) (6 joints + gripper), got {action.shape}"
            )
        state = kept.get(OBS_STATE)
        if state is not None and tuple(state.shape) != (STATE_DIM,):
            raise ValueError(f"'{OBS_STATE}' must have shape ({STATE_DIM},), got {state.shape}")
        if self.input_features and OBS_STATE not in kept:
            raise ValueError(
                f"the dataset/env provides no '{OBS_STATE}' (needed for the prompt and delta actions)"
            )
        self.input_features = kept
        super().validate_features()


def _check_choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    check_choice(f"--policy.{name}", value, choices)
