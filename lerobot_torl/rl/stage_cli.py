"""``torl-stage``: train and evaluate the stage estimator on per-chunk stage annotations.

    torl-stage features --dataset_root data/latchbox_demos --reference_path <torl_reference> \
        --token_encoder_path <dir> --output chunk_features.safetensors
    torl-stage train --features chunk_features.safetensors --output outputs/stage_estimator
    torl-stage train --dataset_root data/latchbox_demos --reference_path <torl_reference> --token_encoder_path <dir> \
        --output outputs/stage_estimator                                  # the same, without the file
    torl-stage eval  --estimator outputs/stage_estimator --features held_out_features.safetensors
    torl-stage train --dataset_root data/latchbox_demos --output outputs/stage_estimator --no_vla_token

``--dataset_root`` reads a LeRobot dataset in the project schema (state, wrench, stage columns) and forms
one sample per K-frame chunk with its J-sample wrench history (0.2 s spacing). The z_vla stream comes from
the frozen reference the estimator will be deployed with: with ``--reference_path`` and
``--token_encoder_path`` every chunk's first frame (its camera images, state, wrench and task) goes through
one ``reference_query``, the same call Stage II and the deployed ``torl`` policy make, and its z_vla is the
sample's. ``features`` writes those samples as a safetensors file with proprio (N,7), wrench (N,12),
wrench_history (N,J,12), z_vla (N,D), stage (N,), episode (N,) rows, one per chunk in execution order,
which ``--features`` reads back. ``--no_vla_token`` trains without the stream.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from lerobot_torl.data.io import atomic_path
from lerobot_torl.rl.config import ContextDims, load_stage2_config



def samples_from_dataset(root: str | Path, dims: ContextDims):
    samples, labels, _ = _dataset_chunks(root, dims)
    return samples, labels


def _dataset_chunks(root: str | Path, dims: ContextDims):
    """(StageSamples without z_vla, stage labels, global frame index of each chunk's first frame)."""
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
    return StageSamples(state[t], wrench[t], hist, None, stage[t], episode[t]), labels, cols["index"][t]


def samples_with_reference_tokens(root: str | Path, reference_path: str, token_encoder_path: str, *, device: str = "cpu",
                                  progress: bool = False, episodes=None):
    """The dataset's chunk samples with z_vla from the frozen reference: one ``reference_query`` per chunk on
    its first frame (images, state, wrench, task) and the same wrench history the sample carries.
    ``episodes`` (episode indices) keeps only those episodes' chunks (fewer queries)."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    from lerobot_torl.rl.sim_adapter import TorlReferenceSide, token_encoder_width

    dims = ContextDims(z_vla=token_encoder_width(token_encoder_path))
    samples, labels, index = _dataset_chunks(root, dims)
    if episodes is not None:
        keep = np.isin(samples.episode, list(episodes))
        samples, index = samples.select(keep), index[keep]
    reference = TorlReferenceSide(str(reference_path), dims, "", token_encoder_path, device=device)
    dataset = LeRobotDataset("local/stage_features", root=root)
    z_vla = np.zeros((len(index), dims.z_vla), np.float32)
    with torch.no_grad():
        for row, frame in enumerate(tqdm(index, desc="reference queries", disable=not progress)):
            item = dataset[int(frame)]
            raw = {k: v[None] for k, v in item.items() if k.startswith("observation.") and isinstance(v, torch.Tensor)}
            raw["task"] = [item["task"]]
            z_vla[row] = reference.query_lerobot(raw, samples.wrench_history[row]).z_vla
    samples.z_vla = z_vla
    return samples, labels


def save_features(samples, path: str | Path) -> Path:
    """The ``--features`` file: one row per chunk (written to a temporary name, then renamed)."""
    from safetensors.numpy import save_file

    path = Path(path)
    tensors = {"proprio": samples.proprio, "wrench": samples.wrench, "wrench_history": samples.wrench_history,
               "stage": samples.stage.astype(np.int64), "episode": samples.episode.astype(np.int64)}
    if samples.z_vla is not None:
        tensors["z_vla"] = samples.z_vla
    with atomic_path(path) as tmp:
        save_file({k: np.ascontiguousarray(v) for k, v in tensors.items()}, str(tmp))
    return path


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
    if bool(args.reference_path) != bool(args.token_encoder_path):
        raise SystemExit("torl-stage: --reference_path and --token_encoder_path go together (z_vla comes from both)")
    if args.reference_path and not args.dataset_root:
        raise SystemExit("torl-stage: --reference_path builds z_vla from --dataset_root's frames; a --features file has its own")
    if args.dataset_root and args.reference_path:
        return samples_with_reference_tokens(args.dataset_root, args.reference_path, args.token_encoder_path, device=args.device, progress=True)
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
    for name in ("train", "eval", "features"):
        p = sub.add_parser(name, help="write per-chunk features with z_vla from the reference" if name == "features" else f"{name} the stage estimator")
        p.add_argument("--dataset_root", required=name == "features", help="LeRobot dataset in the project schema")
        p.add_argument("--reference_path", required=name == "features", help="torl_reference checkpoint: z_vla from its queries")
        p.add_argument("--token_encoder_path", required=name == "features", help="the reference's frozen token encoder")
        p.add_argument("--device", default="cpu", help="where the reference runs")
        if name == "features":
            p.add_argument("--output", required=True, help="safetensors file to write")
            continue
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
    if args.command == "features":
        samples, _ = samples_with_reference_tokens(args.dataset_root, args.reference_path, args.token_encoder_path, device=args.device, progress=True)
        save_features(samples, args.output)
        print(json.dumps({"chunks": int(len(samples.stage)), "episodes": int(len(np.unique(samples.episode))), "z_vla": int(samples.z_vla.shape[1]),
                          "output": str(args.output)}))
        return {"chunks": int(len(samples.stage))}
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
