"""``torl-token-encoder``: train the z_vla token encoder on a frozen reference checkpoint (paper App. A.3, docs/reference.md "Interface for Stage II").

    torl-token-encoder train --policy-path outputs/train/ref/checkpoints/last/pretrained_model \\
        --dataset-root data/sim_demos --output-dir outputs/token_encoder --steps 2000

The reference model stays frozen (its prefix hidden states are computed under no_grad); only the encoder
and its reconstruction decoder learn. Load the result with ``VLATokenEncoder.load(dir)`` (frozen) and pass
it to ``TorlReferencePolicy.reference_query(batch, token_encoder=...)``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

logger = logging.getLogger("torl-token-encoder")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="torl-token-encoder", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser("train", help="train the token encoder on a frozen torl_reference checkpoint")
    train.add_argument("--policy-path", required=True, type=Path,
                       help="torl_reference checkpoint directory (…/pretrained_model with config.json, model.safetensors, "
                            "policy_preprocessor.json)")
    train.add_argument("--dataset-root", required=True, type=Path, help="LeRobot v3 dataset in the project schema")
    train.add_argument("--dataset-repo-id", default="local/dataset", help="repo id recorded for the dataset (default: %(default)s)")
    train.add_argument("--output-dir", required=True, type=Path, help="where token_encoder.{json,safetensors} go")
    train.add_argument("--steps", type=int, default=2000, help="gradient steps (default: %(default)s)")
    train.add_argument("--batch-size", type=int, default=8, help="(default: %(default)s)")
    train.add_argument("--lr", type=float, default=3e-4, help="AdamW learning rate (default: %(default)s)")
    train.add_argument("--d-model", type=int, default=256, help="encoder width (default: %(default)s)")
    train.add_argument("--num-layers", type=int, default=2, help="encoder layers (default: %(default)s)")
    train.add_argument("--device", default=None, help="torch device (default: the checkpoint's)")
    train.add_argument("--num-workers", type=int, default=0, help="DataLoader workers (default: %(default)s)")
    train.add_argument("--seed", type=int, default=0, help="(default: %(default)s)")
    return parser


def train(args: argparse.Namespace) -> Path:
    import torch
    from tqdm import tqdm

    import lerobot_policy_torl  # noqa: F401 - registers the policy and processor steps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.policies.factory import make_pre_post_processors

    from lerobot_torl.data.processor_steps import register_training_dataset

    from .modeling_torl_reference import TorlReferencePolicy
    from .token_encoder import TokenEncoderConfig, VLATokenEncoder

    if not (args.policy_path / "config.json").is_file():
        raise SystemExit(f"--policy-path {args.policy_path}: no config.json (expected a pretrained_model directory)")
    if not (args.dataset_root / "meta" / "info.json").is_file():
        raise SystemExit(f"--dataset-root {args.dataset_root}: no meta/info.json (not a LeRobot dataset)")
    torch.manual_seed(args.seed)
    policy = TorlReferencePolicy.from_pretrained(args.policy_path)
    if args.device:
        policy.config.device = args.device
        policy.to(args.device)
    device = next(policy.parameters()).device
    for p in policy.parameters():
        p.requires_grad_(False)
    policy.eval()
    preprocessor, _ = make_pre_post_processors(policy.config, pretrained_path=str(args.policy_path),
                                               preprocessor_overrides={"device_processor": {"device": str(device)}})
    dataset = LeRobotDataset(args.dataset_repo_id, root=args.dataset_root)
    register_training_dataset(args.dataset_root, dataset.meta.fps)  # the batches' wrench windows come from it
    loader = torch.utils.data.DataLoader(dataset, batch_size=args.batch_size, shuffle=True, drop_last=True,
                                         num_workers=args.num_workers)
    if len(loader) == 0:
        raise SystemExit(f"--batch-size {args.batch_size} exceeds the dataset's {len(dataset)} frames")

    def prefix_of(raw):
        with torch.no_grad():
            batch = preprocessor(raw)
            prefix, valid, _ = policy.prefix_features(batch)
        return prefix.float(), valid

    first = next(iter(loader))
    prefix, valid = prefix_of(first)
    encoder = VLATokenEncoder(TokenEncoderConfig(d_vl=prefix.shape[-1], max_len=prefix.shape[1],
                                                 d_model=args.d_model, num_layers=args.num_layers)).to(device)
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
    args = build_parser().parse_args(argv)
    if args.command == "train":
        train(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
