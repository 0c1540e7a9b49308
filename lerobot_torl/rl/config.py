"""Stage II configuration: the paper's Table 5 numbers as documented draccus dataclasses.

YAML copies: ``configs/stage2.yaml`` is torl-online's learner/schedule settings in ``TorlOnlineConfig``'s own
layout, read by draccus (``torl-online --config_path=configs/stage2.yaml``; without it the defaults below
apply, the same numbers); ``configs/estimator.yaml`` (``load_estimator_config``, torl-stage train) and
``configs/refiners/<stage>.yaml`` (per-stage network depth, ``load_refiner_config``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from lerobot_torl.config_errors import ConfigError, check_choice, check_range
from lerobot_torl.data.wrench import HISTORY_LEN

VARIANTS = ("torl", "rlt", "no_wrench_context", "no_ic_critic")
REFINED_STAGES = ("cup_insert", "latch_lock", "egg_grasp", "egg_place")


@dataclass(frozen=True)
class ContextDims:
    """Shapes of one actor context c_t and one executed chunk [paper Table 5]."""

    z_vla: int = 2048  # compact VLA token width (pi0.5); the small sim backbone uses its own width
    proprio: int = 7  # 6 joints + gripper
    chunk: int = 10  # K executed steps per query (0.5 s at 20 Hz)
    action: int = 7
    wrench: int = 12  # [left 6D, right 6D]
    history: int = HISTORY_LEN  # J wrench-history samples, HISTORY_SPACING_S apart

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_range(f"dims.{f.name}", getattr(self, f.name), low=1)


@dataclass
class RefinerConfig:
    """One stage-specific actor-critic refiner."""

    stage: str = "latch_lock"
    dims: ContextDims = field(default_factory=ContextDims)
    hidden_dim: int = 256  # [paper]
    actor_layers: int = 4  # [paper] Latch 4/4, Cup and Egg 3/3
    critic_layers: int = 4
    group_embed_dim: int = 128  # [decision] width of each context-group embedding before concatenation
    # torl (full), rlt (no wrench context, no IC critic, BC toward A_ref, reference dropout),
    # no_wrench_context, no_ic_critic.
    variant: str = "torl"
    reference_dropout: float = (
        0.5  # [decision] RLT only: prob. of zeroing A_ref in the actor input while training
    )
    actor_output_bound: float = (
        5.0  # [decision] soft tanh bound on the normalised chunk (std units of q_t deltas)
    )
    exploration_sigma: float = 0.1  # [decision] Gaussian noise on the normalised chunk during collection
    exploration_clip: float = 0.25

    def __post_init__(self) -> None:
        check_choice("refiner.variant (--variant)", self.variant, VARIANTS)
        check_range("refiner.actor_output_bound", self.actor_output_bound, low=0, low_open=True)
        for name in ("hidden_dim", "actor_layers", "critic_layers", "group_embed_dim"):
            check_range(f"refiner.{name}", getattr(self, name), low=1)
        check_range("refiner.reference_dropout", self.reference_dropout, 0.0, 1.0)
        check_range("refiner.exploration_sigma", self.exploration_sigma, low=0.0)
        check_range("refiner.exploration_clip", self.exploration_clip, low=0.0)

    @property
    def use_wrench_context(self) -> bool:
        return self.variant in ("torl", "no_ic_critic")

    @property
    def use_ic_critic(self) -> bool:
        return self.variant in ("torl", "no_wrench_context")

    @property
    def bc_toward_reference_only(self) -> bool:
        """RLT regularises toward A_ref everywhere; TORL uses the human action on intervention chunks."""
        return self.variant == "rlt"

    @property
    def actor_reference_dropout(self) -> float:
        return self.reference_dropout if self.variant == "rlt" else 0.0


@dataclass
class LearnerConfig:
    """Losses and update cadence [paper Table 5 unless marked]."""

    gamma: float = 0.99
    tau: float = 0.005
    utd_ratio: int = 5  # learner updates per collected chunk
    actor_update_every: int = 2  # critic every step, actor every 2 steps
    c_int: float = 1.0  # Q_ic target on policy-to-human boundary chunks is -c_int
    rho_int: float = 0.5  # chunk is intervention-dominated if human step fraction >= rho_int
    lambda_ic: float = 1.0  # [decision]
    beta: float = 1.0  # [decision] behaviour regularisation weight (normalised units)
    batch_size: int = 256
    actor_lr: float = 3e-4  # [decision]
    critic_lr: float = 3e-4  # [decision]
    grad_clip_norm: float = 40.0  # [decision] as LeRobot's SAC
    # [decision] bfloat16 autocast for the learner's forward passes (CPU AMX, GPU tensor cores): faster,
    # ~3 significant digits per matmul; off = exact float32.
    bf16_matmul: bool = False

    def __post_init__(self) -> None:
        for name in ("gamma", "tau", "rho_int"):
            check_range(f"--learner.{name}", getattr(self, name), 0.0, 1.0, low_open=True)
        for name in ("utd_ratio", "actor_update_every", "batch_size"):
            check_range(f"--learner.{name}", getattr(self, name), low=1)
        for name in ("c_int", "lambda_ic", "beta"):
            check_range(f"--learner.{name}", getattr(self, name), low=0.0)
        for name in ("actor_lr", "critic_lr", "grad_clip_norm"):
            check_range(f"--learner.{name}", getattr(self, name), low=0.0, low_open=True)


@dataclass
class ScheduleConfig:
    """Online schedule [paper Table 5]."""

    warmup_chunks: int = 300  # reference-following chunks (with interventions) before learning
    warmup_updates: int = 5000
    snapshot_every: int = 100  # learner steps between actor snapshots for the collector
    checkpoint_every: int = 1000  # learner steps between checkpoints
    total_chunks: int = 5000  # collection budget after warmup [decision]

    def __post_init__(self) -> None:
        # Checked here, before torl-online creates --output_dir: a negative budget used to run "successfully" and
        # leave checkpoints and a summary that --resume=true would continue as a real run.
        for name in ("warmup_chunks", "warmup_updates"):
            check_range(f"--schedule.{name}", getattr(self, name), low=0)
        for name in ("snapshot_every", "checkpoint_every", "total_chunks"):
            check_range(f"--schedule.{name}", getattr(self, name), low=1)


@dataclass
class EstimatorConfig:
    """Stage estimator [paper architecture; sizes are decisions]."""

    stage_labels: tuple[str, ...] = ("base", "cup_insert", "latch_lock", "egg_grasp", "egg_place")
    window: int = 8  # chunks of temporal context [decision]
    d_model: int = 64
    num_layers: int = 2
    num_heads: int = 4
    use_vla_token: bool = True
    confidence_threshold: float = 0.9  # [paper]
    consecutive_chunks: int = 2  # [paper]
    dims: ContextDims = field(default_factory=ContextDims)

    def __post_init__(self) -> None:
        from lerobot_torl.data.schema import valid_stage_labels

        if not valid_stage_labels(self.stage_labels):
            raise ConfigError(
                f"estimator.stage_labels must be non-empty and unique, got {list(self.stage_labels)}"
            )
        for name in ("window", "d_model", "num_layers", "num_heads", "consecutive_chunks"):
            check_range(f"estimator.{name}", getattr(self, name), low=1)
        check_range("estimator.confidence_threshold", self.confidence_threshold, 0.0, 1.0)


def _configs_dir() -> Path:
    # The repository's configs/ is the shipped package lerobot_torl.configs (works installed or editable).
    from lerobot_torl.configs import config_path

    return config_path("estimator.yaml").parent


def _from_dict(cls, data: dict, where: str):
    if not isinstance(data, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(data).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ValueError(f"{where}: unknown keys {unknown}; expected some of {sorted(known)}")
    kwargs = {}
    for name, value in data.items():
        if name == "dims" and not isinstance(value, ContextDims):
            value = _from_dict(ContextDims, value, f"{where}.dims")
        elif name == "stage_labels":
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


def load_refiner_config(stage: str, path: str | Path | None = None, **overrides) -> RefinerConfig:
    """Read ``configs/refiners/<stage>.yaml`` (or ``path``) into a ``RefinerConfig``."""
    path = Path(path) if path is not None else _configs_dir() / "refiners" / f"{stage}.yaml"
    if not path.is_file():
        raise FileNotFoundError(
            f"refiner config {path} not found; stages with configs: {list(REFINED_STAGES)}"
        )
    data = yaml.safe_load(path.read_text()) or {}
    data.update(overrides)
    return _from_dict(RefinerConfig, data, str(path))


def load_estimator_config(path: str | Path | None = None) -> EstimatorConfig:
    """Read ``configs/estimator.yaml`` (or ``path``) into an ``EstimatorConfig`` (what torl-stage train starts from).

    The learner and schedule settings are no longer read here: torl-online parses them with draccus, from its
    flags and ``--config_path`` (``configs/stage2.yaml``)."""
    path = Path(path) if path is not None else _configs_dir() / "estimator.yaml"
    return _from_dict(EstimatorConfig, yaml.safe_load(Path(path).read_text()) or {}, str(path))
