"""Benchmark: ``torl-dataset validate`` on a 100-episode x 400-frame dataset (target: < 5 s on the 2-core dev box).

Builds the dataset once with LeRobotDataset (one small video camera, so a validator that decoded videos
would be visibly slow), then times ``validate`` several times and prints the median. Usage:
    .venv/bin/python benchmarks/bench_validate.py [--episodes 100] [--frames 400] [--repeats 5] [--keep DIR]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetWriter


def build(root: Path, episodes: int, frames: int) -> None:
    rng = np.random.default_rng(0)
    options = schema.SchemaOptions(cameras=("wrist",), image_shape=(32, 32, 3), use_videos=True)
    with DatasetWriter(root, "bench/validate", options) as writer:
        for _ in tqdm(range(episodes), desc="building benchmark dataset", unit="episode"):
            for f in range(frames):
                writer.add_frame(
                    schema.Frame(
                        state=rng.normal(size=7).astype(np.float32),
                        wrench=rng.normal(size=12).astype(np.float32),
                        action=rng.normal(size=7).astype(np.float32),
                        images={"wrist": np.full((32, 32, 3), f % 255, np.uint8)},
                        is_intervention=f % 50 < 5,
                        stage=(f // 80) % 5,
                    ),
                    task="benchmark",
                )
            writer.save_episode()


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--keep", type=Path, default=None, help="build (or reuse) the dataset here instead of a temp dir"
    )
    args = parser.parse_args()

    from dataset_tools.validate import validate

    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp) / "bench"
        if not (root / "meta" / "info.json").exists():
            start = time.perf_counter()
            build(root, args.episodes, args.frames)
            print(f"built {args.episodes} x {args.frames} frames in {time.perf_counter() - start:.1f} s")
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            report = validate(root)
            times.append(time.perf_counter() - start)
        print(
            f"validate: {report.episodes} episodes, {report.frames} frames, {len(report.problems)} problem(s)"
        )
        print(
            f"validate time over {args.repeats} runs: median {statistics.median(times):.3f} s "
            f"(min {min(times):.3f}, max {max(times):.3f}); target < 5 s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
