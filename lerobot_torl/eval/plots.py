"""``torl-eval plots``: the paper's diagnostic figures from a trained reference and stage estimator.

- ``future_wrench_norms.png`` (Fig. 13): measured vs predicted future fingertip-force norm over the H-step
  horizon, for a few query times inside contact segments;
- ``future_wrench_components.png`` (Fig. 11): per-component predicted vs measured future wrench at one query;
- ``stage_trace.png`` (Fig. 9): chunk-level stage estimate (and confidence) vs the ground-truth label over
  an episode.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.figures import save_figure


def contact_queries(root: Path, count: int, horizon: int) -> list[int]:
    """Global indices of ``count`` frames where a pad is loaded and ``horizon`` frames of the episode remain."""
    from lerobot_torl.data.io import load_columns

    cols = load_columns(root, ["episode_index", "frame_index", schema.WRENCH])
    force = np.linalg.norm(cols[schema.WRENCH].reshape(-1, 2, 6)[:, :, :3], axis=2).max(axis=1)
    episode = cols["episode_index"]
    last = {int(e): int(cols["frame_index"][episode == e].max()) for e in np.unique(episode)}
    ok = (force > 1.0) & np.array(
        [cols["frame_index"][i] + horizon <= last[int(e)] for i, e in enumerate(episode)]
    )
    candidates = cols["index"][ok]
    if len(candidates) == 0:
        raise ValueError(f"{root}: no frame with fingertip contact (> 1 N) and a full horizon left")
    picks = np.linspace(0, len(candidates) - 1, num=min(count, len(candidates))).round().astype(int)
    return [int(candidates[i]) for i in picks]


def future_wrench_figures(
    policy_path: str | Path,
    dataset_root: str | Path,
    out_dir: str | Path,
    queries: int = 4,
    device: str = "cpu",
) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import torch
    from lerobot.datasets.factory import resolve_delta_timestamps
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from lerobot_torl.data.processor_steps import WRENCH_FUTURE_RESIDUAL, register_training_dataset
    from lerobot_torl.eval.actors import LeRobotPolicyActor

    actor = LeRobotPolicyActor(policy_path, task_description="", device=device, name="reference")
    policy, horizon = actor.policy, actor.policy.config.chunk_size
    root = Path(dataset_root)
    meta_ds = LeRobotDataset("local/plots", root=root)
    register_training_dataset(root, meta_ds.meta.fps)  # the measured future wrench comes from this dataset
    dataset = LeRobotDataset(
        "local/plots", root=root, delta_timestamps=resolve_delta_timestamps(policy.config, meta_ds.meta)
    )
    indices = contact_queries(root, queries, horizon)
    std = np.asarray(
        actor.preprocessor.steps[
            [type(s).__name__ for s in actor.preprocessor.steps].index("WrenchWindowsProcessorStep")
        ].wrench_std,
        np.float32,
    )
    measured, predicted = [], []
    for index in indices:
        item = dataset[index]
        batch = {k: (v.unsqueeze(0) if isinstance(v, torch.Tensor) else [v]) for k, v in item.items()}
        batch = actor.preprocessor(batch)
        current = item[schema.WRENCH].numpy().reshape(-1, 12)[-1]
        measured.append(batch[WRENCH_FUTURE_RESIDUAL][0].cpu().numpy() * std + current)
        with torch.inference_mode():
            generator = torch.Generator().manual_seed(0)
            noise = torch.randn((1, horizon, policy.config.max_action_dim), generator=generator).to(device)
            predicted.append(policy.predict_future_wrench(batch, noise=noise)["absolute"][0].cpu().numpy())
    t = np.arange(horizon) / schema.FPS
    paths = []

    fig, axes = plt.subplots(1, len(indices), figsize=(4.2 * len(indices), 3.4), squeeze=False)
    for ax, index, m, p in zip(axes[0], indices, measured, predicted, strict=True):
        for pad, (colour, offset) in zip(schema.PADS, (("tab:blue", 0), ("tab:red", 6)), strict=True):
            ax.plot(
                t, np.linalg.norm(m[:, offset : offset + 3], axis=1), color=colour, label=f"{pad} measured"
            )
            ax.plot(
                t,
                np.linalg.norm(p[:, offset : offset + 3], axis=1),
                color=colour,
                linestyle="--",
                label=f"{pad} predicted",
            )
        ax.set_title(f"query at frame index {index}")
        ax.set_xlabel("horizon [s]")
        ax.set_ylabel("|force| [N]")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle("Future fingertip force: measured vs predicted by the reference (paper Fig. 13)")
    fig.tight_layout()
    paths.append(save_figure(fig, Path(out_dir) / "future_wrench_norms.png"))

    fig, axes = plt.subplots(2, 6, figsize=(18, 5.5), sharex=True)
    m, p = measured[0], predicted[0]
    for i, name in enumerate(schema.WRENCH_NAMES):
        ax = axes[i // 6][i % 6]
        ax.plot(t, m[:, i], label="measured")
        ax.plot(t, p[:, i], linestyle="--", label="predicted")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"Per-component future wrench at frame index {indices[0]} (paper Fig. 11)")
    fig.tight_layout()
    paths.append(save_figure(fig, Path(out_dir) / "future_wrench_components.png"))
    return paths


def stage_trace_figure(
    estimator_path: str | Path,
    dataset_root: str | Path,
    episode: int,
    out_dir: str | Path,
    reference_path: str | Path | None = None,
    token_encoder_path: str | Path | None = None,
) -> Path:
    """Fig. 9. An estimator with the z_vla stream needs the reference and its token encoder (z_vla per chunk)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lerobot_torl.rl.stage.estimator import _tensors, load_estimator, make_windows
    from lerobot_torl.rl.stage.samples import samples_from_dataset, samples_with_reference_tokens

    estimator = load_estimator(estimator_path)
    if estimator.cfg.use_vla_token:
        if reference_path is None or token_encoder_path is None:
            raise ValueError(
                f"the estimator at {estimator_path} reads z_vla: give the reference and its token encoder (--token-encoder)"
            )
        samples, labels = samples_with_reference_tokens(
            dataset_root, str(reference_path), str(token_encoder_path), episodes=[episode]
        )
    else:
        samples, labels = samples_from_dataset(dataset_root, estimator.cfg.dims)
    samples = samples.select(samples.episode == episode)
    if len(samples.stage) == 0:
        raise ValueError(f"{dataset_root}: episode {episode} has no chunks")
    windows = make_windows(samples, estimator.cfg.window)
    predicted, confidence = estimator.predict(*_tensors(windows, np.arange(len(samples.stage))))
    truth = samples.stage
    chunks = np.arange(len(truth))
    fig, (ax, ax_conf) = plt.subplots(
        2, 1, figsize=(11, 4.5), sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    ax.step(chunks, truth, where="post", label="ground truth", linewidth=2)
    ax.step(chunks, predicted, where="post", label="estimate", linestyle="--")
    ax.set_yticks(range(len(labels)), labels)
    ax.legend(loc="upper left")
    ax.grid(alpha=0.3)
    ax_conf.plot(chunks, confidence, color="tab:gray")
    ax_conf.axhline(0.9, color="tab:red", linestyle=":", label="route gate threshold 0.9")
    ax_conf.set_ylabel("confidence")
    ax_conf.set_xlabel("chunk (K = 10 steps)")
    ax_conf.legend(loc="lower right", fontsize=8)
    accuracy = float(np.mean(np.asarray(truth) == np.asarray(predicted)))
    fig.suptitle(
        f"Stage estimate vs ground truth, episode {episode}: chunk accuracy {100 * accuracy:.1f}% (paper Fig. 9)"
    )
    fig.tight_layout()
    return save_figure(fig, Path(out_dir) / "stage_trace.png")
