"""Benchmark: what importing the plugin (``lerobot_policy_torl``) adds to each LeRobot CLI that loads plugins.

Target (issue 2): at most ~1 s beyond lerobot itself. Each measurement is a fresh interpreter that first
imports the CLI's own module (``lerobot.scripts.lerobot_<cli>``, i.e. what the CLI has loaded before it
calls ``register_third_party_plugins``), then times ``import lerobot_policy_torl``. Prints the median of
``--repeats`` runs per CLI and whether the plugin made that process import ``lerobot.policies``. Usage:
    .venv/bin/python benchmarks/bench_plugin_import.py [--repeats 5] [--clis record teleoperate ...]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

PROBE = """
import json, sys, time
start = time.perf_counter()
import lerobot.scripts.lerobot_{cli}
cli_loaded = time.perf_counter()
had_policies = "lerobot.policies" in sys.modules
import lerobot_policy_torl
done = time.perf_counter()
print(json.dumps({{"cli_s": cli_loaded - start, "plugin_s": done - cli_loaded, "had_policies": had_policies,
                  "plugin_imported_policies": not had_policies and "lerobot.policies" in sys.modules}}))
"""


def measure(cli: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(cli=cli)], capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--clis", nargs="+", default=["record", "teleoperate", "replay", "calibrate", "train", "eval"]
    )
    args = parser.parse_args()
    print(f"{'CLI':<14} {'CLI import s':>12} {'plugin s (median)':>18} {'all runs':<34} lerobot.policies")
    for cli in args.clis:
        runs = [measure(cli) for _ in range(args.repeats)]
        plugin = [r["plugin_s"] for r in runs]
        policies = (
            "already imported by the CLI"
            if runs[0]["had_policies"]
            else "imported by the plugin"
            if runs[0]["plugin_imported_policies"]
            else "not imported"
        )
        print(
            f"lerobot-{cli:<6} {statistics.median(r['cli_s'] for r in runs):>12.2f} {statistics.median(plugin):>18.3f} "
            f"{' '.join(f'{p:.3f}' for p in plugin):<34} {policies}"
        )


if __name__ == "__main__":
    main()
