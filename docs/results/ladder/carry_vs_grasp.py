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

import csv
import gzip
import sys
from pathlib import Path

import numpy as np

LIFT = 0.02  # m above the cup's start height that counts as carried


def read_runs(path: Path) -> dict[str, list[dict[str, str]]]:
    with gzip.open(path, "rt") if path.suffix == ".gz" else path.open() as f:
        runs: dict[str, list[dict[str, str]]] = {}
        for row in csv.DictReader(f):
            if row["object_z"] != "nan":  # the object leaves the record once the trial has ended
                runs.setdefault(row["run"], []).append(row)
        return runs


def carry(rows):
    """(in-hand offset, cup xy at the last carried step, tool xy there, cup xy at the end) or None."""
    z = np.array([float(r["object_z"]) for r in rows])
    tool = np.array([[float(r["tcp_x"]), float(r["tcp_y"])] for r in rows])
    cup = np.array([[float(r["object_x"]), float(r["object_y"])] for r in rows])
    carried = np.flatnonzero(z > z[0] + LIFT)
    if len(carried) < 5:
        return None
    last = carried[-1]
    return np.median(cup[carried] - tool[carried], axis=0), cup[last], tool[last], cup[-1]


def mm(v) -> str:
    return "(" + ", ".join(f"{1e3 * x:+.1f}" for x in v) + ")"


def main(folders):
    for folder in folders:
        trials = {
            p.name.split("_")[-1].split(".")[0]: read_runs(p)
            for p in sorted(Path(folder).glob("trace_*.csv*"))
        }
        expert = [carry(t["expert"]) for t in trials.values()]
        holder = np.mean([e[3] for e in expert if e is not None], axis=0)
        expert_tool = np.mean([e[2] for e in expert if e is not None], axis=0)
        print(f"{folder}: {len(trials)} trials; holder (the expert's cups at the end) {mm(holder)} mm")
        print(
            "| seed | policy in-hand offset (x, y) mm | cup - holder at the last carried step | cup height at the end (m) |"
        )
        print("|---|---|---|---|")
        for seed, runs in trials.items():
            got = carry(runs["policy"])
            if got is None:
                print(f"| {seed} | not carried | | |")
                continue
            height = max(float(r["object_z"]) for r in runs["policy"][-1:])
            print(f"| {seed} | {mm(got[0])} | {mm(got[1] - holder)} | {height:.3f} |")
        for run in ("policy", "expert"):
            got = [g for g in (carry(t[run]) for t in trials.values()) if g is not None]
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
