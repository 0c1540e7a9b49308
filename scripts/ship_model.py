"""Copy a trained `pretrained_model` into models/ as a shipped checkpoint (maintainers' tool).

    python scripts/ship_model.py --policy.path=outputs/x/checkpoints/006000/pretrained_model \
        --output_dir=models/latchbox/latch_torl --set n_action_steps=50 --set inference_noise_scale=0.0

What changes on the way: the execution settings given with ``--set`` are written into config.json (so a plain
``lerobot-eval --policy.path=...`` runs the checkpoint as scored), and train_config.json loses what only held on
the training machine (the dataset's absolute root, the output directory), keeping the recipe. Weights and
processor files are copied byte for byte. The model card (README.md) is written by hand beside them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
from pathlib import Path

COPIED = ("config.json", "model.safetensors", "train_config.json")
MACHINE_SPECIFIC = (("dataset", "root"), ("output_dir",))


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def ship(source: Path, target: Path, overrides: dict) -> Path:
    config_path = source / "config.json"
    if not config_path.is_file():
        raise SystemExit(f"--policy.path={source}: no config.json (expected a pretrained_model directory)")
    config = json.loads(config_path.read_text())
    import lerobot.policies  # noqa: F401 - the plugin's policy configs register with LeRobot's policies package
    from lerobot.configs.policies import PreTrainedConfig

    import lerobot_policy_torl  # noqa: F401
    from lerobot_torl.data.io import staged_output

    fields = {f.name for f in dataclasses.fields(PreTrainedConfig.get_choice_class(config["type"]))}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise SystemExit(
            f"--set {unknown}: not fields of policy type {config['type']!r} (fields: {sorted(fields)})"
        )
    config.update(overrides)
    with staged_output(target, overwrite=True) as staging:
        staging.mkdir(parents=True)
        for path in source.iterdir():
            if path.name in COPIED or path.name.startswith("policy_"):
                shutil.copy2(path, staging / path.name)
        (staging / "config.json").write_text(json.dumps(config, indent=4) + "\n")
        train_config_path = staging / "train_config.json"
        if train_config_path.is_file():
            train_config = json.loads(train_config_path.read_text())
            for keys in MACHINE_SPECIFIC:
                node = train_config
                for key in keys[:-1]:
                    node = node.get(key, {})
                if keys[-1] in node:
                    node[keys[-1]] = None
            train_config["policy"] = config
            train_config_path.write_text(json.dumps(train_config, indent=4) + "\n")
        card = target / "README.md"
        if card.is_file():
            shutil.copy2(card, staging / "README.md")
        PreTrainedConfig.from_pretrained(staging)  # the edited config must still load and pass its checks
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy.path", dest="policy_path", required=True, type=Path)
    parser.add_argument("--output_dir", required=True, type=Path)
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="config.json field to set (JSON value), e.g. n_action_steps=50",
    )
    args = parser.parse_args(argv)
    overrides = {}
    for item in args.set:
        if "=" not in item:
            parser.error(f"--set {item!r}: expected FIELD=VALUE")
        key, value = item.split("=", 1)
        overrides[key] = _parse_value(value)
    print(ship(args.policy_path, args.output_dir, overrides))
    return 0


if __name__ == "__main__":
    sys.exit(main())
