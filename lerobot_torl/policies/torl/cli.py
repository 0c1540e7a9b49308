"""``torl-deploy``: assemble the deployable ``torl`` policy from its trained parts.

    torl-deploy --reference_path=outputs/train/ref/checkpoints/last/pretrained_model \\
        --token_encoder_path=outputs/token_encoder --estimator_path=outputs/stage_estimator \\
        --refiners='{"latch_lock": "outputs/latch_torl"}' --output_dir=outputs/torl_policy

Writes a LeRobot policy directory (``config.json``, ``model.safetensors``, processors) that references
the parts by absolute path; run it with ``lerobot-eval --policy.path=outputs/torl_policy`` or
``torl-eval protocol --policy.path=outputs/torl_policy``. A refiner may be given as a ``torl-online``
output directory (its newest checkpoint is used) or as one checkpoint directory. Settings may also come
from a YAML file (``--config_path=deploy.yaml``, draccus). ``--bundle=true`` writes a policy to ship: its parts
copied into ``<output_dir>/parts/`` and every path relative to ``output_dir`` (docs/online.md, Deploying).
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

from lerobot_torl.config_errors import ConfigError, check_range, parse_or_exit


def newest_checkpoint(path: Path) -> Path:
    """``path`` itself if it is a learner checkpoint, else the newest one under ``path/checkpoints``."""
    if (path / "checkpoints").is_dir():
        candidates = sorted(p for p in (path / "checkpoints").iterdir() if p.is_dir() and p.name.isdigit())
        if not candidates:
            raise FileNotFoundError(f"{path}/checkpoints has no learner checkpoint yet")
        return candidates[-1]
    return path


def _existing(path: str, flag: str) -> str:
    resolved = Path(path).expanduser().resolve()
    if not resolved.exists():
        raise ConfigError(f"{flag}={path}: no such file or directory")
    return str(resolved)


@dataclass
class TorlDeployConfig:
    # torl_reference checkpoint (…/pretrained_model)
    reference_path: str = ""
    # policy directory to write (replaced atomically: a failed write never replaces a good policy)
    output_dir: str = ""
    # frozen z_vla token encoder directory (torl-token-encoder train)
    token_encoder_path: str | None = None
    # stage estimator directory (torl-stage train); None: every chunk takes fixed_route
    estimator_path: str | None = None
    # stage -> refiner: a torl-online output directory (its newest checkpoint) or one learner checkpoint
    refiners: dict[str, str] = field(default_factory=dict)
    # route of every chunk when there is no estimator
    fixed_route: str = "base"
    # instruction given to the reference when the observation has none
    task_description: str = ""
    # K executed steps per reference query
    chunk_steps: int = 10
    # steps of one reference chunk the base route executes (a multiple of chunk_steps; None = chunk_steps, the
    # paper): give the torl-online run's --base_chunk_steps, so the refiner is deployed as it was trained
    base_chunk_steps: int | None = None
    # true: a self-contained policy to ship (models/, the Hub): the token encoder, estimator and refiner checkpoints
    # are copied into <output_dir>/parts/ and every path is written relative to output_dir (the reference, which
    # can be GBs, stays where it is, named relative to output_dir; refiners without their optimiser state); false:
    # the parts are named by absolute path
    bundle: bool = False

    def __post_init__(self) -> None:
        if not self.reference_path:
            raise ConfigError(
                "--reference_path is required (a torl_reference checkpoint, …/pretrained_model)"
            )
        if not self.output_dir:
            raise ConfigError("--output_dir is required (the policy directory to write)")
        self.reference_path = _existing(self.reference_path, "--reference_path")
        if self.token_encoder_path:
            self.token_encoder_path = _existing(self.token_encoder_path, "--token_encoder_path")
        if self.estimator_path:
            self.estimator_path = _existing(self.estimator_path, "--estimator_path")
        for stage, path in self.refiners.items():
            if not stage or not path:
                raise ConfigError(
                    f"--refiners: {stage!r}: {path!r}; expected stage: path, "
                    'e.g. \'{"latch_lock": "outputs/latch_torl"}\''
                )
            self.refiners[stage] = str(newest_checkpoint(Path(_existing(path, f"--refiners.{stage}"))))
        check_range("--chunk_steps", self.chunk_steps, low=1)


def run(cfg: TorlDeployConfig) -> Path:
    import lerobot_policy_torl  # noqa: F401 - registers the torl policy type
    from lerobot_torl.data.io import staged_output
    from lerobot_torl.policies.torl.configuration_torl import TorlConfig
    from lerobot_torl.policies.torl.modeling_torl import save_torl_policy

    out = Path(cfg.output_dir).expanduser().resolve()
    if out in Path(cfg.reference_path).parents or out == Path(cfg.reference_path):
        raise ConfigError(
            f"--reference_path={cfg.reference_path} is inside --output_dir={out}, which is replaced"
        )
    parts = {
        "token_encoder_path": cfg.token_encoder_path,
        "estimator_path": cfg.estimator_path,
        **{f"refiners/{stage}": path for stage, path in cfg.refiners.items()},
    }
    bundled = {key: f"parts/{key.removesuffix('_path')}" for key, path in parts.items() if path}
    config = TorlConfig(
        reference_path=os.path.relpath(cfg.reference_path, out) if cfg.bundle else cfg.reference_path,
        token_encoder_path=bundled.get("token_encoder_path") if cfg.bundle else cfg.token_encoder_path,
        estimator_path=bundled.get("estimator_path") if cfg.bundle else cfg.estimator_path,
        refiners={s: bundled[f"refiners/{s}"] for s in cfg.refiners} if cfg.bundle else dict(cfg.refiners),
        fixed_route=cfg.fixed_route,
        task_description=cfg.task_description,
        chunk_steps=cfg.chunk_steps,
        base_chunk_steps=cfg.base_chunk_steps,
    )
    with staged_output(out, overwrite=True) as staging:
        if cfg.bundle:
            for key, target in bundled.items():
                # a refiner's optimiser state is for resuming training, not for running the policy
                shutil.copytree(
                    parts[key], staging / target, ignore=shutil.ignore_patterns("optimizer.safetensors")
                )
        # built from where the parts are now (the staging copy), saved naming them as the final directory sees them
        located = dataclasses.replace(config.with_parts_resolved(staging), reference_path=cfg.reference_path)
        save_torl_policy(staging, config, located=located)
    print(
        f"wrote torl policy to {out} (refiners: {', '.join(cfg.refiners) or 'none'}; "
        f"routing: {'stage estimator' if config.estimator_path else f'fixed route {config.fixed_route}'})"
    )
    return out


def main(argv: list[str] | None = None) -> int:
    # A bad flag is one "error:" line and exit 2, before anything is written (config_errors.ConfigError).
    run(parse_or_exit(TorlDeployConfig, args=argv, prog="torl-deploy"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
