"""torl-online with a per-episode failure log (failures.jsonl in --output_dir). No library change:
wraps OnlineRunner.run_episode and reads the sim env's final info["failure"]."""
import json, sys
from pathlib import Path
from lerobot_torl.rl.online import runner as online
from lerobot_torl.rl.online.cli import cli

out = next(a.split("=", 1)[1] for a in sys.argv if a.startswith("--output_dir="))
Path(out).mkdir(parents=True, exist_ok=True)
log = Path(out) / "failures.jsonl"
_orig = online.OnlineRunner.run_episode

def run_episode(self, phase, *, use_actor, allow_intervention=True, store=True, seed=None):
    stats = _orig(self, phase, use_actor=use_actor, allow_intervention=allow_intervention, store=store, seed=seed)
    info = getattr(self.env, "info", {}) or {}
    rec = dict(phase=phase, seed=seed, success=bool(stats.success), failure=info.get("failure"),
               steps=int(stats.steps), human_steps=int(stats.human_steps), interventions=int(stats.interventions))
    with log.open("a") as fh:
        fh.write(json.dumps(rec) + "\n")
    return stats

online.OnlineRunner.run_episode = run_episode
sys.exit(cli())
