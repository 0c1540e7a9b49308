"""``torl-token-encoder``: train the z_vla token encoder on a frozen reference checkpoint (paper App. A.3, docs/reference.md "Interface for Stage II").

    torl-token-encoder train --policy.path=outputs/train/ref/checkpoints/last/pretrained_model \\
        --dataset.root=data/sim_demos --output_dir=outputs/token_encoder --steps=2000

The reference model stays frozen (its prefix hidden states are computed under no_grad); only the encoder
and its reconstruction decoder learn. Load the result with ``VLATokenEncoder.load(dir)`` (frozen) and pass
it to ``TorlReferencePolicy.reference_query(batch, token_encoder=...)``.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_torl.config_errors import ConfigError, check_range, parse_command_or_exit

logger = logging.getLogger("torl-token-encoder")
COMMANDS = ("train",)


@dataclass
class EncoderDatasetConfig:
    root: str = ""  # LeRobot v3 dataset in the project schema
    repo_id: str = "local/dataset"  # repo id recorded for the dataset


@dataclass
class EncoderReferenceConfig:
    path: str = ""  # torl_reference checkpoint directory (…/pretrained_model: config.json, model.safetensors, processors)


@dataclass
class TokenEncoderTrainConfig:
    policy: EncoderReferenceConfig = field(default_factory=EncoderReferenceConfig)
    dataset: EncoderDatasetConfig = field(default_factory=EncoderDatasetConfig)
    output_dir: str = ""  # where token_encoder.{json,safetensors} go
    steps: int = 2000  # gradient steps
    batch_size: int = 8
    lr: float = 3e-4  # AdamW learning rate
    d_model: int = 256  # encoder width
    num_layers: int = 2  # encoder layers
    device: str | None = None  # torch device (None: the checkpoint's)
    num_workers: int = 0  # DataLoader workers
    seed: int = 0

    def __post_init__(self) -> None:
        if not (Path(self.policy.path) / "config.json").is_file():
            raise ConfigError(
                f"--policy.path={self.policy.path!r}: no config.json (expected a pretrained_model directory)"
            )
        if not (Path(self.dataset.root) / "meta" / "info.json").is_file():
            raise ConfigError(
                f"--dataset.root={self.dataset.root!r}: no meta/info.json (not a LeRobot dataset)"
            )
        if not self.output_dir:
            raise ConfigError("--output_dir is required (where the token encoder is written)")
        for flag, value in (
            ("--steps", self.steps),
            ("--batch_size", self.batch_size),
            ("--d_model", self.d_model),
            ("--num_layers", self.num_layers),
        ):
            check_range(flag, value, low=1)
        check_range("--lr", self.lr, low=0.0, low_open=True)
        check_range("--num_workers", self.num_workers, low=0)


def train(args: TokenEncoderTrainConfig) -> Path:
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors
    from tqdm import tqdm

    import lerobot_policy_torl  # noqa: F401 - registers the policy and processor steps
    from lerobot_torl.data.processor_steps import register_training_dataset

    from .modeling_torl_reference import TorlReferencePolicy
    from .token_encoder import TokenEncoderConfig, VLATokenEncoder

    torch.manual_seed(args.seed)
    policy = TorlReferencePolicy.from_pretrained(args.policy.path)
    if args.device:
        policy.config.device = args.device
        policy.to(args.device)
    device = next(policy.parameters()).device
    for p in policy.parameters():
        p.requires_grad_(False)
    policy.eval()
    preprocessor, _ = make_pre_post_processors(
        policy.config,
        pretrained_path=str(args.policy.path),
        preprocessor_overrides={"device_processor": {"device": str(device)}},
    )
    dataset = LeRobotDataset(args.dataset.repo_id, root=args.dataset.root)
    register_training_dataset(args.dataset.root, dataset.meta.fps)  # the batches' wrench windows come from it
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=args.batch_size, shuffle=True, drop_last=True, num_workers=args.num_workers
    )
    if len(loader) == 0:
        raise SystemExit(
            f"torl-token-encoder: error: --batch_size={args.batch_size} exceeds the dataset's {len(dataset)} frames"
        )

    def prefix_of(raw):
        with torch.no_grad():
            batch = preprocessor(raw)
            prefix, valid, _ = policy.prefix_features(batch)
        return prefix.float(), valid

    first = next(iter(loader))
    prefix, valid = prefix_of(first)
    encoder = VLATokenEncoder(
        TokenEncoderConfig(
            d_vl=prefix.shape[-1], max_len=prefix.shape[1], d_model=args.d_model, num_layers=args.num_layers
        )
    ).to(device)
    optimizer = torch.optim.AdamW(encoder.parameters(), lr=args.lr)
    step, losses = 0, []
    bar = tqdm(total=args.steps, desc="token encoder", unit="step")
    while step < args.steps:
        for raw in loader:
            prefix, valid = prefix_of(raw)
            loss = encoder.reconstruction_loss(prefix, valid)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            losses.append(loss.item())
            step += 1
            bar.update(1)
            bar.set_postfix(loss=f"{losses[-1]:.4f}")
            if step % 50 == 0 or step == 1:
                logger.info("step %d reconstruction_loss %.5f", step, losses[-1])
            if step >= args.steps:
                break
    bar.close()
    out = encoder.save(args.output_dir)
    print(f"reconstruction_loss first={losses[0]:.5f} last={losses[-1]:.5f}")
    print(f"saved token encoder (frozen at load) to {out}")
    return out


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    # A bad flag is one "error:" line and exit 2, before anything is read (config_errors.ConfigError).
    command, cfg = parse_command_or_exit(
        TokenEncoderTrainConfig, COMMANDS, args=argv, prog="torl-token-encoder"
    )
    if command == "train":
        train(cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
