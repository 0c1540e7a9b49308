"""Summarise the Stage II runs of commands.md: per variant and seed, the deployed policy's lerobot-eval score and the
online episodes' Table 9 statistics (first vs last quarter); pooled counts with a one-sided Fisher exact test and a
paired sign test over the shared scoring scenes, each against the reference deployed the same way.

    python summarise.py summary.json [outputs/stage2] 2> summary.md
"""

import csv
import json
import sys
from math import comb
from pathlib import Path

RUNS = Path(sys.argv[2] if len(sys.argv) > 2 else "outputs/stage2")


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
    path = run / "episodes.csv"
    if not path.is_file():
        return None
    rows = list(csv.DictReader(path.open()))
    online = [r for r in rows if r["phase"] == "online"]
    if not online:
        return None
    quarter = max(1, len(online) // 4)

    def mean(part, key):
        values = [
            (r[key] == "True") if key in ("success", "intervention_free") else float(r[key]) for r in part
        ]
        return sum(values) / len(values)

    def first_last(key):
        return (mean(online[:quarter], key), mean(online[-quarter:], key))

    return {
        "online_episodes": len(online),
        "warmup_episodes": len(rows) - len(online),
        "human_step_ratio": first_last("human_step_ratio"),
        "interventions": first_last("interventions"),
        "success": first_last("success"),
    }


def main() -> None:
    runs = {}
    for scored in sorted((RUNS / "eval").glob("*_s*")):
        if not (scored / "eval_info.json").is_file():
            continue  # not scored (yet)
        info = json.loads((scored / "eval_info.json").read_text())
        per_episode = info["per_task"][0]["metrics"]["successes"]
        variant, seed = scored.name.rsplit("_s", 1)
        runs[scored.name] = {
            "variant": variant,
            "seed": int(seed),
            "successes": int(sum(per_episode)),
            "trials": len(per_episode),
            "per_episode": per_episode,
            "table9": table9(RUNS / "online" / scored.name),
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
        ratio = (
            "; ".join(f"{t['human_step_ratio'][0]:.2f} -> {t['human_step_ratio'][1]:.2f}" for t in stats)
            or "—"
        )
        takeovers = (
            "; ".join(f"{t['interventions'][0]:.2f} -> {t['interventions'][1]:.2f}" for t in stats) or "—"
        )
        seeds = [r["seed"] for r in group]
        print(
            f"| {variant} | {seeds} | {scores} | {k}/{n} ({k / n:.0%}) | {fisher} | {paired} | {ratio} | {takeovers} |",
            file=out,
        )


if __name__ == "__main__":
    main()
