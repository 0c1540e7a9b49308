"""``torl-diagnose``: the paper's IC-critic diagnostics (Tables 6-9) on a chunk replay and checkpoints.

    torl-diagnose --replay out/replay --checkpoint out/checkpoints/last \
        --actor_checkpoints out/checkpoints/000010000 out/checkpoints/000020000 out/checkpoints/last
"""

from __future__ import annotations

import argparse
import json
import math

from lerobot_torl.rl import diagnostics
from lerobot_torl.rl.learner import Learner, load_actor
from lerobot_torl.rl.replay import ChunkReplay


def _fmt(v):
    return f"{v:.3f}" if isinstance(v, float) and not math.isnan(v) else str(v)


def _print_table(title: str, rows: list[tuple[str, object]]) -> None:
    print(f"\n### {title}\n\n| metric | value |\n|---|---|")
    for k, v in rows:
        print(f"| {k} | {_fmt(v)} |")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="torl-diagnose", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--replay", required=True, help="chunk replay directory (with manifest.json) written by torl-online")
    p.add_argument("--checkpoint", required=True, help="final refiner checkpoint (its critics score every table)")
    p.add_argument("--actor_checkpoints", nargs="*", default=[], help="actor checkpoints in training order for Table 8 (final critic as fixed scorer)")
    p.add_argument("--last_episodes", type=int, nargs="*", default=[100, 50], help="Table 9 windows: statistics over the last N replay episodes")
    p.add_argument("--episode_log", default=None, help="a torl-online output dir: also report Table 9 over its episodes.csv (whole episodes)")
    p.add_argument("--out", default=None, help="write the report as JSON here")
    return p


def main(argv: list[str] | None = None) -> dict:
    args = build_parser().parse_args(argv)
    replay = ChunkReplay.load(args.replay)
    learner = Learner.from_checkpoint(args.checkpoint)
    if learner.refiner_cfg.dims != replay.dims:
        raise ValueError(f"--checkpoint dims {learner.refiner_cfg.dims} do not match --replay dims {replay.dims}")
    report: dict = {"replay": str(args.replay), "checkpoint": str(args.checkpoint), "num_chunks": len(replay)}
    report["table6"] = {"distribution": diagnostics.boundary_distribution(replay)}
    _print_table("Table 6 (left): boundary-context distribution", list(report["table6"]["distribution"].items()))
    if learner.refiner_cfg.use_ic_critic:
        report["table6"]["actor"] = diagnostics.actor_on_boundaries(learner, replay)
        _print_table("Table 6 (right): actions on boundary contexts (final Q_ic)", list(report["table6"]["actor"].items()))
    report["table7"] = diagnostics.boundary_risk_table(learner, replay)
    print("\n### Table 7: boundary-risk separation (AUC with -Q)\n\n| critic / action | clean mean | boundary mean | clean-boundary | AUC |\n|---|---|---|---|---|")
    for row in report["table7"]:
        print(f"| {row['critic_action']} | {_fmt(row['clean_mean'])} | {_fmt(row['boundary_mean'])} | {_fmt(row['clean_minus_boundary'])} | {_fmt(row['auc'])} |")
    if args.actor_checkpoints and learner.refiner_cfg.use_ic_critic:
        actors = [(str(path), load_actor(path)[0]) for path in args.actor_checkpoints]
        report["table8"] = diagnostics.actor_checkpoint_table(learner, replay, actors)
        rows = [(f"hinge-active at {r['checkpoint']}", r["hinge_active"]) for r in report["table8"]["checkpoints"]]
        rows += [(k, v) for k, v in report["table8"].items() if k != "checkpoints"]
        _print_table("Table 8: actor checkpoints on boundary contexts (final Q_ic)", rows)
    report["table9"] = {f"last_{n}": diagnostics.intervention_statistics(replay, n) for n in args.last_episodes}
    report["table9"]["all"] = diagnostics.intervention_statistics(replay)
    _print_table("Table 9: intervention statistics (replay episodes, steps inside the stored window)", [(f"{w} {k}", v) for w, d in report["table9"].items() for k, v in d.items()])
    if args.episode_log:
        from lerobot_torl.rl.online import read_episode_log

        log = read_episode_log(args.episode_log)
        report["table9_episodes"] = {f"last_{n}": diagnostics.episode_log_statistics(log, n) for n in args.last_episodes}
        report["table9_episodes"]["all"] = diagnostics.episode_log_statistics(log)
        _print_table("Table 9: online episodes (episodes.csv, whole episodes)", [(f"{w} {k}", v) for w, d in report["table9_episodes"].items() for k, v in d.items()])
    if args.out:
        from lerobot_torl.data.io import atomic_write_text

        atomic_write_text(args.out, json.dumps(report, indent=1))
    return report


def cli() -> None:
    main()


if __name__ == "__main__":
    cli()
