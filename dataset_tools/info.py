"""``torl-dataset info``: what is in a dataset — episodes, frames, cameras, wrench ranges, interventions, stages."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.data.io import load_columns, read_info

# What each robot_type the project writes is, so `info` never shows a sim recording as real-rig data.
ROBOT_TYPES = {
    "piper_pika": "real rig: AgileX Piper + Pika gripper + tactile pads",
    "piper_pika_sim": "MuJoCo sim twin of the rig, torl-sim record",
    "piper_pika_fake_rig": "fake rig, no hardware: a dry run, not robot data",
}


def robot_description(robot_type: str | None) -> str:
    if robot_type is None:
        return "not recorded"
    known = ROBOT_TYPES.get(robot_type)
    return f"{robot_type} ({known})" if known else robot_type


def dataset_summary(root: str | Path) -> dict:
    info = read_info(root)
    features = info["features"]
    wanted = [
        k for k in ("episode_index", schema.WRENCH, schema.IS_INTERVENTION, schema.STAGE) if k in features
    ]
    cols = load_columns(root, wanted)
    n = len(cols["index"])
    summary = {
        "root": str(root),
        "episodes": int(len(np.unique(cols["episode_index"]))) if n else 0,
        "frames": n,
        "fps": info["fps"],
        "robot_type": info.get("robot_type"),
        "cameras": {
            k.removeprefix(schema.IMAGE_PREFIX): f"{v['dtype']} {tuple(v['shape'])}"
            for k, v in features.items()
            if k.startswith(schema.IMAGE_PREFIX)
        },
        "taxels": all(schema.tactile_key(p) in features for p in schema.PADS),
    }
    if schema.WRENCH in cols and n:
        w = cols[schema.WRENCH].reshape(n, -1)
        summary["wrench_range"] = {
            name: [float(w[:, i].min()), float(w[:, i].max())] for i, name in enumerate(schema.WRENCH_NAMES)
        }
    if schema.IS_INTERVENTION in cols and n:
        summary["intervention_ratio"] = float(np.mean(cols[schema.IS_INTERVENTION].reshape(n) > 0.5))
    if schema.STAGE in cols and n:
        labels = features[schema.STAGE].get(schema.LABELS_KEY) or []
        values, counts = np.unique(cols[schema.STAGE].reshape(n), return_counts=True)
        summary["stage_histogram"] = {
            (labels[v] if 0 <= v < len(labels) else f"<invalid {v}>"): int(c)
            for v, c in zip(values, counts, strict=True)
        }
    return summary


def format_summary(s: dict) -> str:
    lines = [
        f"dataset      {s['root']}",
        f"episodes     {s['episodes']}   frames {s['frames']}   fps {s['fps']}   robot {robot_description(s['robot_type'])}",
        f"cameras      {', '.join(f'{k} ({v})' for k, v in s['cameras'].items()) or 'none'}",
        f"taxels       {'yes (8x6x3 per pad)' if s['taxels'] else 'no'}",
    ]
    if "intervention_ratio" in s:
        lines.append(f"human steps  {100 * s['intervention_ratio']:.1f}% of frames")
    if "stage_histogram" in s:
        total = max(sum(s["stage_histogram"].values()), 1)
        lines.append(
            "stages       "
            + ", ".join(f"{k} {v} ({100 * v / total:.0f}%)" for k, v in s["stage_histogram"].items())
        )
    if "wrench_range" in s:
        lines.append("wrench range (min .. max)")
        for pad in schema.PADS:
            parts = [
                f"{axis} {s['wrench_range'][f'{pad}.{axis}'][0]:+.2f}..{s['wrench_range'][f'{pad}.{axis}'][1]:+.2f}"
                for axis in schema.WRENCH_AXES
            ]
            lines.append(f"  {pad:<6} " + "  ".join(parts))
    return "\n".join(lines)
