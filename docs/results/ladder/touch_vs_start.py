"""Does the learned grasp follow the object? Per traced trial (``torl-eval trace --trials=30``): the object's start
offset from its nominal place against the tool's offset from the object at the first pad touch (either pad above
the contact threshold) and at the first pinch (both pads above it).

    python docs/results/ladder/touch_vs_start.py TRACE_DIR [TRACE_DIR ...] > touch_vs_start.txt

A policy that localises the object meets it at the same offset whatever its start (slope 0, like the expert); one
that goes to the nominal place regardless meets it off by minus the start offset (slope -1).
"""

import csv
import gzip
import sys
from pathlib import Path

import numpy as np

from lerobot_torl.envs.model import SceneLayout
from lerobot_torl.eval.trace import contact_threshold

NOMINAL = {"egg": SceneLayout().egg_start, "coffee_cup": SceneLayout().cup_start}
MOMENTS = {"first touch": max, "first pinch": min}  # either pad / both pads above the threshold


def offset_at(rows: list[dict], pads) -> np.ndarray | None:
    """Tool minus object (m) at the first row where ``pads`` of the two pad normal forces exceeds the threshold."""
    for row in rows:
        if pads(float(row["left_pad_normal"]), float(row["right_pad_normal"])) > contact_threshold():
            return np.array([float(row[f"tcp_{a}"]) - float(row[f"object_{a}"]) for a in "xyz"])
    return None


def read_trace(path: Path) -> list[dict]:
    opener = gzip.open if path.suffix == ".gz" else open  # as written, or gzipped as committed
    with opener(path, "rt") as f:
        return list(csv.DictReader(f))


def report(trace_dir: Path) -> None:
    files = sorted(trace_dir.glob("trace_*_*.csv*"))
    task = files[0].name.split("_")[1]
    runs = {"policy": [], "expert": []}
    for path in files:
        rows = read_trace(path)
        for run in runs:
            runs[run].append([r for r in rows if r["run"] == run])
    print(f"{trace_dir}: {len(files)} trials of {task}")
    for run, trials in runs.items():
        for moment, pads in MOMENTS.items():
            starts, offsets = [], []
            for rows in trials:
                offset = offset_at(rows, pads)
                if offset is not None:
                    starts.append(
                        [float(rows[0]["object_x"]), float(rows[0]["object_y"])] - np.array(NOMINAL[task])
                    )
                    offsets.append(offset)
            s, t = np.array(starts), np.array(offsets)
            slopes = ", ".join(
                f"{axis} slope {np.polyfit(s[:, k], t[:, k], 1)[0]:+.2f} (corr {np.corrcoef(s[:, k], t[:, k])[0, 1]:+.2f})"
                for k, axis in enumerate("xy")
            )
            mean, sd = 1000 * t.mean(axis=0), 1000 * t.std(axis=0)
            print(
                f"  {run}, {moment}: in {len(t)} of {len(trials)} trials; tool - object (x, y, z) mean "
                f"({mean[0]:+.1f}, {mean[1]:+.1f}, {mean[2]:+.1f}) mm, sd ({sd[0]:.1f}, {sd[1]:.1f}, {sd[2]:.1f}) mm; "
                f"against the start offset: {slopes}"
            )


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        report(Path(arg))
