"""Does the learned grasp follow the object? Per traced trial (``torl-eval trace --trials=30``): the object's start
offset from its nominal place against the tool's offset from the object at the first pad touch (either pad above
the contact threshold) and at the first pinch (both pads above it).

    python docs/results/ladder/touch_vs_start.py TRACE_DIR [TRACE_DIR ...] > touch_vs_start.txt

A policy that localises the object meets it at the same offset whatever its start (slope 0, like the expert); one
that goes to the nominal place regardless meets it off by minus the start offset (slope -1). Before any touch, how
soon the path follows the object: the slope of the tool's position at a few control steps on the start offset (the
expert ~1 once it is near the object; a path that ignores the object 0).
"""

import sys
from pathlib import Path

import numpy as np

from lerobot_torl.envs.model import SceneLayout
from lerobot_torl.eval.trace import read_csv

NOMINAL = {"egg": SceneLayout().egg_start, "coffee_cup": SceneLayout().cup_start}
PATH_STEPS = (25, 50, 60)  # one whole chunk is 50 steps: 60 is 10 steps into the second query
MOMENTS = {"first touch": False, "first pinch": True}  # either pad / both pads above the contact threshold


def report(trace_dir: Path) -> None:
    files = sorted(trace_dir.glob("trace_*_*.csv*"))  # as written, or gzipped as committed
    task = files[0].name.split(".")[0].removeprefix("trace_").rsplit("_", 1)[0]  # trace_<task>_<seed>
    runs = {"policy": [], "expert": []}
    for path in files:
        traces = read_csv(path)
        for run in runs:
            runs[run].append(traces[run])
    print(f"{trace_dir}: {len(files)} trials of {task}")
    for run, trials in runs.items():
        # each trial's object start offset from its nominal place (x, y), m
        start_offsets = [
            np.array([trace.column("object_x")[0], trace.column("object_y")[0]]) - np.array(NOMINAL[task])
            for trace in trials
        ]
        for moment, both_pads in MOMENTS.items():
            starts, offsets = [], []
            for trace, start in zip(trials, start_offsets):
                touch = trace.first_touch(both_pads=both_pads)
                if touch is not None:
                    starts.append(start)
                    offsets.append(touch[1])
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
        path_slopes, s = [], np.array(start_offsets)
        for step in PATH_STEPS:
            tools = []
            for trace in trials:
                at = int(np.argmin(np.abs(trace.column("step") - step)))
                tools.append([trace.column("tcp_x")[at], trace.column("tcp_y")[at]])
            t = np.array(tools)
            x, y = (np.polyfit(s[:, k], t[:, k], 1)[0] for k in range(2))
            path_slopes.append(f"step {step} x {x:+.2f} y {y:+.2f}")
        print(f"  {run}, path: tool position against the start offset, slope at {'; '.join(path_slopes)}")


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        report(Path(arg))
