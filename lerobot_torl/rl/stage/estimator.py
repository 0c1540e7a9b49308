"""Stage estimator (paper App. A.3, docs/online.md): a chunk-level classifier that reuses the reference query's features.

Stream projectors (proprioception, z_vla, wrench context = w_t + centred history) -> sum + position
embedding per chunk -> temporal transformer over the last ``window`` chunks -> stage head on the newest
chunk -> label + confidence (softmax max). Trained with cross-entropy on per-chunk stage annotations;
``evaluate`` gives per-stage accuracy and a confusion matrix on held-out episodes.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from lerobot_torl.data.io import staged_output
from lerobot_torl.rl.config import ContextDims, EstimatorConfig


@dataclass
class StageSamples:
    """Per-chunk estimator inputs of many episodes (rows in execution order within each episode)."""

    proprio: np.ndarray  # (N, 7)
    wrench: np.ndarray  # (N, 12)
    wrench_history: np.ndarray  # (N, J, 12) raw, oldest first
    z_vla: np.ndarray | None  # (N, D) or None when the VLA token stream is off
    stage: np.ndarray  # (N,) int label index
    episode: np.ndarray  # (N,) int

    def select(self, mask: np.ndarray) -> "StageSamples":
        return StageSamples(
            self.proprio[mask],
            self.wrench[mask],
            self.wrench_history[mask],
            None if self.z_vla is None else self.z_vla[mask],
            self.stage[mask],
            self.episode[mask],
        )


class StageEstimator(nn.Module):
    def __init__(self, cfg: EstimatorConfig):
        super().__init__()
        self.cfg = cfg
        d, m = cfg.dims, cfg.d_model
        self.proprio_proj = nn.Sequential(nn.Linear(d.proprio, m), nn.LayerNorm(m))
        self.wrench_proj = nn.Sequential(nn.Linear(d.wrench * (1 + d.history), m), nn.LayerNorm(m))
        self.vla_proj = nn.Sequential(nn.Linear(d.z_vla, m), nn.LayerNorm(m)) if cfg.use_vla_token else None
        self.position = nn.Parameter(torch.zeros(cfg.window, m))
        layer = nn.TransformerEncoderLayer(
            m, cfg.num_heads, dim_feedforward=2 * m, dropout=0.0, batch_first=True, norm_first=True
        )
        self.temporal = nn.TransformerEncoder(layer, cfg.num_layers, enable_nested_tensor=False)
        self.head = nn.Sequential(nn.LayerNorm(m), nn.Linear(m, len(cfg.stage_labels)))
        for name in ("proprio", "wrench", "z"):
            self.register_buffer(f"{name}_mean", torch.zeros(self._width(name)))
            self.register_buffer(f"{name}_std", torch.ones(self._width(name)))

    def _width(self, name: str) -> int:
        d = self.cfg.dims
        return {"proprio": d.proprio, "wrench": d.wrench * (1 + d.history), "z": d.z_vla}[name]

    @staticmethod
    def wrench_context(wrench: np.ndarray | torch.Tensor, history: np.ndarray | torch.Tensor):
        """[w_t, history - w_t] flattened: the same current-centred cue the refiner sees."""
        lib = torch if isinstance(wrench, torch.Tensor) else np
        centred = history - wrench[..., None, :]
        flat = centred.reshape(*centred.shape[:-2], -1)
        return lib.cat([wrench, flat], -1) if lib is torch else np.concatenate([wrench, flat], -1)

    @torch.no_grad()
    def fit_normalizer(self, samples: StageSamples) -> None:
        wrench = self.wrench_context(samples.wrench, samples.wrench_history)
        pairs = [("proprio", samples.proprio), ("wrench", wrench)] + (
            [("z", samples.z_vla)] if self.vla_proj is not None else []
        )
        for name, x in pairs:
            getattr(self, f"{name}_mean").copy_(torch.as_tensor(x.mean(0), dtype=torch.float32))
            getattr(self, f"{name}_std").copy_(
                torch.as_tensor(np.maximum(x.std(0), 1e-3), dtype=torch.float32)
            )

    def forward(
        self, proprio: torch.Tensor, wrench_ctx: torch.Tensor, z_vla: torch.Tensor | None, pad: torch.Tensor
    ) -> torch.Tensor:
        """Inputs (B, W, ·) oldest first, ``pad`` (B, W) True where no chunk exists yet -> logits (B, S)."""
        x = self.proprio_proj((proprio - self.proprio_mean) / self.proprio_std)
        x = x + self.wrench_proj((wrench_ctx - self.wrench_mean) / self.wrench_std)
        if self.vla_proj is not None:
            x = x + self.vla_proj((z_vla - self.z_mean) / self.z_std)
        x = x + self.position[-x.shape[1] :]
        h = self.temporal(x, src_key_padding_mask=pad)
        return self.head(h[:, -1])

    @torch.no_grad()
    def predict(self, proprio, wrench_ctx, z_vla, pad) -> tuple[np.ndarray, np.ndarray]:
        self.eval()
        device = self.position.device  # callers build the window on the CPU; the model may sit elsewhere
        proprio, wrench_ctx, pad = proprio.to(device), wrench_ctx.to(device), pad.to(device)
        z_vla = None if z_vla is None else z_vla.to(device)
        probs = torch.softmax(self.forward(proprio, wrench_ctx, z_vla, pad), dim=-1)
        conf, label = probs.max(dim=-1)
        return label.cpu().numpy(), conf.cpu().numpy()


def make_windows(samples: StageSamples, window: int) -> dict[str, np.ndarray]:
    """For every chunk, the window of its episode's last ``window`` chunks (left-padded, oldest first)."""
    n = len(samples.stage)
    index = np.zeros((n, window), dtype=np.int64)
    pad = np.ones((n, window), dtype=bool)
    for ep in np.unique(samples.episode):
        rows = np.flatnonzero(samples.episode == ep)
        for pos, row in enumerate(rows):
            take = rows[max(0, pos - window + 1) : pos + 1]
            index[row, window - len(take) :] = take
            pad[row, window - len(take) :] = False
    wrench = StageEstimator.wrench_context(samples.wrench, samples.wrench_history)
    out = {"proprio": samples.proprio[index], "wrench": wrench[index], "pad": pad, "stage": samples.stage}
    if samples.z_vla is not None:
        out["z_vla"] = samples.z_vla[index]
    return out


def _tensors(windows: dict[str, np.ndarray], rows: np.ndarray) -> tuple:
    f = lambda k: torch.as_tensor(windows[k][rows], dtype=torch.float32)  # noqa: E731
    z = f("z_vla") if "z_vla" in windows else None
    return f("proprio"), f("wrench"), z, torch.as_tensor(windows["pad"][rows])


def train_estimator(
    model: StageEstimator,
    samples: StageSamples,
    *,
    epochs: int = 30,
    batch_size: int = 256,
    lr: float = 1e-3,
    seed: int = 0,
    progress: bool = False,
) -> list[float]:
    """Cross-entropy on the stage label of each window's newest chunk; returns per-epoch mean loss."""
    from tqdm import tqdm

    if model.vla_proj is not None and samples.z_vla is None:
        raise ValueError(
            "estimator.use_vla_token is on but the samples carry no z_vla: build them from the reference (torl-stage --policy.path/--token_encoder_path, or a --features_path file with z_vla) or train with --use_vla_token=false"
        )
    model.fit_normalizer(samples)
    windows = make_windows(samples, model.cfg.window)
    labels = torch.as_tensor(windows["stage"], dtype=torch.long)
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    rng = np.random.default_rng(seed)
    history = []
    for _ in tqdm(range(epochs), desc="stage estimator", disable=not progress):
        model.train()
        order = rng.permutation(len(labels))
        total = 0.0
        for start in range(0, len(order), batch_size):
            rows = order[start : start + batch_size]
            logits = model(*_tensors(windows, rows))
            loss = nn.functional.cross_entropy(logits, labels[rows])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            total += loss.item() * len(rows)
        history.append(total / len(order))
    return history


def evaluate_estimator(model: StageEstimator, samples: StageSamples) -> dict:
    """Overall and per-stage accuracy and the confusion matrix (rows = annotated, cols = predicted)."""
    windows = make_windows(samples, model.cfg.window)
    rows = np.arange(len(samples.stage))
    pred, conf = model.predict(*_tensors(windows, rows))
    labels = model.cfg.stage_labels
    confusion = np.zeros((len(labels), len(labels)), dtype=np.int64)
    np.add.at(confusion, (samples.stage, pred), 1)
    per_stage = {
        labels[i]: (float(confusion[i, i] / confusion[i].sum()) if confusion[i].sum() else None)
        for i in range(len(labels))
    }
    return {
        "accuracy": float((pred == samples.stage).mean()),
        "per_stage_accuracy": per_stage,
        "confusion": confusion.tolist(),
        "labels": list(labels),
        "mean_confidence": float(conf.mean()),
        "num_chunks": int(len(rows)),
    }


def split_episodes(
    episodes: np.ndarray, held_out_fraction: float, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks (train, held_out) splitting whole episodes."""
    unique = np.unique(episodes)
    if len(unique) < 2:
        raise ValueError(f"need at least 2 episodes to hold some out, got {len(unique)}")
    rng = np.random.default_rng(seed)
    n_held = max(1, int(round(held_out_fraction * len(unique))))
    held = rng.choice(unique, size=n_held, replace=False)
    held_mask = np.isin(episodes, held)
    return ~held_mask, held_mask


def save_estimator(model: StageEstimator, out_dir: str | Path, metrics: dict | None = None) -> Path:
    out_dir = Path(out_dir)
    with staged_output(out_dir, overwrite=True) as staging:  # a crash mid-write keeps the previous estimator
        staging.mkdir()
        save_file(
            {k: v.contiguous() for k, v in model.state_dict().items()}, str(staging / "model.safetensors")
        )
        (staging / "config.json").write_text(json.dumps(asdict(model.cfg), indent=1))
        if metrics is not None:
            (staging / "metrics.json").write_text(json.dumps(metrics, indent=1))
    return out_dir


def load_estimator(path: str | Path) -> StageEstimator:
    path = Path(path)
    if not (path / "config.json").is_file():
        raise FileNotFoundError(f"{path / 'config.json'} not found: not a stage-estimator directory")
    data = json.loads((path / "config.json").read_text())
    data["dims"] = ContextDims(**data["dims"])
    data["stage_labels"] = tuple(data["stage_labels"])
    model = StageEstimator(EstimatorConfig(**data))
    model.load_state_dict(load_file(str(path / "model.safetensors")))
    return model.eval()


class OnlineStageRouter:
    """Per-query routing at run time: keeps the last ``window`` chunk features, predicts, gates."""

    def __init__(self, model: StageEstimator, gate):
        self.model, self.gate = model.eval(), gate
        self.reset()

    def reset(self) -> None:
        self._buffer: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = []
        self.gate.reset()

    @torch.no_grad()
    def route(
        self, proprio: np.ndarray, wrench: np.ndarray, wrench_history: np.ndarray, z_vla: np.ndarray | None
    ) -> tuple[str, str, float]:
        w = self.model.cfg.window
        self._buffer = (
            self._buffer + [(proprio, StageEstimator.wrench_context(wrench, wrench_history), z_vla)]
        )[-w:]
        n = len(self._buffer)
        pad = np.ones((1, w), dtype=bool)
        pad[0, w - n :] = False
        d = self.model.cfg.dims
        p = np.zeros((1, w, d.proprio), np.float32)
        wc = np.zeros((1, w, d.wrench * (1 + d.history)), np.float32)
        z = np.zeros((1, w, d.z_vla), np.float32) if self.model.vla_proj is not None else None
        for i, (pi, wi, zi) in enumerate(self._buffer):
            p[0, w - n + i], wc[0, w - n + i] = pi, wi
            if z is not None:
                z[0, w - n + i] = zi
        label, conf = self.model.predict(
            torch.from_numpy(p),
            torch.from_numpy(wc),
            None if z is None else torch.from_numpy(z),
            torch.from_numpy(pad),
        )
        name = self.model.cfg.stage_labels[int(label[0])]
        return self.gate.update(name, float(conf[0])), name, float(conf[0])
