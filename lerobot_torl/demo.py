"""The end-to-end demo (README's main job): the paper's pipeline on the sim twin, on a CPU.

    python -m lerobot_torl.demo [run|report] [--quick=true] [--from_scratch=true] [--output_dir=demo_output]

By default the demo starts from the trained references shipped under ``models/latchbox/`` (``<task>_torl``,
``<task>_none``; their model cards give the recipe and the 30-trial scores). Stages, each a real CLI of this
project or of LeRobot (the report prints every command verbatim): scripted demonstrations (``torl-sim
record``) -> merged dataset (``lerobot-edit-dataset``), validated and plotted (``torl-dataset``) -> token
encoder (``torl-token-encoder``) -> stage estimator (``torl-stage``) -> online refinement of the latch stage
from the latch reference with the scripted supervisor (``torl-online``) -> the deployable ``torl`` policy
(``torl-deploy``) -> the protocol on held-out seeds (``torl-eval protocol``) -> ``demo_output/report.md``.

``--from_scratch=true`` first trains every reference with its subtask's shipped recipe (``RECIPES``: the
demonstrations, ``lerobot-train`` flags and budget, the checkpoint kept and its execution settings, as the model
cards give them; fusion=torl and the fusion=none peer alike) and runs the rest from those; on the 2-core CPU box
that is hours, not minutes (docs/reference.md, "Learnability ladder"). The numbers are whatever the run
measures; the report states the budget and the wall time of every stage.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from lerobot_torl.demo_runner import Pipeline, python_cli

SUBTASKS = ("coffee_cup", "latch", "egg")
FUSIONS = ("torl", "none")
# The shipped references: models/latchbox/<MODEL_TASK_NAMES[task]>_<fusion> (a repository folder, not package data).
MODELS_ROOT = Path(__file__).resolve().parents[1] / "models" / "latchbox"
MODEL_TASK_NAMES = {"coffee_cup": "cup", "latch": "latch", "egg": "egg"}
# Every shipped reference's demonstrations come from seed RECIPE_SEED at RECIPE_IMAGE_SIZE, and it is scored
# executing whole chunks (n_action_steps = chunk, the flow's central sample), written into config.json by
# scripts/ship_model.py.
RECIPE_SEED = 2000
RECIPE_IMAGE_SIZE = (48, 64)
RECIPE_CHUNK = 50
WIDE_SMALL_BACKBONE = (
    "--policy.small_vlm_width=128",
    "--policy.small_vlm_mlp_dim=256",
    "--policy.small_expert_width=128",
    "--policy.small_expert_mlp_dim=256",
)


@dataclass(frozen=True)
class Recipe:
    """How one subtask's shipped reference was made (its model card under models/latchbox/); what
    --from_scratch=true reruns for fusion=torl and, with the same data and flags, for the fusion=none peer."""

    episodes: int  # demonstrations recorded for training
    record_flags: tuple[str, ...]  # torl-sim record flags beyond task, size, seed and count
    policy_flags: tuple[str, ...]  # lerobot-train --policy.* flags beyond those every recipe shares
    steps: int  # the learning-rate schedule's length (--steps)
    kept_step: int  # the checkpoint shipped: the end of the schedule, or an earlier one that scored higher
    contact_replanning: bool  # fusion=torl re-plans every 5 steps in contact (touch-blind peers never do)
    seconds_per_step: float  # measured on the 2-core CPU box, one torch thread: the stage estimates

    def execution(self, fusion: str) -> tuple[str, ...]:
        replan = self.contact_replanning and fusion == "torl"
        return (f"n_action_steps={RECIPE_CHUNK}", "inference_noise_scale=0.0") + (
            ("contact_n_action_steps=5",) if replan else ()
        )


# latch_torl / latch_none: teleoperation-like demonstrations at 32 px (the card's recipe). egg_torl: clean-expert
# demonstrations with DART-style execution noise, 64 px, the wider small backbone, per-horizon delta units and the
# state on the action expert (noised in training), kept at 2000 of 4000 steps. cup_torl: the egg's recipe on
# demonstrations whose grasp lands off the cup's centre and that never retry at the rim, every chunk dimension an
# absolute command and ACT's L1 objective in place of flow matching, kept at the end of its 4000-step schedule.
# The fusion=none peer gets its torl's budget (the shipped latch_none is the 4000-step run; latch_torl's card
# scores both).
_LATCH_RECIPE = Recipe(
    episodes=60,
    record_flags=(),
    policy_flags=("--policy.image_resolution=[32,32]",),
    steps=8000,
    kept_step=8000,
    contact_replanning=True,
    seconds_per_step=0.3,
)
_CORRECTIVE_64PX_RECIPE = Recipe(
    episodes=100,
    record_flags=("--clean_expert=true", "--execution_noise=0.01"),
    policy_flags=(
        "--policy.image_resolution=[64,64]",
        *WIDE_SMALL_BACKBONE,
        "--policy.delta_scale=per_horizon",
        "--policy.state_to_expert=true",
        "--policy.state_to_expert_noise=0.05",
    ),
    steps=4000,
    kept_step=2000,
    contact_replanning=False,
    seconds_per_step=0.8,
)
_CUP_RECIPE = Recipe(
    episodes=100,
    record_flags=(
        *_CORRECTIVE_64PX_RECIPE.record_flags,
        "--cup_grasp_offset=0.012",
        "--cup_rim_retries=0",
    ),
    policy_flags=(
        *_CORRECTIVE_64PX_RECIPE.policy_flags,
        "--policy.joint_delta=false",
        "--policy.gripper_delta=false",
        "--policy.action_objective=regression",
    ),
    steps=4000,
    kept_step=4000,
    contact_replanning=False,
    seconds_per_step=0.7,
)
RECIPES = {"coffee_cup": _CUP_RECIPE, "latch": _LATCH_RECIPE, "egg": _CORRECTIVE_64PX_RECIPE}


def shipped_reference(task: str, fusion: str) -> Path | None:
    """The shipped reference of one subtask, or None where none is shipped."""
    path = MODELS_ROOT / f"{MODEL_TASK_NAMES[task]}_{fusion}"
    return path if (path / "config.json").is_file() else None


@dataclass(frozen=True)
class Preset:
    name: str
    episodes_per_task: int  # scripted demonstrations per subtask for the dataset tools and the estimator
    batch_size: int
    token_encoder_steps: int
    stage_epochs: int
    online_warmup_chunks: int
    online_warmup_updates: int
    online_total_chunks: int
    online_variants: tuple[str, ...]
    trials: int  # protocol trials per task and method (the paper uses 30)
    # How torl-online routes the refiner: the stage estimator + gate (as deployed), or the twin's stage label
    # where the preset's estimator is too briefly trained to be confident (quick: 2 epochs; pipeline check only).
    online_routing: str = "estimator"


PRESETS = {
    # Sized for <= 45 minutes on the 2-core CPU box from the shipped references: the learner runs ~11
    # updates/s, the sim with three cameras ~30 ms per step; --from_scratch=true adds the ladder's training
    # runs (RECIPES).
    "default": Preset(
        "default",
        episodes_per_task=12,
        batch_size=8,
        token_encoder_steps=300,
        stage_epochs=30,
        online_warmup_chunks=100,
        online_warmup_updates=600,
        online_total_chunks=300,
        online_variants=("torl", "no_ic_critic", "rlt"),
        trials=10,
    ),
    "quick": Preset(
        "quick",
        episodes_per_task=1,
        batch_size=2,
        token_encoder_steps=4,
        stage_epochs=2,
        online_warmup_chunks=4,
        online_warmup_updates=8,
        online_total_chunks=8,
        online_variants=("torl",),
        trials=1,
        online_routing="ground_truth",
    ),
}

METHOD_NAMES = {
    "none": "pi0.5 (fusion=none)",
    "torl": "TORL-VLA w/o RL (fusion=torl)",
    "refined": "TORL-VLA (latch refined)",
    "shipped_refined": "TORL-VLA (shipped latch refiner)",
}
# The refined deployable torl policy shipped beside the references (torl-deploy --bundle=true; its model card)
SHIPPED_REFINED = MODELS_ROOT / "latch_torl_refined"


def build_pipeline(preset: Preset, out: Path, from_scratch: bool = False) -> Pipeline:
    data, train, evals = out / "data", out / "train", out / "eval"
    h, w = RECIPE_IMAGE_SIZE
    # OMP_WAIT_POLICY: with OpenMP's default spin-wait a 2-thread torch process sharing the 2 cores with
    # anything else busy runs many times slower (docs/online.md, Speed).
    pipeline = Pipeline(
        out,
        env={
            "HF_HUB_OFFLINE": "1",
            "MUJOCO_GL": "egl",
            "WANDB_MODE": "disabled",
            "HF_LEROBOT_HOME": str(out / "lerobot_home"),
            "TOKENIZERS_PARALLELISM": "false",
            "OMP_WAIT_POLICY": os.environ.get("OMP_WAIT_POLICY", "PASSIVE"),
        },
    )
    # --from_scratch=true records each recipe's training demonstrations; they also feed the dataset tools and
    # the estimator. Otherwise a few teleoperation-like ones per subtask do.
    episodes = {
        task: RECIPES[task].episodes if from_scratch else preset.episodes_per_task for task in SUBTASKS
    }
    first_latch_episode = episodes["coffee_cup"]  # in the merged dataset, cup episodes come first
    record = [
        python_cli(
            "torl-sim",
            "record",
            f"--env.task={task}",
            f"--dataset.num_episodes={episodes[task]}",
            f"--dataset.root={data / task}",
            f"--env.observation_height={h}",
            f"--env.observation_width={w}",
            f"--seed={RECIPE_SEED}",
            f"--dataset.repo_id=local/demo_{task}",
            "--overwrite=true",
            *(RECIPES[task].record_flags if from_scratch else ()),
        )
        for task in SUBTASKS
    ]
    pipeline.add("record scripted demonstrations", record, estimate_s=60 + 7 * sum(episodes.values()))
    merged = data / "demos"
    pipeline.add(
        "merge, validate and plot the dataset",
        [
            python_cli(
                "lerobot-edit-dataset",
                "--new_repo_id",
                "local/demo_demos",
                "--new_root",
                merged,
                "--operation.type",
                "merge",
                "--operation.repo_ids",
                "[" + ",".join(f"local/demo_{t}" for t in SUBTASKS) + "]",
                "--operation.roots",
                "[" + ",".join(str(data / t) for t in SUBTASKS) + "]",
            ),
            python_cli("torl-dataset", "validate", f"--dataset.root={merged}"),
            python_cli("torl-dataset", "info", f"--dataset.root={merged}", "--json=true"),
            python_cli(
                "torl-dataset",
                "plot",
                f"--dataset.root={merged}",
                f"--episode_index={first_latch_episode}",
                f"--output_path={out / 'plots' / 'latch_demo_wrench.png'}",
            ),
        ],
        estimate_s=30,
    )
    if not from_scratch:
        references = {
            fusion: {task: shipped_reference(task, fusion) for task in SUBTASKS} for fusion in FUSIONS
        }
    else:
        references = {
            fusion: {task: out / "references" / f"{MODEL_TASK_NAMES[task]}_{fusion}" for task in SUBTASKS}
            for fusion in FUSIONS
        }
        for task in SUBTASKS:
            recipe = RECIPES[task]
            for fusion in FUSIONS:
                run_dir = train / f"{MODEL_TASK_NAMES[task]}_{fusion}"
                kept = run_dir / "checkpoints" / f"{recipe.kept_step:06d}" / "pretrained_model"
                pipeline.add(
                    f"train {task} reference fusion={fusion}",
                    [
                        python_cli(
                            "lerobot-train",
                            "--policy.type=torl_reference",
                            "--policy.backbone=small",
                            "--policy.tokenizer=torl_offline",
                            f"--policy.fusion={fusion}",
                            "--policy.device=cpu",
                            "--policy.push_to_hub=false",
                            f"--policy.chunk_size={RECIPE_CHUNK}",
                            "--policy.n_action_steps=10",
                            "--policy.num_inference_steps=5",
                            *recipe.policy_flags,
                            f"--dataset.repo_id=local/demo_{task}",
                            f"--dataset.root={data / task}",
                            f"--output_dir={run_dir}",
                            f"--steps={recipe.steps}",
                            f"--batch_size={preset.batch_size}",
                            "--save_freq=1000",
                            "--log_freq=100",
                            "--num_workers=1",
                            "--wandb.enable=false",
                            "--seed=0",
                        ),
                        [
                            sys.executable,
                            str(MODELS_ROOT.parents[1] / "scripts" / "ship_model.py"),
                            f"--policy.path={kept}",
                            f"--output_dir={references[fusion][task]}",
                            *[a for setting in recipe.execution(fusion) for a in ("--set", setting)],
                        ],
                    ],
                    estimate_s=30 + recipe.steps * recipe.seconds_per_step,
                )
    reference, baseline = references["torl"]["latch"], references["none"]["latch"]
    if reference is None or baseline is None:
        raise SystemExit(
            f"the demo starts from models/latchbox/latch_torl and latch_none ({MODELS_ROOT}), which this "
            "checkout lacks; run from a clone of the repository, or pass --from_scratch=true"
        )
    pipeline.add(
        "train token encoder (z_vla)",
        [
            python_cli(
                "torl-token-encoder",
                "train",
                f"--policy.path={reference}",
                f"--dataset.root={merged}",
                "--dataset.repo_id=local/demo_demos",
                f"--output_dir={out / 'token_encoder'}",
                f"--steps={preset.token_encoder_steps}",
                f"--batch_size={preset.batch_size}",
                "--d_model=64",
            )
        ],
        estimate_s=20 + preset.token_encoder_steps * 0.1,
    )
    pipeline.add(
        "train stage estimator",
        [
            # z_vla stream from the reference the estimator is deployed with (one reference query per chunk)
            python_cli(
                "torl-stage",
                "train",
                f"--dataset.root={merged}",
                f"--output_dir={out / 'stage_estimator'}",
                f"--policy.path={reference}",
                f"--token_encoder_path={out / 'token_encoder'}",
                f"--epochs={preset.stage_epochs}",
            ),
        ],
        estimate_s=20 + preset.stage_epochs,
    )
    online_runs = {}
    for variant in preset.online_variants:
        online_runs[variant] = out / "online" / variant
        pipeline.add(
            f"online refinement latch ({variant})",
            [
                python_cli(
                    "torl-online",
                    "--env.type=torl_latchbox",
                    "--env.task=latch",
                    f"--env.reference_path={reference}",
                    f"--env.token_encoder_path={out / 'token_encoder'}",
                    f"--env.observation_height={h}",
                    f"--env.observation_width={w}",
                    f"--env.estimator_path={out / 'stage_estimator'}"
                    if preset.online_routing == "estimator"
                    else "--env.routing=ground_truth",
                    "--stage=latch_lock",
                    f"--variant={variant}",
                    f"--output_dir={online_runs[variant]}",
                    f"--schedule.warmup_chunks={preset.online_warmup_chunks}",
                    f"--schedule.warmup_updates={preset.online_warmup_updates}",
                    f"--schedule.total_chunks={preset.online_total_chunks}",
                    "--eval_episodes=0",
                    "--wait_for_learner=true",
                )
            ],
            estimate_s=60 + preset.online_total_chunks * 0.6 + preset.online_warmup_updates * 0.02,
        )
    deployed = out / "torl_policy"
    pipeline.add(
        "assemble the deployable torl policy",
        [
            python_cli(
                "torl-deploy",
                f"--reference_path={reference}",
                f"--token_encoder_path={out / 'token_encoder'}",
                f"--estimator_path={out / 'stage_estimator'}",
                "--refiners=" + json.dumps({"latch_lock": str(online_runs[preset.online_variants[0]])}),
                f"--output_dir={deployed}",
            )
        ],
        estimate_s=10,
    )
    protocol = []
    for method, paths in (
        ("none", references["none"]),
        ("torl", references["torl"]),
        ("refined", {"latch": deployed}),
        # shown beside this run's own refiner; it starts from the shipped reference, so not with --from_scratch
        (
            "shipped_refined",
            {"latch": None if from_scratch or not SHIPPED_REFINED.is_dir() else SHIPPED_REFINED},
        ),
    ):
        for task, path in paths.items():
            if path is not None:
                protocol.append(
                    python_cli(
                        "torl-eval",
                        "protocol",
                        f"--policy.path={path}",
                        "--env.type=torl_latchbox",
                        f"--env.task={task}",
                        f"--env.observation_height={h}",
                        f"--env.observation_width={w}",
                        f"--trials={preset.trials}",
                        f"--method={METHOD_NAMES[method]}",
                        f"--output_dir={evals / task}",
                    )
                )
    pipeline.add("protocol on held-out seeds", protocol, estimate_s=preset.trials * 6 * len(protocol))
    calls = ["--warmup=5", "--calls=30"] if preset.name != "quick" else ["--warmup=1", "--calls=3"]
    pipeline.add(
        "latency (Table 10)",
        [
            python_cli(
                "torl-eval",
                "latency",
                f"--base.path={baseline}",
                f"--policy.path={deployed}",
                f"--env.observation_height={h}",
                f"--env.observation_width={w}",
                *calls,
                f"--output_path={out / 'latency.md'}",
            )
        ],
        estimate_s=60,
    )
    pipeline.add(
        "diagnostic plots (Figs. 9, 11, 13)",
        [
            python_cli(
                "torl-eval",
                "plots",
                f"--policy.path={reference}",
                f"--dataset.root={merged}",
                f"--estimator_path={out / 'stage_estimator'}",
                f"--token_encoder_path={out / 'token_encoder'}",
                f"--episode_index={first_latch_episode}",
                f"--output_dir={out / 'plots'}",
            )
        ],
        estimate_s=30,
    )
    pipeline.add(
        "report",
        [
            [
                sys.executable,
                "-m",
                "lerobot_torl.demo",
                "report",
                f"--output_dir={out}",
                f"--preset={preset.name}",
                *(["--from_scratch=true"] if from_scratch else []),
            ]
        ],
        estimate_s=20,
    )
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
            verdict = (
                "agrees with the paper"
                if a["successes"] > b["successes"]
                else "a tie; the paper has the wrench-aware reference ahead"
                if a["successes"] == b["successes"]
                else "disagrees with the paper"
            )
            lines.append(
                f"- {task}: TORL reference {a['successes']}/{a['trials']} vs pi0.5-style {b['successes']}/{b['trials']} "
                f"— {verdict} (paper, real robot: TORL-VLA w/o RL above pi0.5 on every subtask)."
            )
    refined = runs.get(METHOD_NAMES["refined"])
    if refined and torl and "latch" in refined["tasks"] and "latch" in torl["tasks"]:
        a, b = refined["tasks"]["latch"], torl["tasks"]["latch"]
        verdict = (
            "agrees with the paper"
            if a["successes"] > b["successes"]
            else "a tie; the paper has the refined policy ahead"
            if a["successes"] == b["successes"]
            else "disagrees with the paper"
        )
        lines.append(
            f"- latch: refined {a['successes']}/{a['trials']} vs reference {b['successes']}/{b['trials']} — {verdict} "
            "(paper, real robot: online refinement raises Latch from 23/30 to 29/30)."
        )
    return lines or ["- (no comparable runs finished)"]


def _online_summary(variant: str, run_dir: Path) -> str | None:
    from lerobot_torl.rl.online.episode_log import EPISODE_LOG, quarter_statistics, read_episode_log

    if not (run_dir / EPISODE_LOG).is_file():
        return None
    quarters = quarter_statistics(read_episode_log(run_dir))
    summary = _load_json(run_dir / "summary.json") or {}
    if quarters is None:
        return f"| {variant} | {summary.get('learner_steps', '—')} | 0 | — | — | — | — |"
    early, late = quarters["first_quarter"], quarters["last_quarter"]

    def pair(key, fmt):
        return f"{fmt.format(early[key])} → {fmt.format(late[key])}"

    return (
        f"| {variant} | {summary.get('learner_steps', '—')} | {quarters['episodes']} | "
        f"{pair('success_rate', '{:.0%}')} | {pair('human_step_ratio', '{:.2f}')} | "
        f"{pair('interventions_per_episode', '{:.2f}')} | {pair('intervention_free_episodes', '{:.0%}')} |"
    )


def _references_paragraph(preset: Preset, from_scratch: bool) -> str:
    if from_scratch:
        budgets = ", ".join(
            f"{task} {RECIPES[task].episodes} demonstrations and {RECIPES[task].steps} steps "
            f"(kept at {RECIPES[task].kept_step})"
            for task in SUBTASKS
        )
        return (
            "Every reference was trained here from scratch with its subtask's shipped recipe (the model cards; "
            f"the fusion=none peer with the same data and flags), at batch {preset.batch_size}: {budgets}."
        )
    shipped = [p.name for fusion in FUSIONS for task in SUBTASKS if (p := shipped_reference(task, fusion))]
    return (
        "Starts from the references shipped under `models/latchbox/` ("
        + ", ".join(f"`{n}`" for n in shipped)
        + "; trained with `lerobot-train`, their model cards give the recipe and 30-trial held-out scores). "
        f"This run records {preset.episodes_per_task} scripted demonstrations per subtask for the dataset tools "
        "and the stage estimator; a subtask without a shipped reference shows — in its column. "
        "`--from_scratch=true` trains every reference first."
    )


def write_report(out: Path, preset: Preset, from_scratch: bool = False) -> Path:
    from lerobot_torl.data.io import atomic_write_text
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
    for path in sorted((out / "eval").rglob("*.json")):  # eval/<task>/<method>.json: one subtask per file
        run = json.loads(path.read_text())
        runs.setdefault(run["method"], {**run, "tasks": {}})["tasks"].update(run["tasks"])
    ordered = [runs[m] for m in METHOD_NAMES.values() if m in runs]
    plots = sorted(p.relative_to(out) for p in out.rglob("*.png"))
    lines = [
        "# TORL-VLA on the sim twin — demo report",
        "",
        f"Preset **{preset.name}** on this machine's CPU; generated {time.strftime('%Y-%m-%d %H:%M:%S %Z')}.",
        "This is a **small CPU run**: a small backbone of the pi0.5 architecture, "
        f"{preset.online_total_chunks} online chunks, {preset.trials} protocol trials per task (the paper: 30). "
        "The numbers are whatever this run measured; they are not the paper's real-robot results.",
        "",
        _references_paragraph(preset, from_scratch),
        "",
        "## Budget: wall time per stage",
        "",
        "| stage | status | wall time |",
        "|---|---|---|",
        *[
            f"| {s['name']} | {s['status']} | {fmt_duration(s['wall_s']) if s['wall_s'] is not None else '—'} |"
            for s in state
        ],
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
        ablation_table(
            ordered,
            PAPER_REFERENCE_ABLATIONS,
            "Reference ablations (not run by the demo: train "
            "--policy.use_history_token=false etc. and score with --method '<row name>' to fill them)",
        ),
        "",
        ablation_table(
            ordered,
            PAPER_ONLINE_ABLATIONS,
            "Online ablations (the demo trains them on the latch stage; see the online table below)",
        ),
        "",
        "### Agreement with the paper's ordering",
        "",
        *_ordering_statement(runs),
        "",
    ]
    online = [_online_summary(variant, out / "online" / variant) for variant in preset.online_variants]
    online = [row for row in online if row]
    if online:
        lines += [
            "## Online refinement (latch stage, scripted supervisor as the human)",
            "",
            "Per variant, over the first and the last quarter of online episodes (the paper's Table 9 statistics):",
            "",
            "Episode success here includes the supervisor's takeovers (training episodes); the autonomous "
            "score of the refined policy is the protocol row above.",
            "",
            "| variant | learner steps | online episodes | success (with takeovers) early → late | human-step ratio early → late | "
            "interventions / episode early → late | intervention-free early → late |",
            "|---|---|---|---|---|---|---|",
            *online,
            "",
        ]
    if (out / "latency.md").is_file():
        lines += [
            "## Latency (the paper's Table 10, on this machine)",
            "",
            (out / "latency.md").read_text(),
            "",
        ]
    metrics = _load_json(out / "stage_estimator" / "metrics.json")
    if metrics:
        labels = metrics["labels"]
        lines += [
            "## Stage estimator (held-out episodes)",
            "",
            f"Chunk accuracy {100 * metrics['accuracy']:.1f}% over {metrics['num_chunks']} held-out chunks "
            f"(episodes {metrics['held_out_episodes']}); mean confidence {metrics['mean_confidence']:.2f}. "
            "Per-stage accuracy: "
            + ", ".join(
                f"{k} {'—' if v is None else f'{100 * v:.0f}%'}"
                for k, v in metrics["per_stage_accuracy"].items()
            )
            + ".",
            "",
            "Confusion (rows = ground truth, columns = predicted):",
            "",
            "| | " + " | ".join(labels) + " |",
            "|---" * (len(labels) + 1) + "|",
            *[
                f"| {labels[i]} | " + " | ".join(str(v) for v in row) + " |"
                for i, row in enumerate(metrics["confusion"])
            ],
            "",
        ]
    if plots:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.as_posix()})" for p in plots] + [""]
    lines += ["## Exact commands", "", commands_markdown(state)]
    return atomic_write_text(out / "report.md", "\n".join(lines))


DEMO_COMMANDS = ("run", "report")
DEMO_PROG = "python -m lerobot_torl.demo"


@dataclass
class DemoConfig:
    """python -m lerobot_torl.demo [run|report]: run the pipeline (run, the default) or rewrite the report of
    --output_dir from what a run left there (report)."""

    quick: bool = False  # tiny budgets, same code path (about 5 minutes)
    preset: str | None = None  # default: 'quick' with --quick=true, else 'default'
    output_dir: str = "demo_output"  # the demo's folder (report.md, pipeline.json, data, runs)
    keep: bool = False  # true: do not clear --output_dir before running
    # true: train every reference with its subtask's shipped recipe first instead of starting from
    # models/latchbox (six trainings of 4000-8000 steps: about 5 hours on the 2-core CPU box)
    from_scratch: bool = False

    def __post_init__(self) -> None:
        from lerobot_torl.config_errors import ConfigError, check_choice

        if self.preset is not None:
            check_choice("--preset", self.preset, sorted(PRESETS))
        if self.from_scratch and self.resolved_preset.name != "default":
            raise ConfigError(
                "--from_scratch=true trains the shipped recipes (RECIPES: hours on a CPU) and runs with the "
                f"default preset, not --preset={self.resolved_preset.name}"
            )

    @property
    def resolved_preset(self) -> Preset:
        return PRESETS[self.preset or ("quick" if self.quick else "default")]


def main(argv: list[str] | None = None) -> int:
    from lerobot_torl.config_errors import parse_or_exit

    args = list(sys.argv[1:] if argv is None else argv)
    command = "run"
    if args and not args[0].startswith("-"):
        command = args.pop(0)
        if command not in DEMO_COMMANDS:
            print(
                f"{DEMO_PROG}: error: unknown command {command!r}: one of {list(DEMO_COMMANDS)}",
                file=sys.stderr,
            )
            raise SystemExit(2)
    if any(a in ("-h", "--help") for a in args):
        print(__doc__.strip() + "\n")  # then draccus lists the flags and exits
    cfg = parse_or_exit(DemoConfig, args=args, prog=DEMO_PROG)
    preset = cfg.resolved_preset
    out = Path(cfg.output_dir).expanduser().resolve()
    if command == "report":
        print(f"wrote {write_report(out, preset, cfg.from_scratch)}")
        return 0
    if out.exists() and not cfg.keep:
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "preset.json").write_text(json.dumps(asdict(preset), indent=2))
    pipeline = build_pipeline(preset, out, from_scratch=cfg.from_scratch)
    print(f"TORL-VLA demo, preset {preset.name}: {len(pipeline.stages)} stages, output in {out}")
    ok = pipeline.run()
    print(f"report: {out / 'report.md'}" if ok else "demo stopped; see the stage log above")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
