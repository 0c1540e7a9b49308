"""``torl-stage``: train and evaluate the stage estimator on per-chunk stage annotations.

    torl-stage features --dataset.root=data/latchbox_demos --policy.path=<torl_reference> \
        --token_encoder_path=<dir> --features_path=chunk_features.safetensors
    torl-stage train --features_path=chunk_features.safetensors --output_dir=outputs/stage_estimator
    torl-stage train --dataset.root=data/latchbox_demos --policy.path=<torl_reference> --token_encoder_path=<dir> \
        --output_dir=outputs/stage_estimator                               # the same, without the file
    torl-stage eval  --estimator_path=outputs/stage_estimator --features_path=held_out_features.safetensors
    torl-stage train --dataset.root=data/latchbox_demos --output_dir=outputs/stage_estimator --use_vla_token=false

``--dataset.root`` reads a LeRobot dataset in the project schema (state, wrench, stage columns) and forms
one sample per K-frame chunk with its J-sample wrench history (``rl.stage.samples``). The z_vla stream comes from
the frozen reference the estimator will be deployed with: with ``--policy.path`` (the reference) and
``--token_encoder_path`` every chunk's first frame (its camera images, state, wrench and task) goes through
one ``reference_query``, the same call Stage II and the deployed ``torl`` policy make, and its z_vla is the
sample's. ``features`` writes those samples as a safetensors file with proprio (N,7), wrench (N,12),
wrench_history (N,J,12), z_vla (N,D), stage (N,), episode (N,) rows, one per chunk in execution order,
which ``--features_path`` reads back. ``--use_vla_token=false`` trains without the stream. The first argument is
the command; the flags after it are one draccus config (``TorlStageConfig``, also from ``--config_path``).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass, field

import numpy as np

from lerobot_torl.config_errors import (
    ConfigError,
    check_choice,
    check_dir,
    check_range,
    parse_command_or_exit,
)
from lerobot_torl.rl.config import ContextDims, load_estimator_config
from lerobot_torl.rl.stage.samples import (
    samples_from_dataset,
    samples_from_features,
    samples_with_reference_tokens,
    save_features,
)

COMMANDS = ("features", "train", "eval")


@dataclass
class StageDatasetConfig:
    root: str | None = None  # LeRobot dataset in the project schema (state, wrench, stage columns)


@dataclass
class StageReferenceConfig:
    path: str | None = None  # torl_reference checkpoint: z_vla from its queries


@dataclass
class TorlStageConfig:
    dataset: StageDatasetConfig = field(default_factory=StageDatasetConfig)
    policy: StageReferenceConfig = field(default_factory=StageReferenceConfig)
    token_encoder_path: str | None = None  # the reference's frozen token encoder
    # safetensors file of per-chunk features: written by ``features``, read by ``train`` / ``eval``
    features_path: str | None = None
    output_dir: str | None = None  # train: directory to write the estimator to (atomic)
    estimator_path: str | None = None  # eval: directory written by torl-stage train
    use_vla_token: bool = True  # false: train without the z_vla stream
    epochs: int = 30
    held_out: float = 0.2  # fraction of episodes held out for the report
    z_vla_dim: int = ContextDims().z_vla  # z_vla width without a reference (the reference's encoder sets it)
    seed: int = 0
    device: str = "cpu"  # where the reference runs

    def check(self, command: str) -> None:
        check_dir("--dataset.root", self.dataset.root)
        check_dir("--policy.path", self.policy.path)
        check_dir("--token_encoder_path", self.token_encoder_path)
        check_range("--epochs", self.epochs, low=1)
        check_range("--held_out", self.held_out, 0.0, 1.0, high_open=True)
        if bool(self.policy.path) != bool(self.token_encoder_path):
            raise ConfigError("--policy.path and --token_encoder_path go together (z_vla comes from both)")
        if command == "features":
            if not (self.dataset.root and self.policy.path and self.features_path):
                raise ConfigError(
                    "torl-stage features needs --dataset.root, --policy.path, --token_encoder_path and "
                    "--features_path (the file to write)"
                )
            return
        if bool(self.dataset.root) == bool(self.features_path):
            raise ConfigError("give exactly one of --dataset.root or --features_path")
        if self.policy.path and not self.dataset.root:
            raise ConfigError(
                "--policy.path builds z_vla from --dataset.root's frames; a --features_path file has its own"
            )
        if command == "train" and not self.output_dir:
            raise ConfigError("torl-stage train needs --output_dir")
        if command == "eval":
            if not self.estimator_path:
                raise ConfigError(
                    "torl-stage eval needs --estimator_path (a directory written by torl-stage train)"
                )
            check_dir("--estimator_path", self.estimator_path)


def _load(cfg: TorlStageConfig, dims: ContextDims):
    if cfg.dataset.root and cfg.policy.path:
        return samples_with_reference_tokens(
            cfg.dataset.root, cfg.policy.path, cfg.token_encoder_path, device=cfg.device, progress=True
        )
    if cfg.dataset.root:
        return samples_from_dataset(cfg.dataset.root, dims)
    return samples_from_features(cfg.features_path), None


def _print_metrics(metrics: dict) -> None:
    print(
        f"accuracy {metrics['accuracy']:.4f} over {metrics['num_chunks']} chunks (mean confidence {metrics['mean_confidence']:.3f})"
    )
    for label, acc in metrics["per_stage_accuracy"].items():
        print(f"  {label:>12s}: {'n/a' if acc is None else f'{acc:.4f}'}")
    labels = metrics["labels"]
    print("confusion (rows annotated, cols predicted):")
    print(" " * 13 + " ".join(f"{lab[:10]:>10s}" for lab in labels))
    for lab, row in zip(labels, metrics["confusion"]):
        print(f"{lab[:12]:>12s} " + " ".join(f"{v:>10d}" for v in row))


def main(argv: list[str] | None = None) -> dict:
    command, cfg = parse_command_or_exit(TorlStageConfig, COMMANDS, args=argv, prog="torl-stage")
    try:
        cfg.check(command)
    except ConfigError as exc:
        print(f"torl-stage {command}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    return run(command, cfg)


def run(command: str, cfg: TorlStageConfig) -> dict:
    import torch

    from lerobot_torl.rl.stage.estimator import (
        StageEstimator,
        evaluate_estimator,
        load_estimator,
        save_estimator,
        split_episodes,
        train_estimator,
    )

    check_choice("command", command, COMMANDS)
    if command == "features":
        samples, _ = samples_with_reference_tokens(
            cfg.dataset.root, cfg.policy.path, cfg.token_encoder_path, device=cfg.device, progress=True
        )
        save_features(samples, cfg.features_path)
        print(
            json.dumps(
                {
                    "chunks": int(len(samples.stage)),
                    "episodes": int(len(np.unique(samples.episode))),
                    "z_vla": int(samples.z_vla.shape[1]),
                    "output": str(cfg.features_path),
                }
            )
        )
        return {"chunks": int(len(samples.stage))}
    if command == "train":
        torch.manual_seed(cfg.seed)
        est_cfg = load_estimator_config()
        samples, labels = _load(cfg, ContextDims(z_vla=cfg.z_vla_dim))
        z_dim = samples.z_vla.shape[1] if samples.z_vla is not None else cfg.z_vla_dim
        est = dataclasses.replace(
            est_cfg,
            use_vla_token=cfg.use_vla_token,
            dims=ContextDims(z_vla=z_dim, history=samples.wrench_history.shape[1]),
            stage_labels=labels or est_cfg.stage_labels,
        )
        if samples.stage.max() >= len(est.stage_labels):
            raise ValueError(
                f"stage label {samples.stage.max()} is outside the {len(est.stage_labels)} configured labels {est.stage_labels}"
            )
        train, held = split_episodes(samples.episode, cfg.held_out, seed=cfg.seed)
        model = StageEstimator(est)
        train_estimator(model, samples.select(train), epochs=cfg.epochs, seed=cfg.seed, progress=True)
        metrics = evaluate_estimator(model, samples.select(held))
        metrics["held_out_episodes"] = sorted(int(e) for e in np.unique(samples.episode[held]))
        save_estimator(model, cfg.output_dir, metrics)
        print(f"stage estimator written to {cfg.output_dir}; held-out report:")
    else:
        model = load_estimator(cfg.estimator_path)
        samples, _ = _load(cfg, model.cfg.dims)
        metrics = evaluate_estimator(model, samples)
    _print_metrics(metrics)
    print(json.dumps({"accuracy": metrics["accuracy"]}))
    return metrics


def cli() -> None:
    main()


if __name__ == "__main__":
    cli()
