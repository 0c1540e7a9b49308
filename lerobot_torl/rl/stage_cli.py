"""``torl-stage``: train and evaluate the stage estimator on per-chunk stage annotations.

    torl-stage train --dataset_root data/latchbox_demos --output outputs/stage_estimator --no_vla_token
    torl-stage train --features chunk_features.safetensors --output outputs/stage_estimator
    torl-stage eval  --estimator outputs/stage_estimator --dataset_root data/held_out --no_vla_token

``--dataset_root`` reads a LeRobot dataset in the project schema (state, wrench, stage columns; no video
decode) and forms one sample per K-frame chunk with its J-sample wrench history (0.2 s spacing).
The z_vla stream needs the reference policy's tokens: pass ``--features``, a safetensors file with
proprio (N,7), wrench (N,12), wrench_history (N,J,12), z_vla (N,D), stage (N,), episode (N,) rows,
one per chunk in execution order, or turn the stream off with ``--no_vla_token``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from lerobot_torl.rl.config import ContextDims, EstimatorConfig, load_stage2_config



def samples_from_dataset(root: str | Path, dims: ContextDims):
    from lerobot_torl.data import io, schema
    from lerobot_torl.rl.estimator import StageSamples

    cols = io.load_columns(root, [schema.STATE, schema.WRENCH, schema.STAGE, "episode_index", "frame_index"])
    if len(cols["index"]) == 0:
        raise ValueError(f"{root}: the dataset has no frames")
    info = io.read_info(root)
    labels = tuple(schema.stage_labels_of(info.get("features", {})))
    state, wrench = cols[schema.STATE].astype(np.float32), cols[schema.WRENCH].astype(np.float32)
    stage, episode = cols[schema.STAGE].reshape(-1).astype(np.int64), cols["episode_index"].reshape(-1).astype(np.int64)
    starts = []
    for ep in np.unique(episode):
        starts.extend(np.flatnonzero(episode == ep)[:: dims.chunk])
    t = np.array(starts)
    # The same J-sample history (0.2 s apart, clamped at the episode start) the reference is trained on.
    from lerobot_torl.data.wrench import WrenchWindowTable

    table = WrenchWindowTable({"index": cols["index"], "episode_index": episode, schema.WRENCH: wrench},
                              fps=float(info["fps"]), history_len=dims.history, history_window_s=0.2 * dims.history)
    hist = table.windows(cols["index"][t]).history
    return StageSamples(state[t], wrench[t], hist, None, stage[t], episode[t]), labels


def samples_from_features(path: str | Path):
    from safetensors.numpy import load_file

    from lerobot_torl.rl.estimator import StageSamples

    data = load_file(str(path))
    needed = ("proprio", "wrench", "wrench_history", "stage", "episode")
    missing = [k for k in needed if k not in data]
    if missing:
        raise ValueError(f"{path}: missing tensors {missing}; expected {list(needed)} (+ z_vla)")
    return StageSamples(data["proprio"], data["wrench"], data["wrench_history"], data.get("z_vla"), data["stage"].astype(np.int64), data["episode"].astype(np.int64))


def _load(args, dims: ContextDims):
    if bool(args.dataset_root) == bool(args.features):
        raise SystemExit("torl-stage: give exactly one of --dataset_root or --features")
    if args.dataset_root:
        return samples_from_dataset(args.dataset_root, dims)
    return samples_from_features(args.features), None


def _print_metrics(metrics: dict) -> None:
    print(f"accuracy {metrics['accuracy']:.4f} over {metrics['num_chunks']} chunks (mean confidence {metrics['mean_confidence']:.3f})")
    for label, acc in metrics["per_stage_accuracy"].items():
        print(f"  {label:>12s}: {'n/a' if acc is None else f'{acc:.4f}'}")
    labels = metrics["labels"]
    print("confusion (rows annotated, cols predicted):")
    print(" " * 13 + " ".join(f"{lab[:10]:>10s}" for lab in labels))
    for lab, row in zip(labels, metrics["confusion"]):
        print(f"{lab[:12]:>12s} " + " ".join(f"{v:>10d}" for v in row))


def main(argv: list[str] | None = None) -> dict:
    import torch

    from lerobot_torl.rl.estimator import StageEstimator, evaluate_estimator, load_estimator, save_estimator, split_episodes, train_estimator

    parser = argparse.ArgumentParser(prog="torl-stage", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in ("train", "eval"):
        p = sub.add_parser(name, help=f"{name} the stage estimator")
        p.add_argument("--dataset_root", help="LeRobot dataset in the project schema")
        p.add_argument("--features", help="safetensors file of per-chunk features (with z_vla)")
        p.add_argument("--no_vla_token", action="store_true", help="train without the z_vla stream")
        if name == "train":
            p.add_argument("--output", required=True, help="directory to write the estimator to (atomic)")
            p.add_argument("--epochs", type=int, default=30)
            p.add_argument("--held_out", type=float, default=0.2, help="fraction of episodes held out for the report")
            p.add_argument("--z_vla_dim", type=int, default=ContextDims().z_vla)
            p.add_argument("--seed", type=int, default=0)
        else:
            p.add_argument("--estimator", required=True, help="directory written by torl-stage train")
    args = parser.parse_args(argv)
    if args.command == "train":
        torch.manual_seed(args.seed)
        _, _, est_cfg = load_stage2_config()
        samples, labels = _load(args, ContextDims(z_vla=args.z_vla_dim))
        z_dim = samples.z_vla.shape[1] if samples.z_vla is not None else args.z_vla_dim
        cfg = dataclasses.replace(est_cfg, use_vla_token=not args.no_vla_token, dims=ContextDims(z_vla=z_dim, history=samples.wrench_history.shape[1]), stage_labels=labels or est_cfg.stage_labels)
        if samples.stage.max() >= len(cfg.stage_labels):
            raise ValueError(f"stage label {samples.stage.max()} is outside the {len(cfg.stage_labels)} configured labels {cfg.stage_labels}")
        train, held = split_episodes(samples.episode, args.held_out, seed=args.seed)
        model = StageEstimator(cfg)
        train_estimator(model, samples.select(train), epochs=args.epochs, seed=args.seed, progress=True)
        metrics = evaluate_estimator(model, samples.select(held))
        metrics["held_out_episodes"] = sorted(int(e) for e in np.unique(samples.episode[held]))
        save_estimator(model, args.output, metrics)
        print(f"stage estimator written to {args.output}; held-out report:")
    else:
        model = load_estimator(args.estimator)
        samples, _ = _load(args, model.cfg.dims)
        metrics = evaluate_estimator(model, samples)
    _print_metrics(metrics)
    print(json.dumps({"accuracy": metrics["accuracy"]}))
    return metrics


def cli() -> None:
    main()


if __name__ == "__main__":
    cli()
