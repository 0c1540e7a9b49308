"""``torl-deploy``: assemble the deployable ``torl`` policy from its trained parts.

    torl-deploy --reference outputs/train/ref/checkpoints/last/pretrained_model \\
        --token-encoder outputs/token_encoder --estimator outputs/stage_estimator \\
        --refiner latch_lock=outputs/latch_torl --out outputs/torl_policy

Writes a LeRobot policy directory (``config.json``, ``model.safetensors``, processors) that references
the parts by absolute path; run it with ``lerobot-eval --policy.path=outputs/torl_policy`` or
``torl-eval protocol --policy.path=outputs/torl_policy``. A refiner may be given as a ``torl-online``
output directory (its newest checkpoint is used) or as one checkpoint directory.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def newest_checkpoint(path: Path) -> Path:
    """``path`` itself if it is a learner checkpoint, else the newest one under ``path/checkpoints``."""
    if (path / "checkpoints").is_dir():
        candidates = sorted(p for p in (path / "checkpoints").iterdir() if p.is_dir() and p.name.isdigit())
        if not candidates:
            raise FileNotFoundError(f"{path}/checkpoints has no learner checkpoint yet")
        return candidates[-1]
    return path


def _existing(path: str, flag: str) -> Path:
    resolved = Path(path).expanduser().resolve()
    if not resolved.exists():
        raise SystemExit(f"{flag} {path}: no such file or directory")
    return resolved


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="torl-deploy", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--reference", required=True, help="torl_reference checkpoint (…/pretrained_model)")
    parser.add_argument("--token-encoder", default=None, help="frozen z_vla token encoder directory")
    parser.add_argument("--estimator", default=None, help="stage estimator directory (torl-stage train); omit for --fixed-route")
    parser.add_argument("--refiner", action="append", default=[], metavar="STAGE=PATH", help="refiner per stage (repeatable)")
    parser.add_argument("--fixed-route", default="base", help="route of every chunk when there is no estimator (default: base)")
    parser.add_argument("--task-description", default="", help="instruction given to the reference when the observation has none")
    parser.add_argument("--chunk-steps", type=int, default=10, help="K executed steps per reference query (default: 10)")
    parser.add_argument("--out", required=True, help="policy directory to write")
    args = parser.parse_args(argv)

    import lerobot_policy_torl  # noqa: F401 - registers the torl policy type
    from lerobot_torl.rl.deploy.configuration_torl import TorlConfig
    from lerobot_torl.rl.deploy.modeling_torl import save_torl_policy

    refiners = {}
    for item in args.refiner:
        stage, sep, path = item.partition("=")
        if not sep or not stage or not path:
            raise SystemExit(f"--refiner {item!r}: expected STAGE=PATH, e.g. latch_lock=outputs/latch_torl")
        refiners[stage] = str(newest_checkpoint(_existing(path, "--refiner")))
    config = TorlConfig(
        reference_path=str(_existing(args.reference, "--reference")),
        token_encoder_path=str(_existing(args.token_encoder, "--token-encoder")) if args.token_encoder else None,
        estimator_path=str(_existing(args.estimator, "--estimator")) if args.estimator else None,
        refiners=refiners,
        fixed_route=args.fixed_route,
        task_description=args.task_description,
        chunk_steps=args.chunk_steps,
    )
    from lerobot_torl.data.io import staged_output

    with staged_output(args.out, overwrite=True) as staging:  # a failed write never replaces a good policy
        save_torl_policy(staging, config)
    out = Path(args.out).resolve()
    print(f"wrote torl policy to {out} (refiners: {', '.join(refiners) or 'none'}; "
          f"routing: {'stage estimator' if config.estimator_path else f'fixed route {config.fixed_route}'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
