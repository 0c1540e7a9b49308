"""``torl-doctor``: import every lerobot_torl registration and say what LeRobot can now see."""

from __future__ import annotations

import argparse
import importlib.metadata
import sys
import time


def _registered_choices() -> dict[str, list[str]]:
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.configs import EnvConfig
    from lerobot.processor.pipeline import ProcessorStepRegistry
    from lerobot.robots.config import RobotConfig
    from lerobot.teleoperators.config import TeleoperatorConfig

    return {
        "policy": sorted(PreTrainedConfig.get_known_choices()),
        "env": sorted(EnvConfig.get_known_choices()),
        "robot": sorted(RobotConfig.get_known_choices()),
        "teleop": sorted(TeleoperatorConfig.get_known_choices()),
        "processor step": sorted(ProcessorStepRegistry.list()),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="torl-doctor",
        description="Import every lerobot_torl registration, print what is registered with LeRobot and why anything is not.",
    )
    parser.parse_args(argv)
    from lerobot_torl.registry import register_all

    try:
        dist = importlib.metadata.distribution("lerobot_policy_torl")
        print(f"distribution: {dist.metadata['Name']} {dist.version} (LeRobot imports plugins by this name)")
    except importlib.metadata.PackageNotFoundError:
        print("distribution lerobot_policy_torl is NOT installed: LeRobot CLIs will not see this plugin. Run `make setup`.")
    try:
        print(f"lerobot: {importlib.metadata.version('lerobot')}")
    except importlib.metadata.PackageNotFoundError:
        print("lerobot is not installed")
        return 1

    start = time.perf_counter()
    results = register_all()
    elapsed = time.perf_counter() - start
    failed = [r for r in results if not r.ok]
    for r in results:
        status = "ok  " if r.ok else "FAIL"
        print(f"[{status}] {r.module}: {r.what}")
        if r.error:
            print(f"       {r.error}")
    print(f"registration took {elapsed:.2f} s")
    ours = ("torl", "piper", "latchbox", "tacta", "pika")
    for kind, names in _registered_choices().items():
        mine = [n for n in names if any(tag in n for tag in ours)]
        print(f"{kind}: {', '.join(mine) if mine else '(none from lerobot_torl)'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
