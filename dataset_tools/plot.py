"""``torl-dataset plot``: one episode's fingertip wrench (paper Figs. 10 and 12), actions and taxels as a PNG.

Rows: a thin control-source band (policy / human), left force, left torque, right force, right torque, the 6
joint targets (rad), the gripper target (m, its own axis: on the joint axis its centimetres look flat), and the
two pads' taxel normal forces at one frame (the peak-force frame unless ``--frame`` is given; marked on every
trace). Stage labels shade the traces; switches of control source are dashed lines, never a hatch over the
whole plot. Legends sit to the right of the traces.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetError, load_columns, read_info
from lerobot_torl.figures import save_figure

STAGE_COLOURS = ("#ffffff", "#cfe8ff", "#ffe2b8", "#d8f5d0", "#f3d1f4", "#fff5b0", "#e0e0e0")
SOURCE_COLOURS = {False: "#7f8c8d", True: "#c0392b"}  # policy, human
GRIPPER = schema.ACTION_NAMES.index("gripper.pos")


def _spans(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.r_[0, mask.astype(np.int8), 0]))
    return list(zip(edges[::2], edges[1::2], strict=True))


def peak_force_frame(wrench: np.ndarray) -> int:
    """Frame (row of the episode) where the two pads' force magnitudes sum highest."""
    forces = [np.linalg.norm(wrench[:, 6 * k : 6 * k + 3], axis=1) for k in range(len(schema.PADS))]
    return int(np.argmax(np.sum(forces, axis=0)))


def plot_episode(root: str | Path, episode: int, out: str | Path, frame: int | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.gridspec import GridSpec

    info = read_info(root)
    features = info["features"]
    for key in (schema.WRENCH, schema.ACTION):
        if key not in features:
            raise DatasetError(f"{root}: no '{key}' column to plot")
    taxel_keys = [schema.tactile_key(p) for p in schema.PADS]
    has_taxels = all(k in features for k in taxel_keys)
    wanted = ["episode_index", "timestamp", schema.WRENCH, schema.ACTION]
    wanted += [k for k in (schema.STAGE, schema.IS_INTERVENTION) if k in features]
    cols = load_columns(root, wanted)
    rows = cols["episode_index"].reshape(-1) == episode
    if not rows.any():
        episodes = np.unique(cols["episode_index"])
        raise DatasetError(
            f"{root}: episode {episode} not found (episodes {episodes.min()}..{episodes.max()})"
        )
    t = cols["timestamp"].reshape(-1)[rows]
    wrench = cols[schema.WRENCH].reshape(len(rows), -1)[rows]
    action = cols[schema.ACTION].reshape(len(rows), -1)[rows]
    labels = features.get(schema.STAGE, {}).get(schema.LABELS_KEY) or []
    stage = cols[schema.STAGE].reshape(-1)[rows] if schema.STAGE in cols else None
    human = cols[schema.IS_INTERVENTION].reshape(-1)[rows] > 0.5 if schema.IS_INTERVENTION in cols else None
    if frame is None:
        frame = peak_force_frame(wrench)
    elif not 0 <= frame < len(t):
        raise DatasetError(f"--frame {frame}: episode {episode} has frames 0..{len(t) - 1}")
    taxels = None
    if has_taxels:
        # Only this episode's frame: the taxel columns are the largest of the dataset.
        index = cols["index"].reshape(-1)[rows][frame]
        taxel_cols = load_columns(root, taxel_keys)
        at = np.flatnonzero(taxel_cols["index"].reshape(-1) == index)[0]
        taxels = {
            p: taxel_cols[k][at].reshape(schema.TAXEL_SHAPE)
            for p, k in zip(schema.PADS, taxel_keys, strict=True)
        }

    fig = plt.figure(figsize=(12, 15))
    grid = GridSpec(
        9,
        2,
        figure=fig,
        height_ratios=[0.22, 1, 1, 1, 1, 1, 0.6, 0.25, 1.5],
        hspace=0.3,
        wspace=0.25,
        left=0.08,
        right=0.83,
        top=0.95,
        bottom=0.04,
    )
    band = fig.add_subplot(grid[0, :])
    traces = [fig.add_subplot(grid[1, :], sharex=band)]
    traces += [fig.add_subplot(grid[i, :], sharex=band) for i in range(2, 7)]
    legend = {
        "loc": "upper left",
        "bbox_to_anchor": (1.005, 1.0),
        "fontsize": 8,
        "frameon": False,
        "borderaxespad": 0,
    }
    panels = [
        ("left", 0, "force [N]"),
        ("left", 3, "torque [N·m]"),
        ("right", 0, "force [N]"),
        ("right", 3, "torque [N·m]"),
    ]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0 / info["fps"]
    for ax, (pad, offset, unit) in zip(traces[:4], panels, strict=True):
        base = schema.PADS.index(pad) * 6 + offset
        for i in range(3):
            ax.plot(t, wrench[:, base + i], lw=1.2, label=schema.WRENCH_NAMES[base + i])
        ax.set_ylabel(f"{pad} {unit}")
        ax.legend(**legend)
    for i, name in enumerate(schema.ACTION_NAMES):
        if i != GRIPPER:
            traces[4].plot(t, action[:, i], lw=1.0, label=name)
    traces[4].set_ylabel("joint targets [rad]")
    traces[4].legend(**legend)
    traces[5].plot(t, 1000 * action[:, GRIPPER], lw=1.2, color="black", label=schema.ACTION_NAMES[GRIPPER])
    traces[5].set_ylabel("gripper [mm]")
    traces[5].legend(**legend)
    traces[5].set_xlabel("time [s]")

    # Control source: one thin band for the whole episode, and a dashed line on the traces at each switch.
    band.set_yticks([])
    band.set_ylabel("control", rotation=0, ha="right", va="center", fontsize=9)
    source = human if human is not None else np.zeros(len(t), bool)
    for value in (False, True):
        for a, b in _spans(source == value):
            band.axvspan(t[a], t[b - 1] + dt, color=SOURCE_COLOURS[value], lw=0)
    band.set_xlim(t[0], t[-1] + dt)
    plt.setp(band.get_xticklabels(), visible=False)
    band.legend(
        [plt.Rectangle((0, 0), 1, 1, color=SOURCE_COLOURS[v]) for v in (False, True)],
        ["policy", "human"] if human is not None else ["policy (no control-source column)", "human"],
        **legend,
    )
    switches = t[1:][np.diff(source.astype(np.int8)) != 0] if len(t) > 1 else []
    used_stages = set()
    for ax in traces:
        if stage is not None:
            for value in np.unique(stage):
                for a, b in _spans(stage == value):
                    if value != 0:
                        ax.axvspan(
                            t[a],
                            t[b - 1] + dt,
                            color=STAGE_COLOURS[int(value) % len(STAGE_COLOURS)],
                            alpha=0.8,
                            lw=0,
                            zorder=0,
                        )
                        used_stages.add(int(value))
        for s in switches:
            ax.axvline(s, color=SOURCE_COLOURS[True], ls="--", lw=0.8, zorder=0.5)
        ax.axvline(t[frame], color="black", ls=":", lw=1.0, zorder=0.6)
        ax.grid(alpha=0.3)
        if ax is not traces[-1]:
            plt.setp(ax.get_xticklabels(), visible=False)
    handles = [
        plt.Rectangle((0, 0), 1, 1, color=STAGE_COLOURS[v % len(STAGE_COLOURS)]) for v in sorted(used_stages)
    ]
    names = [f"stage {labels[v] if v < len(labels) else v}" for v in sorted(used_stages)]
    if len(switches):
        handles.append(plt.Line2D([], [], color=SOURCE_COLOURS[True], ls="--"))
        names.append("control switch")
    handles.append(plt.Line2D([], [], color="black", ls=":"))
    names.append(f"taxel frame ({frame})")
    fig.legend(
        handles,
        names,
        loc="upper center",
        bbox_to_anchor=(0.455, 0.985),
        ncol=len(names),
        fontsize=9,
        frameon=False,
    )

    heat_axes = [fig.add_subplot(grid[8, k]) for k in range(len(schema.PADS))]
    when = f"frame {frame}, t = {t[frame]:.2f} s" + (
        ", peak force" if frame == peak_force_frame(wrench) else ""
    )
    if taxels is None:
        for ax in heat_axes:
            ax.set_axis_off()
        heat_axes[0].text(
            0.5,
            0.5,
            f"no taxel columns in this dataset (record with torl-sim record --taxels=true); {when}",
            ha="center",
            va="center",
            transform=heat_axes[0].transAxes,
        )
    else:
        vmax = max(float(max(np.abs(v[..., 2]).max() for v in taxels.values())), 1e-6)
        for ax, pad in zip(heat_axes, schema.PADS, strict=True):
            fz = taxels[pad][..., 2]
            image = ax.imshow(fz, cmap="magma", vmin=min(0.0, float(fz.min())), vmax=vmax, aspect="equal")
            rows_, cols_ = fz.shape
            ax.set_xticks(range(cols_))
            ax.set_yticks(range(rows_))
            ax.set_xlabel("column (across the finger)")
            ax.set_ylabel("row (toward the tip)")
            ax.set_title(f"{pad} pad taxel fz ({when}): sum {fz.sum():+.2f} N", fontsize=9)
        fig.colorbar(image, ax=heat_axes, fraction=0.025, pad=0.02, label="fz [N]")
    fig.suptitle(f"{Path(root).name} — episode {episode}: fingertip wrench, actions and taxels", y=0.998)
    return save_figure(fig, out, dpi=110)
