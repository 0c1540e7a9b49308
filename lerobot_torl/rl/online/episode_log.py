"""The online run's episode log (``episodes.csv``, one row per episode) and its learning-curve plots.

The runner appends a row after every episode; ``torl-online`` plots the curve at the end, ``torl-diagnose`` and
the demo report read the log back.
"""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from lerobot_torl.figures import save_figure

EPISODE_LOG = "episodes.csv"
TRAINING_PHASES = ("warmup", "online")
EPISODE_COLUMNS = (
    "episode",
    "phase",
    "learner_step",
    "actor_version",
    "chunks",
    "steps",
    "human_steps",
    "human_step_ratio",
    "interventions",
    "intervention_free",
    "success",
    "wall_s",
    "failure",
)


@dataclass
class EpisodeStats:
    episode: int
    phase: str
    learner_step: int
    actor_version: int
    chunks: int
    steps: int
    human_steps: int
    human_step_ratio: float
    interventions: int
    intervention_free: bool
    success: bool
    wall_s: float
    failure: str = ""  # the env's failure name at the end ("" on success, timeout without one, or unknown)


def append_episode(run_dir: str | Path, stats: EpisodeStats) -> None:
    """Append one row to ``<run_dir>/episodes.csv`` (header first when the file is new)."""
    path = Path(run_dir) / EPISODE_LOG
    new = not path.exists()
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=EPISODE_COLUMNS)
        if new:
            writer.writeheader()
        writer.writerow(asdict(stats))


def _stats_from_csv(row: dict[str, str]) -> EpisodeStats:
    ints = ("episode", "learner_step", "actor_version", "chunks", "steps", "human_steps", "interventions")
    floats = ("human_step_ratio", "wall_s")
    kwargs: dict = {}
    for k in EPISODE_COLUMNS:
        v = row[k]
        kwargs[k] = (
            int(v)
            if k in ints
            else float(v)
            if k in floats
            else (v == "True")
            if k in ("intervention_free", "success")
            else v
        )
    return EpisodeStats(**kwargs)


def _rolling_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Mean over each full window of ``window`` episodes; the values themselves while there are fewer."""
    if len(values) < window:
        return np.asarray(values, float)
    return np.convolve(values, np.ones(window) / window, mode="valid")


def plot_learning_curve(
    stats: list[EpisodeStats], path: str | Path, window: int = 20, title: str = ""
) -> Path:
    """Rolling success rate and human-controlled step ratio over training episodes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train = [s for s in stats if s.phase in TRAINING_PHASES]
    x = np.arange(len(train))
    fig, ax = plt.subplots(1, 4, figsize=(18, 3.5))
    panels = (
        (ax[0], "success", "success rate"),
        (ax[1], "human_step_ratio", "human-controlled step ratio"),
        (ax[2], "interventions", "interventions / episode"),
        (ax[3], "intervention_free", "intervention-free episodes"),
    )
    for a, key, label in panels:
        rolled = _rolling_mean(np.array([float(getattr(s, key)) for s in train]), window)
        a.plot(x[len(x) - len(rolled) :], rolled)
        warm = sum(s.phase == "warmup" for s in train)
        a.axvline(warm, color="grey", linestyle="--", linewidth=0.8)
        a.set_xlabel("training episode (dashed: end of warmup)")
        a.set_ylabel(f"{label} (rolling {window})")
    fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def read_episode_log(run_dir: str | Path) -> list[EpisodeStats]:
    """``episodes.csv`` of a ``torl-online`` run."""
    path = Path(run_dir) / EPISODE_LOG
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found: not a torl-online output directory")
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames != list(EPISODE_COLUMNS):
            raise ValueError(
                f"{path}: columns {reader.fieldnames}, expected {list(EPISODE_COLUMNS)} "
                "(a log written by another version of torl-online)"
            )
        return [_stats_from_csv(row) for row in reader]


def log_statistics(rows: list[EpisodeStats]) -> dict:
    """The paper's Table 9 over these episodes: success, human-controlled step ratio (pooled over their steps),
    takeovers per episode, intervention-free share."""
    steps = sum(s.steps for s in rows)
    return {
        "episodes": len(rows),
        "success_rate": sum(s.success for s in rows) / max(len(rows), 1),
        "human_step_ratio": sum(s.human_steps for s in rows) / max(steps, 1),
        "interventions_per_episode": sum(s.interventions for s in rows) / max(len(rows), 1),
        "intervention_free_episodes": sum(s.intervention_free for s in rows) / max(len(rows), 1),
    }


def episode_log_statistics(
    stats: list[EpisodeStats], last_episodes: int | None = None, phase: str = "online"
) -> dict:
    """Table 9 from a run's ``episodes.csv`` (whole episodes, in and out of the window) for one phase."""
    rows = [s for s in stats if s.phase == phase]
    if last_episodes is not None:
        rows = rows[-last_episodes:]
    return log_statistics(rows)


def quarter_statistics(stats: list[EpisodeStats], phase: str = "online") -> dict | None:
    """Table 9 over the first and the last quarter of one phase's episodes (the paper's early vs late
    comparison; a quarter is at least one episode), or None when the phase has no episode."""
    rows = [s for s in stats if s.phase == phase]
    if not rows:
        return None
    quarter = max(1, len(rows) // 4)
    return {
        "episodes": len(rows),
        "first_quarter": log_statistics(rows[:quarter]),
        "last_quarter": log_statistics(rows[-quarter:]),
    }


def plot_comparison(runs: dict[str, str | Path], path: str | Path, window: int = 20) -> Path:
    """Rolling success rate and human-controlled step ratio of several runs (e.g. variants) on shared axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(11, 3.5))
    for name, run_dir in runs.items():
        train = [s for s in read_episode_log(run_dir) if s.phase in TRAINING_PHASES]
        for a, key in ((ax[0], "success"), (ax[1], "human_step_ratio")):
            rolled = _rolling_mean(np.array([float(getattr(s, key)) for s in train]), window)
            a.plot(np.arange(len(train) - len(rolled), len(train)), rolled, label=name)
    ax[0].set_ylabel(f"success rate (rolling {window})")
    ax[1].set_ylabel(f"human-controlled step ratio (rolling {window})")
    for a in ax:
        a.set_xlabel("training episode (warmup first)")
        a.legend()
    fig.tight_layout()
    return save_figure(fig, path)
