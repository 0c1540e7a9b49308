"""The end-to-end demo (README's main job): the paper's pipeline on the sim twin, on a CPU.

    python -m lerobot_torl.demo [--quick] [--out demo_output]

Stages, each a real CLI of this project or of LeRobot (the report prints every command verbatim):
scripted demonstrations (``torl-sim record``) -> merged dataset (``lerobot-edit-dataset``), validated and
plotted (``torl-dataset``) -> the small ``torl_reference`` (fusion=torl) and the pi0.5-style baseline
(fusion=none) (``lerobot-train``) -> token encoder (``torl-token-encoder``) -> stage estimator
(``torl-stage``) -> online refinement of the latch stage with the scripted supervisor (``torl-online``)
-> the protocol on held-out seeds (``torl-eval protocol``) -> ``demo_output/report.md``.
The numbers are whatever this small CPU run measures; the report states the budget.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from lerobot_torl.demo_runner import Pipeline, python_cli

SUBTASKS = ("coffee_cup", "latch", "egg")


@dataclass(frozen=True)
class Preset:
    name: str
    episodes_per_task: int  # scripted demonstrations per subtask
    image_size: tuple[int, int]  # camera H, W in the sim (the policy resizes to its own resolution)
    train_steps: int
    batch_size: int
    token_encoder_steps: int
    stage_epochs: int
    online_warmup_chunks: int
    online_warmup_updates: int
    online_total_chunks: int
    online_variants: tuple[str, ...]
    trials: int  # protocol trials per task and method (the paper uses 30)
    policy_chunk: int = 50  # H
    policy_n_action_steps: int = 10  # K, receding horizon
    # How torl-online routes the refiner: the stage estimator + gate (as deployed), or the twin's stage label
    # where the preset's estimator is too briefly trained to be confident (quick: 2 epochs; pipeline check only).
    online_routing: str = "estimator"


PRESETS = {
    # Sized for 35-60 minutes on the 2-core CPU box (61 min in the committed run, beside the test suite):
    # lerobot-train's data loading (MP4 cameras, one worker) hides behind the model step (docs/reference.md,
    # "Training speed"), the learner runs ~11 updates/s, the sim with three cameras ~30 ms per step.
    "default": Preset("default", episodes_per_task=12, image_size=(48, 64), train_steps=1200, batch_size=8,
                      token_encoder_steps=300, stage_epochs=30, online_warmup_chunks=100, online_warmup_updates=600,
                      online_total_chunks=300, online_variants=("torl", "no_ic_critic", "rlt"), trials=10),
    "quick": Preset("quick", episodes_per_task=1, image_size=(32, 40), train_steps=6, batch_size=2,
                    token_encoder_steps=4, stage_epochs=2, online_warmup_chunks=4, online_warmup_updates=8,
                    online_total_chunks=8, online_variants=("torl",), trials=1, policy_chunk=20,
                    online_routing="ground_truth"),
}

METHOD_NAMES = {"none": "pi0.5 (fusion=none)", "torl": "TORL-VLA w/o RL (fusion=torl)", "refined": "TORL-VLA (latch refined)"}


def build_pipeline(preset: Preset, out: Path) -> Pipeline:
    data, train, evals = out / "data", out / "train", out / "eval"
    h, w = preset.image_size
    # OMP_WAIT_POLICY: with OpenMP's default spin-wait a 2-thread torch process sharing the 2 cores with
    # anything else busy runs ~15x slower (lerobot-train measured 3.4 s per step instead of 0.07).
    pipeline = Pipeline(out, env={"HF_HUB_OFFLINE": "1", "MUJOCO_GL": "egl", "WANDB_MODE": "disabled",
                                  "HF_LEROBOT_HOME": str(out / "lerobot_home"), "TOKENIZERS_PARALLELISM": "false",
                                  "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "PASSIVE")})
    record = [python_cli("torl-sim", "record", "--task", task, "--episodes", preset.episodes_per_task,
                         "--out", data / task, "--image-size", h, w,
                         "--seed", 1000 * i, "--repo-id", f"local/demo_{task}", "--overwrite")
              for i, task in enumerate(SUBTASKS)]
    pipeline.add("record scripted demonstrations", record, estimate_s=60 + 9 * preset.episodes_per_task * 3)
    merged = data / "demos"
    pipeline.add("merge, validate and plot the dataset", [
        python_cli("lerobot-edit-dataset", "--new_repo_id", "local/demo_demos", "--new_root", merged,
                   "--operation.type", "merge",
                   "--operation.repo_ids", "[" + ",".join(f"local/demo_{t}" for t in SUBTASKS) + "]",
                   "--operation.roots", "[" + ",".join(str(data / t) for t in SUBTASKS) + "]"),
        python_cli("torl-dataset", "validate", merged),
        python_cli("torl-dataset", "info", merged, "--json"),
        python_cli("torl-dataset", "plot", merged, "--episode", preset.episodes_per_task, "--out", out / "plots" / "latch_demo_wrench.png"),
    ], estimate_s=30)
    for fusion in ("torl", "none"):
        pipeline.add(f"train reference fusion={fusion}", [python_cli(
            "lerobot-train", "--policy.type=torl_reference", "--policy.backbone=small", "--policy.tokenizer=torl_offline",
            f"--policy.fusion={fusion}", "--policy.device=cpu", "--policy.push_to_hub=false",
            f"--policy.chunk_size={preset.policy_chunk}", f"--policy.n_action_steps={preset.policy_n_action_steps}",
            "--policy.image_resolution=[32,32]", "--policy.num_inference_steps=5",
            "--dataset.repo_id=local/demo_demos", f"--dataset.root={merged}", f"--output_dir={train / fusion}",
            f"--steps={preset.train_steps}", f"--batch_size={preset.batch_size}", f"--save_freq={preset.train_steps}",
            f"--log_freq={max(1, preset.train_steps // 20)}", "--num_workers=1", "--wandb.enable=false", "--seed=0",
        )], estimate_s=30 + preset.train_steps / 3.0)
    reference = train / "torl" / "checkpoints" / "last" / "pretrained_model"
    baseline = train / "none" / "checkpoints" / "last" / "pretrained_model"
    pipeline.add("train token encoder (z_vla)", [python_cli(
        "torl-token-encoder", "train", "--policy-path", reference, "--dataset-root", merged,
        "--dataset-repo-id", "local/demo_demos", "--output-dir", out / "token_encoder",
        "--steps", preset.token_encoder_steps, "--batch-size", preset.batch_size, "--d-model", 64)],
        estimate_s=20 + preset.token_encoder_steps * 0.1)
    pipeline.add("train stage estimator", [
        # z_vla stream from the reference the estimator is deployed with (one reference query per chunk)
        python_cli("torl-stage", "train", "--dataset_root", merged, "--output", out / "stage_estimator",
                   "--reference_path", reference, "--token_encoder_path", out / "token_encoder", "--epochs", preset.stage_epochs),
    ], estimate_s=20 + preset.stage_epochs)
    online_runs = {}
    for variant in preset.online_variants:
        online_runs[variant] = out / "online" / variant
        pipeline.add(f"online refinement latch ({variant})", [python_cli(
            "torl-online", "--env.type=torl_latchbox", "--env.task=latch", f"--env.reference_path={reference}",
            f"--env.token_encoder_path={out / 'token_encoder'}", f"--env.image_height={h}", f"--env.image_width={w}",
            f"--env.estimator_path={out / 'stage_estimator'}" if preset.online_routing == "estimator" else "--env.routing=ground_truth",
            "--stage=latch_lock",
            f"--variant={variant}", f"--output_dir={online_runs[variant]}",
            f"--schedule.warmup_chunks={preset.online_warmup_chunks}",
            f"--schedule.warmup_updates={preset.online_warmup_updates}",
            f"--schedule.total_chunks={preset.online_total_chunks}", "--eval_episodes=0", "--wait_for_learner=true",
        )], estimate_s=60 + preset.online_total_chunks * 0.6 + preset.online_warmup_updates * 0.02)
    deployed = out / "torl_policy"
    pipeline.add("assemble the deployable torl policy", [python_cli(
        "torl-deploy", "--reference", reference, "--token-encoder", out / "token_encoder",
        "--estimator", out / "stage_estimator", "--refiner", f"latch_lock={online_runs[preset.online_variants[0]]}",
        "--out", deployed)], estimate_s=10)
    protocol = []
    for method, path, tasks in (("none", baseline, SUBTASKS), ("torl", reference, SUBTASKS), ("refined", deployed, ("latch",))):
        protocol.append(python_cli(
            "torl-eval", "protocol", f"--policy.path={path}", "--env.type=torl_latchbox", "--tasks", *tasks,
            "--trials", preset.trials, "--image-size", h, w, "--method", METHOD_NAMES[method], "--out", evals))
    pipeline.add("protocol on held-out seeds", protocol, estimate_s=preset.trials * 7 * 8)
    calls = ["--warmup", 5, "--calls", 30] if preset.name != "quick" else ["--warmup", 1, "--calls", 3]
    pipeline.add("latency (Table 10)", [python_cli(
        "torl-eval", "latency", f"--base.path={baseline}", f"--policy.path={deployed}", "--image-size", h, w, *calls,
        "--out", out / "latency.md")], estimate_s=60)
    pipeline.add("diagnostic plots (Figs. 9, 11, 13)", [python_cli(
        "torl-eval", "plots", f"--policy.path={reference}", f"--dataset.root={merged}",
        "--estimator", out / "stage_estimator", "--token-encoder", out / "token_encoder", "--episode", preset.episodes_per_task,
        "--out", out / "plots")], estimate_s=30)
    pipeline.add("report", [[sys.executable, "-m", "lerobot_torl.demo", "report", "--out", str(out),
                             "--preset", preset.name]], estimate_s=20)
    return pipeline


# ------------------------------------------------------------------------------------------- report
def _load_json(path: Path) -> dict | list | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _ordering_statement(runs: dict[str, dict]) -> list[str]:
    """Where the sim result agrees or disagrees with the paper's ordering (TORL > pi0.5, refined > reference)."""
    lines = []
    none, torl = runs.get(METHOD_NAMES["none"]), runs.get(METHOD_NAMES["torl"])
    if none and torl:
        for task in SUBTASKS:
            a, b = torl["tasks"].get(task), none["tasks"].get(task)
            if not a or not b:
                continue
            verdict = ("agrees with the paper" if a["successes"] > b["successes"] else
                       "a tie; the paper has the wrench-aware reference ahead" if a["successes"] == b["successes"] else
                       "disagrees with the paper")
            lines.append(f"- {task}: TORL reference {a['successes']}/{a['trials']} vs pi0.5-style {b['successes']}/{b['trials']} "
                         f"— {verdict} (paper, real robot: TORL-VLA w/o RL above pi0.5 on every subtask).")
    refined = runs.get(METHOD_NAMES["refined"])
    if refined and torl and "latch" in refined["tasks"] and "latch" in torl["tasks"]:
        a, b = refined["tasks"]["latch"], torl["tasks"]["latch"]
        verdict = ("agrees with the paper" if a["successes"] > b["successes"] else
                   "a tie; the paper has the refined policy ahead" if a["successes"] == b["successes"] else "disagrees with the paper")
        lines.append(f"- latch: refined {a['successes']}/{a['trials']} vs reference {b['successes']}/{b['trials']} — {verdict} "
                     "(paper, real robot: online refinement raises Latch from 23/30 to 29/30).")
    return lines or ["- (no comparable runs finished)"]


def _online_summary(variant: str, run_dir: Path) -> str | None:
    import csv

    path = run_dir / "episodes.csv"
    if not path.is_file():
        return None
    rows = [r for r in csv.DictReader(path.open()) if r.get("phase") == "online"]
    summary = _load_json(run_dir / "summary.json") or {}
    if not rows:
        return f"| {variant} | {summary.get('learner_steps', '—')} | 0 | — | — | — | — |"
    quarter = max(1, len(rows) // 4)
    early, late = rows[:quarter], rows[-quarter:]

    def mean(part, key, as_bool=False):
        values = [(r[key] == "True") if as_bool else float(r[key]) for r in part]
        return sum(values) / len(values)

    def pair(key, fmt, as_bool=False):
        return f"{fmt.format(mean(early, key, as_bool))} → {fmt.format(mean(late, key, as_bool))}"

    return (f"| {variant} | {summary.get('learner_steps', '—')} | {len(rows)} | {pair('success', '{:.0%}', True)} | "
            f"{pair('human_step_ratio', '{:.2f}')} | {pair('interventions', '{:.2f}')} | "
            f"{pair('intervention_free', '{:.0%}', True)} |")


def write_report(out: Path, preset: Preset) -> Path:
    from lerobot_torl.demo_runner import commands_markdown, fmt_duration
    from lerobot_torl.eval.protocol import (
        PAPER_ONLINE_ABLATIONS,
        PAPER_REFERENCE_ABLATIONS,
        ablation_table,
        failure_table,
        main_table,
    )

    state = _load_json(out / "pipeline.json") or []
    runs = {}
    for path in sorted((out / "eval").glob("*.json")):
        run = json.loads(path.read_text())
        runs[run["method"]] = run
    ordered = [runs[m] for m in METHOD_NAMES.values() if m in runs]
    plots = sorted(p.relative_to(out) for p in out.rglob("*.png"))
    lines = [
        "# TORL-VLA on the sim twin — demo report",
        "",
        f"Preset **{preset.name}** on this machine's CPU; generated {time.strftime('%Y-%m-%d %H:%M:%S %Z')}.",
        "This is a **small CPU run**: a small backbone of the pi0.5 architecture, "
        f"{preset.episodes_per_task} scripted demonstrations per subtask, {preset.train_steps} training steps, "
        f"{preset.online_total_chunks} online chunks, {preset.trials} protocol trials per task (the paper: 30). "
        "The numbers are whatever this run measured; they are not the paper's real-robot results.",
        "",
        "## Budget: wall time per stage",
        "",
        "| stage | status | wall time |",
        "|---|---|---|",
        *[f"| {s['name']} | {s['status']} | {fmt_duration(s['wall_s']) if s['wall_s'] is not None else '—'} |" for s in state],
        f"| **total** | | **{fmt_duration(sum(s['wall_s'] or 0 for s in state))}** |",
        "",
        "## Main table (held-out seeds, no interventions, no updates while scoring)",
        "",
        main_table(ordered) if ordered else "(no protocol run finished)",
        "",
        "### Failures by name",
        "",
        failure_table(ordered) if ordered else "(none)",
        "",
        ablation_table(ordered, PAPER_REFERENCE_ABLATIONS, "Reference ablations (not run by the demo: train "
                       "--policy.use_history_token=false etc. and score with --method '<row name>' to fill them)"),
        "",
        ablation_table(ordered, PAPER_ONLINE_ABLATIONS, "Online ablations (the demo trains them on the latch stage; "
                       "see the online table below)"),
        "",
        "### Agreement with the paper's ordering",
        "",
        *_ordering_statement(runs),
        "",
    ]
    online = [_online_summary(variant, out / "online" / variant) for variant in preset.online_variants]
    online = [row for row in online if row]
    if online:
        lines += ["## Online refinement (latch stage, scripted supervisor as the human)", "",
                  "Per variant, over the first and the last quarter of online episodes (the paper's Table 9 statistics):", "",
                  "Episode success here includes the supervisor's takeovers (training episodes); the autonomous "
                  "score of the refined policy is the protocol row above.", "",
                  "| variant | learner steps | online episodes | success (with takeovers) early → late | human-step ratio early → late | "
                  "interventions / episode early → late | intervention-free early → late |",
                  "|---|---|---|---|---|---|---|", *online, ""]
    if (out / "latency.md").is_file():
        lines += ["## Latency (the paper's Table 10, on this machine)", "", (out / "latency.md").read_text(), ""]
    metrics = _load_json(out / "stage_estimator" / "metrics.json")
    if metrics:
        labels = metrics["labels"]
        lines += ["## Stage estimator (held-out episodes)", "",
                  f"Chunk accuracy {100 * metrics['accuracy']:.1f}% over {metrics['num_chunks']} held-out chunks "
                  f"(episodes {metrics['held_out_episodes']}); mean confidence {metrics['mean_confidence']:.2f}. "
                  "Per-stage accuracy: " + ", ".join(
                      f"{k} {'—' if v is None else f'{100 * v:.0f}%'}" for k, v in metrics["per_stage_accuracy"].items()) + ".",
                  "", "Confusion (rows = ground truth, columns = predicted):", "",
                  "| | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|",
                  *[f"| {labels[i]} | " + " | ".join(str(v) for v in row) + " |" for i, row in enumerate(metrics["confusion"])], ""]
    if plots:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.as_posix()})" for p in plots] + [""]
    lines += ["## Exact commands", "", commands_markdown(state)]
    path = out / "report.md"
    tmp = path.with_name(".report.md.tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m lerobot_torl.demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", nargs="?", default="run", choices=("run", "report"))
    parser.add_argument("--quick", action="store_true", help="tiny budgets, same code path (about 5 minutes)")
    parser.add_argument("--preset", choices=sorted(PRESETS), default=None, help="default: 'quick' with --quick, else 'default'")
    parser.add_argument("--out", type=Path, default=Path("demo_output"))
    parser.add_argument("--keep", action="store_true", help="do not clear --out before running")
    args = parser.parse_args(argv)
    preset = PRESETS[args.preset or ("quick" if args.quick else "default")]
    out = args.out.resolve()
    if args.command == "report":
        print(f"wrote {write_report(out, preset)}")
        return 0
    if out.exists() and not args.keep:
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "preset.json").write_text(json.dumps(asdict(preset), indent=2))
    pipeline = build_pipeline(preset, out)
    print(f"TORL-VLA demo, preset {preset.name}: {len(pipeline.stages)} stages, output in {out}")
    ok = pipeline.run()
    print(f"report: {out / 'report.md'}" if ok else "demo stopped; see the stage log above")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
