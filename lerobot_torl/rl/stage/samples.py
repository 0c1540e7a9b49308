"""A dataset (or a features file) as stage-estimator samples: one sample per K-frame chunk.

Each sample is a chunk's first frame: proprio, wrench, its J-sample wrench history (``HISTORY_SPACING_S`` apart,
clamped at the episode start, as the reference was trained on), the stage label, the episode and, with a frozen
reference, its z_vla (one ``reference_query`` per chunk, the call Stage II and the deployed ``torl`` policy make).
Read by ``torl-stage`` and ``torl-eval plots``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_torl.data.io import atomic_path
from lerobot_torl.rl.config import ContextDims


def samples_from_dataset(root: str | Path, dims: ContextDims):
    samples, labels, _ = _dataset_chunks(root, dims)
    return samples, labels


def _dataset_chunks(root: str | Path, dims: ContextDims):
    """(StageSamples without z_vla, stage labels, global frame index of each chunk's first frame)."""
    from lerobot_torl.data import io, schema
    from lerobot_torl.rl.stage.estimator import StageSamples

    cols = io.load_columns(root, [schema.STATE, schema.WRENCH, schema.STAGE, "episode_index", "frame_index"])
    if len(cols["index"]) == 0:
        raise ValueError(f"{root}: the dataset has no frames")
    info = io.read_info(root)
    labels = tuple(schema.stage_labels_of(info.get("features", {})))
    state, wrench = cols[schema.STATE].astype(np.float32), cols[schema.WRENCH].astype(np.float32)
    stage, episode = (
        cols[schema.STAGE].reshape(-1).astype(np.int64),
        cols["episode_index"].reshape(-1).astype(np.int64),
    )
    starts = []
    for ep in np.unique(episode):
        starts.extend(np.flatnonzero(episode == ep)[:: dims.chunk])
    t = np.array(starts)
    # The same J-sample history (HISTORY_SPACING_S apart, clamped at the episode start) the reference is trained on.
    from lerobot_torl.data.wrench import HISTORY_SPACING_S, WrenchWindowTable

    table = WrenchWindowTable(
        {"index": cols["index"], "episode_index": episode, schema.WRENCH: wrench},
        fps=float(info["fps"]),
        history_len=dims.history,
        history_window_s=HISTORY_SPACING_S * dims.history,
    )
    hist = table.windows(cols["index"][t]).history
    return StageSamples(state[t], wrench[t], hist, None, stage[t], episode[t]), labels, cols["index"][t]


def samples_with_reference_tokens(
    root: str | Path,
    reference_path: str,
    token_encoder_path: str,
    *,
    device: str = "cpu",
    progress: bool = False,
    episodes=None,
):
    """The dataset's chunk samples with z_vla from the frozen reference: one ``reference_query`` per chunk on
    its first frame (images, state, wrench, task) and the same wrench history the sample carries.
    ``episodes`` (episode indices) keeps only those episodes' chunks (fewer queries)."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from tqdm import tqdm

    from lerobot_torl.rl.reference import TorlReferenceSide, token_encoder_width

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
            raw = {
                k: v[None]
                for k, v in item.items()
                if k.startswith("observation.") and isinstance(v, torch.Tensor)
            }
            raw["task"] = [item["task"]]
            z_vla[row] = reference.query_lerobot(raw, samples.wrench_history[row]).z_vla
    samples.z_vla = z_vla
    return samples, labels


def save_features(samples, path: str | Path) -> Path:
    """The ``--features`` file: one row per chunk (written to a temporary name, then renamed)."""
    from safetensors.numpy import save_file

    path = Path(path)
    tensors = {
        "proprio": samples.proprio,
        "wrench": samples.wrench,
        "wrench_history": samples.wrench_history,
        "stage": samples.stage.astype(np.int64),
        "episode": samples.episode.astype(np.int64),
    }
    if samples.z_vla is not None:
        tensors["z_vla"] = samples.z_vla
    with atomic_path(path) as tmp:
        save_file({k: np.ascontiguousarray(v) for k, v in tensors.items()}, str(tmp))
    return path


def samples_from_features(path: str | Path):
    from safetensors.numpy import load_file

    from lerobot_torl.rl.stage.estimator import StageSamples

    data = load_file(str(path))
    needed = ("proprio", "wrench", "wrench_history", "stage", "episode")
    missing = [k for k in needed if k not in data]
    if missing:
        raise ValueError(f"{path}: missing tensors {missing}; expected {list(needed)} (+ z_vla)")
    return StageSamples(
        data["proprio"],
        data["wrench"],
        data["wrench_history"],
        data.get("z_vla"),
        data["stage"].astype(np.int64),
        data["episode"].astype(np.int64),
    )
