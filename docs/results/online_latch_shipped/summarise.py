"""Summarise the Stage II runs of commands.md: per variant and seed, the deployed policy's lerobot-eval score and the
online episodes' Table 9 statistics (first vs last quarter); pooled counts with a one-sided Fisher exact test and a
paired sign test over the shared scoring scenes, each against the reference deployed the same way.

    python summarise.py summary.json [outputs/stage2 | runs] 2> summary.md

The quarter statistics are torl-diagnose's (``quarter_statistics``: the human-step ratio pooled over each quarter's
steps).
"""

import json
import sys
from math import comb
from pathlib import Path

from lerobot_torl.rl.online.episode_log import EPISODE_LOG, quarter_statistics, read_episode_log

RUNS = Path(sys.argv[2] if len(sys.argv) > 2 else "outputs/stage2")
# Scored and online run directories: outputs/stage2/{eval,online}/<name> as the commands write them, or runs/<name>
# holding both as committed here.
EVAL_DIR, ONLINE_DIR = (RUNS / "eval", RUNS / "online") if (RUNS / "eval").is_dir() else (RUNS, RUNS)


def fisher_greater(a: int, n1: int, b: int, n2: int) -> float:
    """P(X >= a) for group 1's successes under the hypergeometric null: one-sided, group 1 better."""
    successes, total = a + b, n1 + n2
    upper = min(n1, successes)
    tail = sum(comb(n1, x) * comb(n2, successes - x) for x in range(a, upper + 1))
    return tail / comb(total, successes)


def sign_test_greater(wins: int, losses: int) -> float:
    """Exact one-sided sign test on the discordant scenes (McNemar): P(>= wins of wins + losses | p = 1/2)."""
    discordant = wins + losses
    if not discordant:
        return 1.0
    return sum(comb(discordant, i) for i in range(wins, discordant + 1)) / 2**discordant


def table9(run: Path) -> dict | None:
    if not (run / EPISODE_LOG).is_file():
        return None
    return quarter_statistics(read_episode_log(run))


def main() -> None:
    runs = {}
    for name in sorted(p.name for p in EVAL_DIR.glob("*_s*")):
        scored, online = EVAL_DIR / name, ONLINE_DIR / name
        if not (scored / "eval_info.json").is_file():
            continue  # not scored (yet)
        info = json.loads((scored / "eval_info.json").read_text())
        per_episode = info["per_task"][0]["metrics"]["successes"]
        variant, seed = name.rsplit("_s", 1)
        runs[name] = {
            "variant": variant,
            "seed": int(seed),
            "successes": int(sum(per_episode)),
            "trials": len(per_episode),
            "per_episode": per_episode,
            "table9": table9(online),
        }
    Path(sys.argv[1]).write_text(json.dumps(runs, indent=1))
    reference = runs.get("reference_s0")
    out = sys.stderr
    print(
        "| variant | seeds | deployed score per seed (30 trials) | pooled | one-sided Fisher p vs reference | "
        "scenes won / lost vs reference (paired sign test p) | human-step ratio first -> last quarter | "
        "interventions / episode first -> last |",
        file=out,
    )
    print("|---|---|---|---|---|---|---|---|", file=out)
    for variant in dict.fromkeys(r["variant"] for r in runs.values()):
        group = sorted((r for r in runs.values() if r["variant"] == variant), key=lambda r: r["seed"])
        k, n = sum(r["successes"] for r in group), sum(r["trials"] for r in group)
        scores = ", ".join(f"{r['successes']}/{r['trials']}" for r in group)
        fisher = paired = "—"
        if reference and variant != "reference":
            fisher = f"{fisher_greater(k, n, reference['successes'], reference['trials']):.2f}"
            wins = sum(a and not b for r in group for a, b in zip(r["per_episode"], reference["per_episode"]))
            losses = sum(
                b and not a for r in group for a, b in zip(r["per_episode"], reference["per_episode"])
            )
            paired = f"{wins} / {losses} (p = {sign_test_greater(wins, losses):.2f})"
        stats = [r["table9"] for r in group if r["table9"]]
        ratio, takeovers = (
            "; ".join(f"{t['first_quarter'][key]:.2f} -> {t['last_quarter'][key]:.2f}" for t in stats) or "—"
            for key in ("human_step_ratio", "interventions_per_episode")
        )
        seeds = [r["seed"] for r in group]
        print(
            f"| {variant} | {seeds} | {scores} | {k}/{n} ({k / n:.0%}) | {fisher} | {paired} | {ratio} | {takeovers} |",
            file=out,
        )


if __name__ == "__main__":
    main()
