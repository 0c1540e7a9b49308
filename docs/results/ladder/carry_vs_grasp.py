"""Does the carry correct for where the cup sits in the grasp? (carry_vs_grasp.txt)

Reads `torl-eval trace` folders of the cup (trace_coffee_cup_*.csv[.gz], a `policy` and an `expert` run per seed).
Per run: the carried steps are those with the cup >= 20 mm above its start height (the holder's seat holds an
inserted cup 6 mm above it, a cup hung on the rim sits ~45 mm above it); the in-hand offset is the median of
cup - tool (xy) over them; at the last carried step (the insertion, or the end of a hung trial) the cup's xy error
to the holder (where the expert's cups end) and the tool's position against the expert's tool there.
Slope of that error on the in-hand offset: +1 = the tool goes to one place whatever the grasp (no correction),
0 = the carry moves the tool by the offset, as the expert's would.

    python docs/results/ladder/carry_vs_grasp.py TRACE_DIR ...
"""

import sys
from pathlib import Path

import numpy as np

from lerobot_torl.eval.trace import Trace, read_csv

LIFT = 0.02  # m above the cup's start height that counts as carried


def carry(trace: Trace):
    """(in-hand offset, cup xy at the last carried step, tool xy there, cup xy at the end, cup height at the end)
    or None when the cup was never carried."""
    recorded = ~np.isnan(trace.column("object_z"))  # the object leaves the record once the trial has ended
    z = trace.column("object_z")[recorded]
    tool = trace.tcp()[recorded, :2]
    cup = np.stack([trace.column("object_x"), trace.column("object_y")], axis=1)[recorded]
    carried = np.flatnonzero(z > z[0] + LIFT)
    if len(carried) < 5:
        return None
    last = carried[-1]
    return np.median(cup[carried] - tool[carried], axis=0), cup[last], tool[last], cup[-1], z[-1]


def mm(v) -> str:
    return "(" + ", ".join(f"{1e3 * x:+.1f}" for x in v) + ")"


def main(folders):
    for folder in folders:
        carries = {  # seed -> run -> carry(...), each computed once
            path.name.split("_")[-1].split(".")[0]: {run: carry(t) for run, t in read_csv(path).items()}
            for path in sorted(Path(folder).glob("trace_*.csv*"))
        }
        expert = [c["expert"] for c in carries.values() if c["expert"] is not None]
        holder = np.mean([e[3] for e in expert], axis=0)
        expert_tool = np.mean([e[2] for e in expert], axis=0)
        print(f"{folder}: {len(carries)} trials; holder (the expert's cups at the end) {mm(holder)} mm")
        print(
            "| seed | policy in-hand offset (x, y) mm | cup - holder at the last carried step | cup height at the end (m) |"
        )
        print("|---|---|---|---|")
        for seed, runs in carries.items():
            got = runs["policy"]
            if got is None:
                print(f"| {seed} | not carried | | |")
                continue
            print(f"| {seed} | {mm(got[0])} | {mm(got[1] - holder)} | {got[4]:.3f} |")
        for run in ("policy", "expert"):
            got = [c[run] for c in carries.values() if c[run] is not None]
            offset = np.array([g[0] for g in got])
            error = np.array([g[1] for g in got]) - holder
            tool = np.array([g[2] for g in got]) - expert_tool
            slope = [np.polyfit(offset[:, i], error[:, i], 1)[0] for i in (0, 1)]
            print(
                f"  {run}: carried in {len(got)}; in-hand offset mean {mm(offset.mean(0))} sd {mm(offset.std(0))} mm; "
                f"cup - holder at the last carried step mean {mm(error.mean(0))} sd {mm(error.std(0))} mm, "
                f"slope on the offset x {slope[0]:+.2f} y {slope[1]:+.2f}; "
                f"tool there - the expert's mean {mm(tool.mean(0))} mm"
            )
        print()


if __name__ == "__main__":
    main(sys.argv[1:])
