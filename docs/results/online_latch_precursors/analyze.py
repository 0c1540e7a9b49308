"""Summaries of torl-online runs from their episodes.csv and summary.json: online quarters, eval failures."""
import collections, json, sys
from pathlib import Path
from lerobot_torl.rl.online.episode_log import read_episode_log

def quarter_stats(rows):
    steps = sum(r.steps for r in rows)
    return dict(n=len(rows), succ=sum(r.success for r in rows), hsr=sum(r.human_steps for r in rows) / max(steps, 1),
                takeovers=sum(r.interventions for r in rows) / max(len(rows), 1),
                free=sum(r.intervention_free for r in rows) / max(len(rows), 1))

for run in sys.argv[1:]:
    stats = read_episode_log(run)
    warm = [s for s in stats if s.phase == "warmup"]
    online = [s for s in stats if s.phase == "online"]
    print(f"## {run}")
    print("warmup", {k: round(v, 3) for k, v in quarter_stats(warm).items()})
    q = len(online) // 4
    for i in range(4):
        part = online[i * q:(i + 1) * q] if i < 3 else online[3 * q:]
        print(f"online quarter {i + 1}", {k: round(v, 3) for k, v in quarter_stats(part).items()})
    for phase in sorted({s.phase for s in stats} - {"warmup", "online"}):
        rows = [s for s in stats if s.phase == phase]
        print(phase, len(rows), dict(collections.Counter(s.failure or ("success" if s.success else "timeout") for s in rows)))
    summary = Path(run) / "summary.json"
    if summary.is_file():
        print(json.loads(summary.read_text()))
