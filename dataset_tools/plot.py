"""``torl-dataset plot``: one episode's fingertip wrench (paper Figs. 10 and 12) and action traces as a PNG.

Panels: left force, left torque, right force, right torque, the 7 action targets; shaded bands mark
the stage labels and hatched spans the human-controlled (intervention) steps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetError, load_columns, read_info
from lerobot_torl.figures import save_figure

STAGE_COLOURS = ("#ffffff", "#cfe8ff", "#ffe2b8", "#d8f5d0", "#f3d1f4", "#fff5b0", "#e0e0e0")


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2], edges[1::2], strict=True))


def plot_episode(root: str | Path, episode: int, out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    info = read_info(root)
    features = info["features"]
    for key in (schema.WRENCH, schema.ACTION):
        if key not in features:
            raise DatasetError(f"{root}: no '{key}' column to plot")
    wanted = ["episode_index", "timestamp", schema.WRENCH, schema.ACTION]
    wanted += [k for k in (schema.STAGE, schema.IS_INTERVENTION) if k in features]
    cols = load_columns(root, wanted)
    rows = cols["episode_index"].reshape(-1) == episode
    if not rows.any():
        episodes = np.unique(cols["episode_index"])
        raise DatasetError(f"{root}: episode {episode} not found (episodes {episodes.min()}..{episodes.max()})")
    t = cols["timestamp"].reshape(-1)[rows]
    wrench = cols[schema.WRENCH].reshape(len(rows), -1)[rows]
    action = cols[schema.ACTION].reshape(len(rows), -1)[rows]
    labels = features.get(schema.STAGE, {}).get(schema.LABELS_KEY) or []
    stage = cols[schema.STAGE].reshape(-1)[rows] if schema.STAGE in cols else None
    human = cols[schema.IS_INTERVENTION].reshape(-1)[rows] > 0.5 if schema.IS_INTERVENTION in cols else None

    fig, axes = plt.subplots(5, 1, figsize=(11, 12), sharex=True)
    panels = [("left", 0, "force [N]"), ("left", 3, "torque [N·m]"), ("right", 0, "force [N]"), ("right", 3, "torque [N·m]")]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / info["fps"]
    for ax, (pad, offset, unit) in zip(axes[:4], panels, strict=True):
        base = schema.PADS.index(pad) * 6 + offset
        for i in range(3):
            ax.plot(t, wrench[:, base + i], lw=1.2, label=schema.WRENCH_NAMES[base + i])
        ax.set_ylabel(f"{pad} {unit}")
        ax.legend(loc="upper right", fontsize=8, ncol=3)
    for i, name in enumerate(schema.ACTION_NAMES):
        axes[4].plot(t, action[:, i], lw=1.0, label=name)
    axes[4].set_ylabel("action target [rad | m]")
    axes[4].legend(loc="upper right", fontsize=7, ncol=4)
    axes[4].set_xlabel("time [s]")
    used_stages = set()
    for ax in axes:
        if stage is not None:
            for value in np.unique(stage):
                for a, b in _spans(stage == value):
                    if value != 0:
                        ax.axvspan(t[a], t[b - 1] + dt, color=STAGE_COLOURS[int(value) % len(STAGE_COLOURS)], alpha=0.8, lw=0, zorder=0)
                        used_stages.add(int(value))
        if human is not None:
            for a, b in _spans(human):
                ax.axvspan(t[a], t[b - 1] + dt, facecolor="none", hatch="///", edgecolor="#c0392b", lw=0, zorder=0.5)
        ax.grid(alpha=0.3)
    handles = [plt.Rectangle((0, 0), 1, 1, color=STAGE_COLOURS[v % len(STAGE_COLOURS)]) for v in sorted(used_stages)]
    names = [labels[v] if v < len(labels) else str(v) for v in sorted(used_stages)]
    if human is not None and human.any():
        handles.append(plt.Rectangle((0, 0), 1, 1, facecolor="none", hatch="///", edgecolor="#c0392b"))
        names.append("human control")
    if handles:
        fig.legend(handles, names, loc="upper center", bbox_to_anchor=(0.5, 0.965), ncol=len(names), fontsize=9, frameon=False)
    fig.suptitle(f"{Path(root).name} — episode {episode}: fingertip wrench and actions", y=0.995)
    fig.tight_layout(rect=(0, 0, 1, 0.945))
    return save_figure(fig, out, dpi=110)
