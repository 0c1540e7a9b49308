"""``torl-eval trace``: one trial step by step, beside the clean scripted expert on the same scene.

The protocol says how a trial ended (``damaged``, ``timeout``, ...); the trace says where it went wrong: the
tool path against the expert's, the gripper command and opening, both pads' normal force and, per control
step, the peak force between the fingers and each body of the scene (what the fingers pressed on). The
expert runs on the same seed, so the scene, its hidden physics and the judges are identical.
"""

from __future__ import annotations

import csv
import gzip
import io
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from lerobot_torl.data import schema

# What each subtask handles, as the trace follows it: the cup's and the egg's body, the latch's bar.
OBJECT_FRAMES = {"coffee_cup": ("body", "cup"), "latch": ("site", "latch_bar_center"), "egg": ("body", "egg")}
# Bodies the fingers can press on (the physics' contact categories other than the fingers themselves).
TOUCHED_BODIES = ("table", "cup_holder", "latch_box", "egg_holder", "egg_cradle", "cup", "egg", "latch")
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")
TRACE_COLUMNS = (
    "step",
    "tcp_x",
    "tcp_y",
    "tcp_z",
    "gripper_opening",
    "gripper_command",
    "left_pad_normal",
    "right_pad_normal",
    "stage",
    "object_x",
    "object_y",
    "object_z",
    *(f"fingers_on_{body}" for body in TOUCHED_BODIES),
)


@dataclass
class Trace:
    """Per-step rows (``TRACE_COLUMNS``) of one trial and how it ended."""

    name: str
    rows: list[list[float]] = field(default_factory=list)
    success: bool = False
    failure: str | None = None

    def column(self, name: str) -> np.ndarray:
        index = TRACE_COLUMNS.index(name)
        return np.array([row[index] for row in self.rows], dtype=float)

    @property
    def outcome(self) -> str:
        return "success" if self.success else (self.failure or "timeout")

    def tcp(self) -> np.ndarray:
        return np.stack([self.column(f"tcp_{axis}") for axis in "xyz"], axis=1)

    def first_touch(
        self, threshold: float | None = None, both_pads: bool = False
    ) -> tuple[int, np.ndarray] | None:
        """(step, tool minus object position in m) when a pad (``both_pads``: both, a pinch) first reads more than
        ``threshold`` N (default: the reference's contact threshold, ``contact_force_threshold``)."""
        if threshold is None:
            threshold = contact_threshold()
        pick = np.minimum if both_pads else np.maximum
        pads = pick(self.column("left_pad_normal"), self.column("right_pad_normal"))
        touching = np.flatnonzero(pads > threshold)
        if not touching.size:
            return None
        row = int(touching[0])
        objects = np.stack([self.column(f"object_{axis}") for axis in "xyz"], axis=1)
        return int(self.column("step")[row]), self.tcp()[row] - objects[row]

    def peak_contacts(self) -> dict[str, tuple[float, int]]:
        """body -> (peak finger force on it in N, the step of the peak), for bodies touched at all."""
        peaks = {}
        for body in TOUCHED_BODIES:
            force = self.column(f"fingers_on_{body}")
            if force.size and force.max() > 0.0:
                peaks[body] = (float(force.max()), int(self.column("step")[int(force.argmax())]))
        return peaks


def contact_threshold() -> float:
    from lerobot_torl.policies.torl_reference.configuration_torl_reference import TorlReferenceConfig

    return float(TorlReferenceConfig.contact_force_threshold)


def object_position(physics, subtask: str) -> np.ndarray:
    """Where the subtask's object is (m, world); NaN once the task is done."""
    if subtask not in OBJECT_FRAMES:
        return np.full(3, np.nan)
    kind, name = OBJECT_FRAMES[subtask]
    return physics.body_pos(name) if kind == "body" else physics.site_pos(name)


def trace_trial(env, actor, seed: int, max_steps: int, name: str) -> Trace:
    """Run ``actor`` (``reset()``, ``act(observation, info)``) for one trial of ``env`` (a ``LatchBoxEnv``), as the
    protocol does (``protocol.run_trial``), recording every step."""
    from lerobot_torl.envs.physics import CAT, GRIPPER_CATEGORIES
    from lerobot_torl.eval.protocol import run_trial

    physics = env.physics
    trace = Trace(name)

    def record(step, action, observation, info):
        wrench = observation["wrench"]
        trace.rows.append(
            [
                step,
                *physics.tcp_pos,
                physics.gripper_opening,
                float(np.asarray(action).reshape(-1)[schema.GRIPPER_INDEX]),
                *(float(wrench[i]) for i in schema.PAD_NORMAL_INDICES),
                info["stage"],
                *object_position(physics, info["subtask"]),
                *(
                    physics.force_between(GRIPPER_CATEGORIES, [CAT[body]], peak=True)
                    for body in TOUCHED_BODIES
                ),
            ]
        )

    result = run_trial(env, actor, env.task_name, seed, max_steps, on_step=record)
    trace.success, trace.failure = result.success, result.failure
    return trace


def path_distance(traced: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Per step of ``traced``, the distance (m) to the nearest point of the ``reference`` tool path.

    Time-free on purpose: a policy that follows the expert's path at another speed is on the path.
    """
    gaps = np.linalg.norm(traced[:, None, :] - reference[None, :, :], axis=2)
    return gaps.min(axis=1)


@dataclass
class TraceReport:
    policy: Trace
    expert: Trace
    divergence_m: float

    @cached_property
    def path_error(self) -> np.ndarray:
        return path_distance(self.policy.tcp(), self.expert.tcp())

    @property
    def first_divergence_step(self) -> int | None:
        """First step the policy's tool is more than ``divergence_m`` from every point of the expert's path."""
        off = np.flatnonzero(self.path_error > self.divergence_m)
        return int(self.policy.column("step")[off[0]]) if off.size else None

    def table(self) -> str:
        lines = [
            "| run | outcome | steps | peak pad normal (N) | fingers pressed on (peak N, pads and gripper summed, @ step) |",
            "|---|---|---|---|---|",
        ]
        for trace in (self.policy, self.expert):
            pads = np.maximum(trace.column("left_pad_normal"), trace.column("right_pad_normal"))
            contacts = (
                ", ".join(
                    f"{body} {force:.1f} @ {step}"
                    for body, (force, step) in sorted(
                        trace.peak_contacts().items(), key=lambda item: -item[1][0]
                    )
                )
                or "nothing"
            )
            peak = f"{pads.max():.1f}" if pads.size else "-"
            lines.append(f"| {trace.name} | {trace.outcome} | {len(trace.rows)} | {peak} | {contacts} |")
        error = self.path_error
        first = self.first_divergence_step
        lines.append("")
        for trace in (self.policy, self.expert):
            touch = trace.first_touch()
            if touch is not None:
                step, offset = touch
                lines.append(
                    f"{trace.name}: first pad touch (> {contact_threshold()} N) at step {step}, tool - object "
                    f"(x, y, z) = ({', '.join(f'{1000 * v:+.1f}' for v in offset)}) mm"
                )
        lines += [
            f"tool path error against the expert's path (nearest point, time-free): median "
            f"{1000 * np.median(error):.1f} mm, max {1000 * error.max():.1f} mm at step "
            f"{int(self.policy.column('step')[int(error.argmax())])}; "
            + (
                f"first more than {1000 * self.divergence_m:.0f} mm off at step {first}"
                if first is not None
                else f"never more than {1000 * self.divergence_m:.0f} mm off"
            ),
        ]
        return "\n".join(lines)


def write_csv(traces: list[Trace], path: str | Path) -> Path:
    """Every trace's rows under a ``run`` column, written atomically."""
    from lerobot_torl.data.io import atomic_write_text

    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow(["run", *TRACE_COLUMNS])
    for trace in traces:
        for row in trace.rows:
            writer.writerow([trace.name, *(f"{value:.6g}" for value in row)])
    return atomic_write_text(path, buffer.getvalue())


def read_csv(path: str | Path) -> dict[str, Trace]:
    """The traces ``write_csv`` wrote (also gzipped, ``.csv.gz``), by run name; outcomes are not in the file."""
    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    traces: dict[str, Trace] = {}
    with opener(path, "rt", newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        if header != ["run", *TRACE_COLUMNS]:
            raise ValueError(f"{path}: not a torl-eval trace (columns {header[:4]}...)")
        for run, *values in reader:
            traces.setdefault(run, Trace(run)).rows.append([float(v) for v in values])
    return traces


def trace_figure(report: TraceReport, path: str | Path, title: str) -> Path:
    """Tool path, gripper, pad forces and finger contacts over the trial, policy (solid) vs expert (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lerobot_torl.figures import save_figure

    fig, axes = plt.subplots(4, 1, figsize=(9, 11), sharex=True)
    # (panel, column, scale, colour, label) of every line drawn for both runs
    lines = [
        *((0, f"tcp_{axis}", 1.0, colour, axis) for axis, colour in zip("xyz", AXIS_COLOURS)),
        (1, "gripper_command", 1000.0, "tab:purple", "command"),
        (1, "gripper_opening", 1000.0, "tab:gray", "opening"),
        (2, "left_pad_normal", 1.0, "tab:orange", "left pad"),
        (2, "right_pad_normal", 1.0, "tab:cyan", "right pad"),
    ]
    for trace, style in ((report.policy, "-"), (report.expert, "--")):
        step = trace.column("step")
        for panel, column, scale, colour, label in lines:
            axes[panel].plot(
                step, scale * trace.column(column), style, color=colour, label=f"{trace.name} {label}"
            )
    step = report.expert.column("step")
    for axis, colour in zip("xyz", AXIS_COLOURS):  # the object's start is the same scene in both runs
        axes[0].plot(
            step, report.expert.column(f"object_{axis}"), ":", color=colour, alpha=0.6, label=f"object {axis}"
        )
    step = report.policy.column("step")
    for body in report.policy.peak_contacts():
        axes[3].plot(step, report.policy.column(f"fingers_on_{body}"), label=body)
    axes[3].plot(step, 1000 * report.path_error, "k:", label="path error (mm)")
    axes[0].set_ylabel("tool, object (dotted) (m)")
    axes[1].set_ylabel("gripper (mm)")
    axes[2].set_ylabel("pad normal (N)")
    axes[3].set_ylabel(f"{report.policy.name}: fingers on (N)")
    axes[3].set_xlabel("control step (20 Hz)")
    for ax in axes:
        ax.legend(fontsize=7, ncol=3, loc="upper left")
        ax.grid(alpha=0.3)
    axes[0].set_title(title)
    fig.tight_layout()
    return save_figure(fig, path)


def summary_table(reports: dict[int, TraceReport]) -> str:
    """One row per seed: how the policy's trial ended and where its tool was at the first pad touch."""

    def touch_cell(trace: Trace) -> str:
        touch = trace.first_touch()
        if touch is None:
            return "no touch"
        step, offset = touch
        return f"{step}: ({', '.join(f'{1000 * v:+.0f}' for v in offset)})"

    lines = [
        "| seed | policy | expert | first touch, policy: step: tool - object (x, y, z) mm | expert | "
        "path error median / max (mm) | policy's fingers pressed on (peak N) |",
        "|---|---|---|---|---|---|---|",
    ]
    for seed, report in reports.items():
        error = 1000 * report.path_error
        contacts = ", ".join(
            f"{body} {force:.0f}" for body, (force, _) in sorted(report.policy.peak_contacts().items())
        )
        lines.append(
            f"| {seed} | {report.policy.outcome} | {report.expert.outcome} | {touch_cell(report.policy)} | "
            f"{touch_cell(report.expert)} | {np.median(error):.0f} / {error.max():.0f} | {contacts or 'nothing'} |"
        )
    return "\n".join(lines)


def run_trace(
    policy_path: str,
    task: str,
    seeds: list[int],
    output_dir: str | Path,
    env_kwargs: dict[str, Any],
    device: str = "cpu",
    divergence_m: float = 0.01,
    progress: bool = True,
) -> tuple[dict[int, TraceReport], list[Path]]:
    """Trace ``seeds`` one after the other; per seed a CSV and a figure, and with several seeds a summary."""
    from tqdm import tqdm

    from lerobot_torl.data.io import atomic_write_text
    from lerobot_torl.envs import EPISODE_STEPS
    from lerobot_torl.envs.latchbox_env import LatchBoxEnv
    from lerobot_torl.envs.tasks import TASK_DESCRIPTIONS
    from lerobot_torl.eval.actors import LeRobotPolicyActor
    from lerobot_torl.eval.scripted import ScriptedExpertActor

    policy = LeRobotPolicyActor(policy_path, TASK_DESCRIPTIONS[task], device=device, name="policy")
    policy_env = LatchBoxEnv(task, **env_kwargs)  # what lerobot-eval gives the policy: no privileged state
    expert_env = LatchBoxEnv(task, obs_type="agent_pos", include_environment_state=True, **env_kwargs)
    expert = ScriptedExpertActor(task)
    out, reports, paths = Path(output_dir), {}, []
    try:
        for seed in tqdm(seeds, desc=f"trace {task}", unit="trial", disable=not progress or len(seeds) == 1):
            report = TraceReport(
                trace_trial(policy_env, policy, seed, EPISODE_STEPS[task], "policy"),
                trace_trial(expert_env, expert, seed, EPISODE_STEPS[task], "expert"),
                divergence_m,
            )
            stem = f"trace_{task}_{seed}"
            paths.append(write_csv([report.policy, report.expert], out / f"{stem}.csv"))
            paths.append(
                trace_figure(report, out / f"{stem}.png", f"{task}, seed {seed}: {Path(policy_path).name}")
            )
            reports[seed] = report
    finally:
        policy_env.close()
        expert_env.close()
    if len(seeds) > 1:
        paths.append(atomic_write_text(out / f"trace_{task}_summary.md", summary_table(reports) + "\n"))
    return reports, paths
