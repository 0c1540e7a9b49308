"""Draws docs/images/reference_architecture.png (the torl_reference data flow). Run: python docs/images/reference_architecture.py"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

LERO, OURS, DATA = "#dbe9f6", "#fde2c8", "#e8e8e8"
BOXES = {
    # name: (x, y, w, h, text, colour)
    "imgs": (0.2, 7.6, 2.6, 0.9, "3 cameras\n(global, fisheye, wrist)", DATA),
    "prompt": (3.1, 7.6, 3.0, 0.9, "prompt: task + state bins\n(pi0.5 tokenizer step)", DATA),
    "wrench": (9.4, 7.6, 3.4, 0.9, "wrench history J=10 x 12\ncurrent-centred / std", DATA),
    "vlm": (
        0.6,
        5.7,
        5.4,
        1.1,
        "PaliGemma VLM (SigLIP + Gemma 2B)\nembed_prefix -> prefix hidden states P_t  (N_p x d_vl)",
        LERO,
    ),
    "enc": (9.4, 5.9, 3.4, 0.8, "history MLP encoder -> z_tac (1 x d_vl)", OURS),
    "fuse": (
        6.6,
        4.5,
        4.4,
        0.9,
        "late fusion: pre-norm self-attention\nover [P_t ; z_tac] (prefix pad mask) -> H_t",
        OURS,
    ),
    "moe": (6.6, 3.3, 4.4, 0.8, "soft MoE, M=4: F_t = sum_m rho_m E_m(H_t)", OURS),
    "pi": (6.6, 2.1, 4.4, 0.8, "Pi_tac: H=50 learned queries x-attend F_t -> d_ae", OURS),
    "bypass": (11.3, 2.1, 2.6, 1.3, "bypass P^H_tac(z_tac)\n+ horizon embeddings\nx alpha (init 0)", OURS),
    "g": (8.3, 0.9, 3.6, 0.7, "guidance G_t (H x d_ae)", OURS),
    "noisy": (
        0.2,
        3.6,
        3.0,
        1.0,
        "noisy joint variable x_s\n[delta action 7 | wrench residual 12]\nin pi0.5's 32-dim slot",
        DATA,
    ),
    "expert": (
        0.4,
        1.9,
        5.2,
        1.1,
        "Gemma-300M action expert, adaRMS(time)\njoint attention on prefix KV cache -> S",
        LERO,
    ),
    "head": (
        0.9,
        0.3,
        4.4,
        1.0,
        "joint head action_out_proj(S + G_t)\n-> velocity [u_a | u_w]; Euler 10 steps",
        LERO,
    ),
    "out": (
        5.9,
        -0.9,
        6.6,
        0.8,
        "A_ref (H x 7, absolute out) + W_hat (H x 12, residual -> + w_t)\nloss: MSE_a + 0.3 MSE_w (padded steps masked)",
        DATA,
    ),
}
ARROWS = [
    ("imgs", "vlm"),
    ("prompt", "vlm"),
    ("wrench", "enc"),
    ("vlm", "fuse"),
    ("enc", "fuse"),
    ("fuse", "moe"),
    ("moe", "pi"),
    ("enc", "bypass"),
    ("pi", "g"),
    ("bypass", "g"),
    ("vlm", "expert"),
    ("noisy", "expert"),
    ("expert", "head"),
    ("g", "head"),
    ("head", "out"),
]


def centre(name, side):
    x, y, w, h, *_ = BOXES[name]
    return {
        "top": (x + w / 2, y + h),
        "bottom": (x + w / 2, y),
        "left": (x, y + h / 2),
        "right": (x + w, y + h / 2),
    }[side]


OUT = Path(__file__).with_name("reference_architecture.png")


def main(out: Path = OUT):
    fig, ax = plt.subplots(figsize=(14, 10))
    for x, y, w, h, text, colour in BOXES.values():
        ax.add_patch(FancyBboxPatch((x, y), w, h, boxstyle="round,pad=0.05", fc=colour, ec="#333333", lw=1.2))
        ax.text(x + w / 2, y + h / 2, text, ha="center", va="center", fontsize=9.5)
    for a, b in ARROWS:
        ax_, ay, aw, ah, *_ = BOXES[a]
        bx, by, bw, bh, *_ = BOXES[b]
        if ay >= by + bh:
            start, end = centre(a, "bottom"), centre(b, "top")
        elif ax_ + aw <= bx:
            start, end = centre(a, "right"), centre(b, "left")
        else:
            start, end = centre(a, "left"), centre(b, "right")
        ax.add_patch(
            FancyArrowPatch(
                start,
                end,
                arrowstyle="-|>",
                mutation_scale=14,
                lw=1.2,
                color="#444444",
                connectionstyle="arc3,rad=0.0",
            )
        )
    ax.text(0.2, 9.0, "torl_reference (TORL-VLA Stage I) on LeRobot pi0.5", fontsize=14, weight="bold")
    ax.text(
        7.0,
        9.05,
        "blue: LeRobot pi05 (reused unchanged)   orange: wrench modules (ours)   grey: data",
        fontsize=9.5,
    )
    ax.set_xlim(0, 14.2)
    ax.set_ylim(-1.2, 9.5)
    ax.axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
