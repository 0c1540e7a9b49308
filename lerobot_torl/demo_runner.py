"""A small pipeline runner for the end-to-end demo: named stages of shell commands, a progress line with
elapsed time and ETA, one log file per stage, and the exact commands kept for the report.

Each stage is a list of argv lists run with ``subprocess`` (never through a shell), so the report can
print them verbatim and a user can copy any of them to rerun one step.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_torl.data.io import atomic_write_text


@dataclass
class Stage:
    name: str
    commands: list[list[str]]
    estimate_s: float  # rough expected duration on the 2-core reference machine, for the ETA
    wall_s: float | None = None
    status: str = "pending"  # pending | ok | failed | skipped
    log: Path | None = None


@dataclass
class Pipeline:
    out_dir: Path
    env: dict[str, str] = field(default_factory=dict)
    stages: list[Stage] = field(default_factory=list)

    def add(self, name: str, commands: list[list[str]], estimate_s: float) -> Stage:
        stage = Stage(name, [[str(a) for a in c] for c in commands], estimate_s)
        self.stages.append(stage)
        return stage

    def _eta(self, index: int) -> float:
        done = [s for s in self.stages[:index] if s.wall_s is not None]
        scale = (sum(s.wall_s for s in done) / max(sum(s.estimate_s for s in done), 1e-6)) if done else 1.0
        return sum(s.estimate_s for s in self.stages[index:]) * scale

    def run(self) -> bool:
        logs = self.out_dir / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        env = {**os.environ, **self.env}
        start = time.perf_counter()
        total = len(self.stages)
        for i, stage in enumerate(self.stages):
            eta = self._eta(i)
            elapsed = time.perf_counter() - start
            print(
                f"[{i + 1}/{total}] {stage.name}  (elapsed {fmt_duration(elapsed)}, ETA {fmt_duration(eta)} remaining)",
                flush=True,
            )
            stage.log = logs / f"{i + 1:02d}_{stage.name.replace(' ', '_').replace('/', '_')}.log"
            t0 = time.perf_counter()
            with stage.log.open("w") as log:
                for command in stage.commands:
                    log.write(f"$ {shlex.join(command)}\n")
                    log.flush()
                    proc = subprocess.run(
                        command, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=self.out_dir.parent
                    )
                    if proc.returncode != 0:
                        stage.status = "failed"
                        stage.wall_s = time.perf_counter() - t0
                        print(
                            f"    FAILED (exit {proc.returncode}) after {fmt_duration(stage.wall_s)}: {shlex.join(command)}",
                            flush=True,
                        )
                        print(f"    last lines of {stage.log}:", flush=True)
                        for line in stage.log.read_text().splitlines()[-25:]:
                            print(f"      {line}", flush=True)
                        self.save_state()
                        return False
            stage.wall_s = time.perf_counter() - t0
            stage.status = "ok"
            self.save_state()
            print(f"    done in {fmt_duration(stage.wall_s)}", flush=True)
        print(f"all {total} stages done in {fmt_duration(time.perf_counter() - start)}", flush=True)
        return True

    def save_state(self) -> None:
        """Stage names, commands, status and wall times as ``<out>/pipeline.json`` (read by the report)."""
        state = [
            {
                "name": s.name,
                "commands": s.commands,
                "status": s.status,
                "wall_s": s.wall_s,
                "log": str(s.log) if s.log else None,
            }
            for s in self.stages
        ]
        atomic_write_text(self.out_dir / "pipeline.json", json.dumps(state, indent=2))


def python_cli(module_or_script: str, *args) -> list[str]:
    """A console script of this environment (``.venv/bin/<name>``), falling back to ``python -m``."""
    exe = Path(sys.executable).parent / module_or_script
    if exe.exists():
        return [str(exe), *map(str, args)]
    return [sys.executable, "-m", module_or_script, *map(str, args)]


def commands_markdown(state: list[dict]) -> str:
    """The exact commands of every stage (from ``pipeline.json``), ready to copy."""
    lines = []
    for i, stage in enumerate(state):
        wall = fmt_duration(stage["wall_s"]) if stage["wall_s"] is not None else "—"
        lines += [f"**{i + 1}. {stage['name']}** ({stage['status']}, {wall})", "", "```bash"]
        lines += [shlex.join(c) for c in stage["commands"]]
        lines += ["```", ""]
    return "\n".join(lines)


def fmt_duration(seconds: float) -> str:
    seconds = max(0.0, float(seconds))
    return f"{int(seconds // 60)}:{int(seconds % 60):02d}"
