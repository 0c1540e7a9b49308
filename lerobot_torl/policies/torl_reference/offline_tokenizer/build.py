"""Rebuild the small offline tokenizer shipped with the package (``torl_offline``).

The PaliGemma tokenizer is gated on the Hub; tests, the sim twin and CPU training use this one instead,
chosen explicitly with ``--policy.tokenizer=torl_offline``. It is a byte-level BPE trained on the pi0.5
prompt format ("Task: ..., State: <bins>;\\nAction: ") with every state bin 0..255 and the project's task
vocabulary, so a prompt costs about one token per word or bin. Byte-level means any text still encodes.

    python -m lerobot_torl.policies.torl_reference.offline_tokenizer.build
"""

from __future__ import annotations

import json
import random
from pathlib import Path

HERE = Path(__file__).resolve().parent
VOCAB_SIZE = 1024
SPECIAL_TOKENS = ["<pad>", "<eos>", "<bos>", "<unk>"]
WORDS = [
    "pick",
    "up",
    "the",
    "coffee",
    "cup",
    "and",
    "insert",
    "it",
    "into",
    "the",
    "holder",
    "flip",
    "the",
    "latch",
    "and",
    "press",
    "it",
    "into",
    "the",
    "locked",
    "state",
    "grasp",
    "the",
    "egg",
    "transfer",
    "it",
    "to",
    "the",
    "egg",
    "holder",
    "and",
    "place",
    "it",
    "gently",
    "release",
    "open",
    "close",
    "gripper",
    "move",
    "to",
    "left",
    "right",
    "top",
    "bottom",
    "front",
    "back",
    "red",
    "blue",
    "green",
    "white",
    "black",
    "cube",
    "block",
    "box",
    "drawer",
    "door",
    "lever",
    "push",
    "pull",
    "lift",
    "put",
    "place",
    "on",
    "in",
    "onto",
    "from",
    "with",
    "a",
    "an",
    "of",
    "to",
    "task",
    "state",
    "action",
    "insert",
    "lock",
    "latch",
    "egg",
    "cup",
    "full",
    "base",
    "stage",
    "contact",
    "slowly",
    "carefully",
    "then",
    "next",
    "first",
    "second",
    "finally",
]


def _corpus(n_prompts: int = 4000, seed: int = 0) -> list[str]:
    rng = random.Random(seed)
    lines = [" ".join(str(b) for b in range(256))] * 4
    for _ in range(n_prompts):
        task = " ".join(rng.choice(WORDS) for _ in range(rng.randint(3, 12)))
        bins = " ".join(str(rng.randint(0, 255)) for _ in range(rng.choice((7, 8, 13, 32))))
        lines.append(f"Task: {task}, State: {bins};\nAction: ")
    return lines


def build(out_dir: Path = HERE) -> Path:
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers

    tokenizer = Tokenizer(models.BPE(unk_token="<unk>"))
    tokenizer.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tokenizer.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=VOCAB_SIZE,
        special_tokens=SPECIAL_TOKENS,
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tokenizer.train_from_iterator(_corpus(), trainer=trainer)
    tokenizer.save(str(out_dir / "tokenizer.json"))
    (out_dir / "tokenizer_config.json").write_text(
        json.dumps(
            {
                "tokenizer_class": "PreTrainedTokenizerFast",
                "pad_token": "<pad>",
                "eos_token": "<eos>",
                "bos_token": "<bos>",
                "unk_token": "<unk>",
                "model_max_length": 512,
                "padding_side": "right",
            },
            indent=2,
        )
        + "\n"
    )
    return out_dir


if __name__ == "__main__":
    print(f"wrote {build()}")
