"""Replay of executed K-step chunks (paper App. A.3; docs/online.md), persisted as safetensors shards.

Each row is one executed chunk: the context c_t (z_vla, q_t, w_t, wrench history, A_ref, W_ref), the
executed chunk A_data, the policy's proposal A_policy, per-step rewards / terminal flags / control-source
labels (1 = human), and the next context c_{t+K}. Chunk labels (rho, boundary, R, gamma^n, done) are
derived from the per-step records by ``chunks.label_chunks`` and never stored, so they cannot drift.

On disk: ``<dir>/shard-<first>-<end>.safetensors`` plus ``<dir>/manifest.json`` listing them; both are
written to a temporary name and renamed, and the manifest is renamed last, so a crash at any point
leaves the previous manifest and every shard it lists intact.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from safetensors.numpy import load_file, save_file

from lerobot_torl.data.io import atomic_path, atomic_write_text
from lerobot_torl.rl.config import ContextDims
from lerobot_torl.rl.refiner.chunks import ChunkLabels, label_chunks
from lerobot_torl.rl.refiner.context import CONTEXT_FIELDS, ReferenceQuery, context_shapes

MANIFEST = "manifest.json"
REPLAY_FORMAT = 1
LABEL_FIELDS = ("rho", "intervention_dominated", "boundary", "reward", "discount", "done", "failure")


def field_specs(dims: ContextDims) -> dict[str, tuple[tuple[int, ...], type]]:
    """Every stored column: name -> (per-row shape, dtype)."""
    specs: dict[str, tuple[tuple[int, ...], type]] = {}
    for name, shape in context_shapes(dims).items():
        specs[name] = (shape, np.float32)
        specs["next_" + name] = (shape, np.float32)
    k, a = dims.chunk, dims.action
    specs.update(
        a_data=((k, a), np.float32),  # executed chunk (human steps where the human had control)
        a_policy=((k, a), np.float32),  # what the routed policy proposed for the same steps
        step_is_human=((k,), np.float32),
        step_reward=((k,), np.float32),
        step_terminated=((k,), np.uint8),
        step_valid=((k,), np.uint8),
        episode=((), np.int64),
        stage=((), np.int64),
        actor_version=(
            (),
            np.int64,
        ),  # learner step of the actor snapshot that proposed the chunk; -1 = reference
        segment_end=((), np.uint8),  # 1: the last chunk before a window exit (ChunkRecord.segment_end)
    )
    return specs


@dataclass
class ChunkRecord:
    """One executed chunk as the collector hands it to the replay."""

    context: ReferenceQuery
    a_data: np.ndarray  # (n<=K, 7) executed
    a_policy: np.ndarray  # (n<=K, 7) proposed
    step_is_human: np.ndarray  # (n,)
    step_reward: np.ndarray  # (n,)
    step_terminated: np.ndarray  # (n,)
    next_context: ReferenceQuery | None  # None only when the episode ends with this chunk
    episode: int
    stage: int = 0
    actor_version: int = -1
    episode_end: bool = False  # terminated or truncated: the episode's last chunk
    # The episode goes on but the next chunk is outside the refiner's window: this chunk ends a window
    # segment. It bootstraps onto next_context like a time-limit cut and is never a boundary (docs/online.md).
    segment_end: bool = False


class ChunkReplay:
    """Growable in-memory replay of chunk rows with atomic shard persistence. Thread-safe."""

    def __init__(
        self,
        dims: ContextDims,
        *,
        gamma: float,
        rho_int: float,
        directory: str | Path | None = None,
        initial_capacity: int = 1024,
    ):
        self.dims = dims
        self.gamma = float(gamma)
        self.rho_int = float(rho_int)
        self.directory = Path(directory) if directory is not None else None
        self.specs = field_specs(dims)
        self._capacity = max(int(initial_capacity), 1)
        self._data = {
            name: np.zeros((self._capacity, *shape), dtype=dtype)
            for name, (shape, dtype) in self.specs.items()
        }
        self._labels = {
            name: np.zeros(
                self._capacity, dtype=np.float32 if name in ("rho", "reward", "discount") else bool
            )
            for name in LABEL_FIELDS
        }
        self._sampleable = np.zeros(self._capacity, dtype=bool)
        self._episode_rows: dict[int, list[int]] = {}
        self._open_episodes: set[int] = set()
        self._size = 0
        self._actor_rows = 0
        self._saved = 0
        self._shards: list[dict] = []
        self._lock = threading.RLock()

    # -- writing -----------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._size

    def _grow(self, needed: int) -> None:
        if needed <= self._capacity:
            return
        new_capacity = max(needed, 2 * self._capacity)
        for store in (self._data, self._labels):
            for name, arr in store.items():
                grown = np.zeros((new_capacity, *arr.shape[1:]), dtype=arr.dtype)
                grown[: self._size] = arr[: self._size]
                store[name] = grown
        sampleable = np.zeros(new_capacity, dtype=bool)
        sampleable[: self._size] = self._sampleable[: self._size]
        self._sampleable = sampleable
        self._capacity = new_capacity

    def add(self, record: ChunkRecord) -> int:
        """Append one chunk; returns its row. Labels of its episode are recomputed."""
        k = self.dims.chunk
        n = len(record.step_is_human)
        if not 1 <= n <= k:
            raise ValueError(f"a chunk must have 1..K={k} executed steps, got {n}")
        for name in ("a_data", "a_policy"):
            arr = np.asarray(getattr(record, name))
            if arr.shape != (n, self.dims.action):
                raise ValueError(
                    f"ChunkRecord.{name} has shape {arr.shape}, expected ({n}, {self.dims.action})"
                )
        for name in ("step_reward", "step_terminated"):
            if len(getattr(record, name)) != n:
                raise ValueError(
                    f"ChunkRecord.{name} has {len(getattr(record, name))} steps, step_is_human has {n}"
                )
        if record.next_context is None and not record.episode_end:
            raise ValueError(
                "ChunkRecord.next_context may be None only on the episode's last chunk (episode_end=True)"
            )
        if record.segment_end and (record.episode_end or record.next_context is None):
            raise ValueError(
                "ChunkRecord.segment_end marks a window exit inside a running episode: it needs the "
                "next context and cannot be the episode's last chunk"
            )
        context = record.context.validated(self.dims)
        next_context = (record.next_context or record.context).validated(self.dims)
        with self._lock:
            if record.episode in self._episode_rows and record.episode not in self._open_episodes:
                raise ValueError(f"episode {record.episode} already ended; use a new episode index")
            self._grow(self._size + 1)
            row = self._size
            d = self._data
            for name in CONTEXT_FIELDS:
                d[name][row] = getattr(context, name)
                d["next_" + name][row] = getattr(next_context, name)
            valid = np.zeros(k, dtype=bool)
            valid[:n] = True
            # Pad a short chunk by holding its last command: padded steps are masked out everywhere.
            pad = lambda x: np.concatenate([x, np.repeat(x[-1:], k - n, axis=0)]) if n < k else x  # noqa: E731
            d["a_data"][row] = pad(np.asarray(record.a_data, np.float32))
            d["a_policy"][row] = pad(np.asarray(record.a_policy, np.float32))
            d["step_is_human"][row] = np.where(valid, pad(np.asarray(record.step_is_human, np.float32)), 0.0)
            d["step_reward"][row] = np.where(valid, pad(np.asarray(record.step_reward, np.float32)), 0.0)
            d["step_terminated"][row] = np.where(valid, pad(np.asarray(record.step_terminated, np.uint8)), 0)
            d["step_valid"][row] = valid
            d["episode"][row] = record.episode
            d["stage"][row] = record.stage
            d["actor_version"][row] = record.actor_version
            d["segment_end"][row] = record.segment_end
            self._size += 1
            self._actor_rows += int(record.actor_version >= 0)
            self._episode_rows.setdefault(record.episode, []).append(row)
            if record.episode_end:
                self._open_episodes.discard(record.episode)
            else:
                self._open_episodes.add(record.episode)
            self._relabel(record.episode)
            return row

    def _relabel(self, episode: int) -> None:
        rows = np.asarray(self._episode_rows[episode])
        labels = label_chunks(
            self._data["step_is_human"][rows],
            self._data["step_reward"][rows],
            self._data["step_terminated"][rows].astype(bool),
            self._data["step_valid"][rows].astype(bool),
            self._data["segment_end"][rows].astype(bool),
            gamma=self.gamma,
            rho_int=self.rho_int,
        )
        for name in LABEL_FIELDS:
            self._labels[name][rows] = getattr(labels, name)
        self._sampleable[rows] = True
        if episode in self._open_episodes and not self._data["segment_end"][rows[-1]]:
            # Its boundary label depends on the chunk that has not been executed yet.
            self._sampleable[rows[-1]] = False

    def end_episode(self, episode: int) -> None:
        """Close an episode whose last stored chunk was a window exit (the episode ended outside the window)."""
        with self._lock:
            if episode in self._open_episodes:
                self._open_episodes.discard(episode)
                self._relabel(episode)

    # -- reading -----------------------------------------------------------------------------------
    @property
    def num_actor_chunks(self) -> int:
        """Chunks proposed by an actor snapshot (actor_version >= 0), i.e. online rather than warmup chunks."""
        return self._actor_rows

    @property
    def num_sampleable(self) -> int:
        return int(self._sampleable[: self._size].sum())

    def rows(self, index: np.ndarray) -> dict[str, np.ndarray]:
        """Stored columns and labels at ``index`` (copies)."""
        with self._lock:
            out = {name: arr[index] for name, arr in self._data.items()}
            out.update({name: arr[index] for name, arr in self._labels.items()})
        return out

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        with self._lock:
            candidates = np.flatnonzero(self._sampleable[: self._size])
            if candidates.size == 0:
                raise RuntimeError("replay has no sampleable chunk yet")
            index = candidates[rng.integers(0, candidates.size, size=batch_size)]
            return self.rows(index)

    def labels(self) -> ChunkLabels:
        with self._lock:
            return ChunkLabels(**{name: self._labels[name][: self._size].copy() for name in LABEL_FIELDS})

    def column(self, name: str) -> np.ndarray:
        with self._lock:
            store = self._data if name in self._data else self._labels
            return store[name][: self._size].copy()

    def episodes(self) -> dict[int, np.ndarray]:
        with self._lock:
            return {ep: np.asarray(rows) for ep, rows in self._episode_rows.items()}

    @property
    def next_episode_index(self) -> int:
        return max(self._episode_rows, default=-1) + 1

    # -- persistence -------------------------------------------------------------------------------
    def flush(self, directory: str | Path | None = None) -> Path:
        """Write rows added since the last flush as one new shard, then the manifest (both atomic)."""
        directory = Path(directory) if directory is not None else self.directory
        if directory is None:
            raise ValueError("ChunkReplay.flush needs a directory (none given at construction)")
        directory.mkdir(parents=True, exist_ok=True)
        with self._lock:
            start, end = self._saved, self._size
            if end > start:
                name = f"shard-{start:09d}-{end:09d}.safetensors"
                tensors = {key: np.ascontiguousarray(arr[start:end]) for key, arr in self._data.items()}
                with atomic_path(directory / name) as tmp:
                    save_file(tensors, str(tmp))
                self._shards.append({"file": name, "start": start, "end": end})
                self._saved = end
            manifest = {
                "format": REPLAY_FORMAT,
                "dims": vars(self.dims),
                "gamma": self.gamma,
                "rho_int": self.rho_int,
                "num_chunks": self._saved,
                "open_episodes": sorted(self._open_episodes),
                "shards": list(self._shards),
            }
            atomic_write_text(directory / MANIFEST, json.dumps(manifest, indent=1))
        return directory

    @classmethod
    def load(
        cls, directory: str | Path, *, gamma: float | None = None, rho_int: float | None = None
    ) -> "ChunkReplay":
        """Rebuild a replay from ``directory``; episodes left open by a crash are closed."""
        directory = Path(directory)
        manifest_path = directory / MANIFEST
        if not manifest_path.is_file():
            raise FileNotFoundError(f"{manifest_path} not found: not a TORL chunk replay directory")
        manifest = json.loads(manifest_path.read_text())
        if manifest.get("format") != REPLAY_FORMAT:
            raise ValueError(f"{manifest_path}: format {manifest.get('format')!r}, expected {REPLAY_FORMAT}")
        dims = ContextDims(**manifest["dims"])
        replay = cls(
            dims,
            gamma=manifest["gamma"] if gamma is None else gamma,
            rho_int=manifest["rho_int"] if rho_int is None else rho_int,
            directory=directory,
            initial_capacity=max(manifest["num_chunks"], 1),
        )
        expected_start = 0
        for shard in manifest["shards"]:
            if shard["start"] != expected_start:
                raise ValueError(
                    f"{manifest_path}: shard {shard['file']} starts at {shard['start']}, expected {expected_start}"
                )
            tensors = load_file(str(directory / shard["file"]))
            missing = sorted(set(replay.specs) - set(tensors))
            if missing:
                raise ValueError(f"{directory / shard['file']}: missing columns {missing}")
            rows = slice(shard["start"], shard["end"])
            for name in replay.specs:
                if tensors[name].shape[0] != shard["end"] - shard["start"]:
                    raise ValueError(
                        f"{directory / shard['file']}: column {name} has {tensors[name].shape[0]} rows, expected {shard['end'] - shard['start']}"
                    )
                replay._data[name][rows] = tensors[name]
            expected_start = shard["end"]
        replay._size = replay._saved = expected_start
        replay._actor_rows = int((replay._data["actor_version"][: replay._size] >= 0).sum())
        replay._shards = list(manifest["shards"])
        for row, episode in enumerate(replay._data["episode"][: replay._size]):
            replay._episode_rows.setdefault(int(episode), []).append(row)
        for episode in replay._episode_rows:
            replay._relabel(episode)
        return replay
