"""Per-run IC diagnostics of the cup runs (the paper's Tables 7-8 layout) from runs/*/diagnose.json.

python diagnose_summary.py > diagnose_summary.md
"""

import json
from pathlib import Path

print(
    "| run | Q_task AUC (logged action) | Q_ic AUC (logged action) | boundary contexts | IC-hinge-active per checkpoint |"
)
print("|---|---|---|---|---|")
for path in sorted(Path(__file__).parent.glob("runs/*/diagnose.json")):
    d = json.loads(path.read_text())
    auc = {row["critic_action"]: row["auc"] for row in d["table7"]}
    q_ic = auc.get("q_ic/data")
    hinge = ", ".join(
        c["hinge_active"].split("= ")[-1] for c in (d.get("table8") or {}).get("checkpoints", [])
    )
    print(
        f"| {path.parent.name} | {auc['q_task/data']:.3f} | {'—' if q_ic is None else f'{q_ic:.3f}'} | "
        f"{d['table6']['distribution']['boundary_contexts']} | {hinge or '—'} |"
    )
