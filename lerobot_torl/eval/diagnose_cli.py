"""``torl-diagnose``: the paper's IC-critic diagnostics (Tables 6-9) on a chunk replay and checkpoints.

    torl-diagnose --replay_path=out/replay --checkpoint_path=out/checkpoints/000030000 \
        --actor_checkpoints='[out/checkpoints/000010000, out/checkpoints/000020000, out/checkpoints/000030000]' \
        --episode_log=out --output_path=out/diagnose.json
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

from lerobot_torl.config_errors import ConfigError, check_dir, check_range, parse_or_exit
from lerobot_torl.eval import diagnostics
from lerobot_torl.rl.refiner.learner import Learner, load_actor
from lerobot_torl.rl.refiner.replay import ChunkReplay


def _fmt(v):
    return f"{v:.3f}" if isinstance(v, float) and not math.isnan(v) else str(v)


def _print_table(title: str, rows: list[tuple[str, object]]) -> None:
    print(f"\n### {title}\n\n| metric | value |\n|---|---|")
    for k, v in rows:
        print(f"| {k} | {_fmt(v)} |")


@dataclass
class TorlDiagnoseConfig:
    # chunk replay directory (with manifest.json) written by torl-online
    replay_path: str = ""
    # final refiner checkpoint (its critics score every table)
    checkpoint_path: str = ""
    # actor checkpoints in training order for Table 8 (the final critic is the fixed scorer)
    actor_checkpoints: list[str] = field(default_factory=list)
    # Table 9 windows: statistics over the last N replay episodes
    last_episodes: list[int] = field(default_factory=lambda: [100, 50])
    # a torl-online output directory: also report Table 9 over its episodes.csv (whole episodes)
    episode_log: str | None = None
    # write the report as JSON here
    output_path: str | None = None

    def __post_init__(self) -> None:
        for flag, value in (("--replay_path", self.replay_path), ("--checkpoint_path", self.checkpoint_path)):
            if not value:
                raise ConfigError(f"{flag} is required")
        check_dir("--replay_path", self.replay_path)
        check_dir("--checkpoint_path", self.checkpoint_path)
        for path in self.actor_checkpoints:
            check_dir("--actor_checkpoints", path)
        for n in self.last_episodes:
            check_range("--last_episodes", n, low=1)


def main(argv: list[str] | None = None) -> dict:
    # A bad flag is one "error:" line and exit 2, before anything is read (config_errors.ConfigError).
    return run(parse_or_exit(TorlDiagnoseConfig, args=argv, prog="torl-diagnose"))


def run(args: TorlDiagnoseConfig) -> dict:
    replay = ChunkReplay.load(args.replay_path)
    learner = Learner.from_checkpoint(args.checkpoint_path)
    if learner.refiner_cfg.dims != replay.dims:
        raise ValueError(
            f"--checkpoint_path dims {learner.refiner_cfg.dims} do not match --replay_path dims {replay.dims}"
        )
    report: dict = {
        "replay": str(args.replay_path),
        "checkpoint": str(args.checkpoint_path),
        "num_chunks": len(replay),
    }
    report["table6"] = {"distribution": diagnostics.boundary_distribution(replay)}
    _print_table(
        "Table 6 (left): boundary-context distribution", list(report["table6"]["distribution"].items())
    )
    if learner.refiner_cfg.use_ic_critic:
        report["table6"]["actor"] = diagnostics.actor_on_boundaries(learner, replay)
        _print_table(
            "Table 6 (right): actions on boundary contexts (final Q_ic)",
            list(report["table6"]["actor"].items()),
        )
    report["table7"] = diagnostics.boundary_risk_table(learner, replay)
    print(
        "\n### Table 7: boundary-risk separation (AUC with -Q)\n\n| critic / action | clean mean | boundary mean | clean-boundary | AUC |\n|---|---|---|---|---|"
    )
    for row in report["table7"]:
        print(
            f"| {row['critic_action']} | {_fmt(row['clean_mean'])} | {_fmt(row['boundary_mean'])} | {_fmt(row['clean_minus_boundary'])} | {_fmt(row['auc'])} |"
        )
    if args.actor_checkpoints and learner.refiner_cfg.use_ic_critic:
        actors = [(str(path), load_actor(path)[0]) for path in args.actor_checkpoints]
        report["table8"] = diagnostics.actor_checkpoint_table(learner, replay, actors)
        rows = [
            (f"hinge-active at {r['checkpoint']}", r["hinge_active"]) for r in report["table8"]["checkpoints"]
        ]
        rows += [(k, v) for k, v in report["table8"].items() if k != "checkpoints"]
        _print_table("Table 8: actor checkpoints on boundary contexts (final Q_ic)", rows)
    report["table9"] = {
        f"last_{n}": diagnostics.intervention_statistics(replay, n) for n in args.last_episodes
    }
    report["table9"]["all"] = diagnostics.intervention_statistics(replay)
    _print_table(
        "Table 9: intervention statistics (replay episodes, steps inside the stored window)",
        [(f"{w} {k}", v) for w, d in report["table9"].items() for k, v in d.items()],
    )
    if args.episode_log:
        from lerobot_torl.rl.online.episode_log import (
            episode_log_statistics,
            quarter_statistics,
            read_episode_log,
        )

        log = read_episode_log(args.episode_log)
        report["table9_episodes"] = {f"last_{n}": episode_log_statistics(log, n) for n in args.last_episodes}
        report["table9_episodes"]["all"] = episode_log_statistics(log)
        quarters = quarter_statistics(log)
        if quarters is not None:
            report["table9_episodes"]["first_quarter"] = quarters["first_quarter"]
            report["table9_episodes"]["last_quarter"] = quarters["last_quarter"]
        _print_table(
            "Table 9: online episodes (episodes.csv, whole episodes)",
            [(f"{w} {k}", v) for w, d in report["table9_episodes"].items() for k, v in d.items()],
        )
    if args.output_path:
        from lerobot_torl.data.io import atomic_write_text

        atomic_write_text(args.output_path, json.dumps(report, indent=1))
    return report


def cli() -> None:
    main()


if __name__ == "__main__":
    cli()
