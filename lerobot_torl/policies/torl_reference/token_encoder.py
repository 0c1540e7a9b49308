"""The compact VLA token z_vla (paper App. A.3, docs/reference.md "Interface for Stage II"), RLT-style, trained after the reference model and frozen after.

A learned special token is appended to the frozen reference model's final prefix hidden states P_t; a small
transformer encoder runs over [P_t; special] and its output at the special position, projected back to d_vl,
is z_vla (2048-d for pi0.5). A small decoder reconstructs the stop-gradient P_t from z_vla alone (learned
position queries + z_vla -> MLP); the masked reconstruction MSE is the training loss.

Files (``save``/``load``): ``token_encoder.safetensors`` + ``token_encoder.json`` in one directory, written to
a temp dir and renamed into place.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

WEIGHTS_FILE = "token_encoder.safetensors"
CONFIG_FILE = "token_encoder.json"


@dataclass
class TokenEncoderConfig:
    d_vl: int  # width of P_t and of z_vla
    max_len: int  # prefix length N (cameras * image tokens + tokenizer_max_length)
    d_model: int = 256
    num_layers: int = 2
    num_heads: int = 4
    decoder_hidden: int = 512


class VLATokenEncoder(nn.Module):
    def __init__(self, config: TokenEncoderConfig):
        super().__init__()
        self.config = config
        c = config
        self.in_proj = nn.Linear(c.d_vl, c.d_model)
        self.special_token = nn.Parameter(torch.randn(c.d_model) * 0.02)
        self.positions = nn.Parameter(torch.randn(c.max_len + 1, c.d_model) * 0.02)
        layer = nn.TransformerEncoderLayer(
            c.d_model, c.num_heads, 4 * c.d_model, dropout=0.0, batch_first=True, norm_first=True
        )
        self.encoder = nn.TransformerEncoder(layer, c.num_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(c.d_model)
        self.out_proj = nn.Linear(c.d_model, c.d_vl)
        # Decoder (training only): P_hat[i] = MLP(z_vla + q_i), q_i learned position queries.
        self.decoder_queries = nn.Parameter(torch.randn(c.max_len, c.d_vl) * 0.02)
        self.decoder = nn.Sequential(
            nn.LayerNorm(c.d_vl),
            nn.Linear(c.d_vl, c.decoder_hidden),
            nn.GELU(),
            nn.Linear(c.decoder_hidden, c.d_vl),
        )

    def encode(self, prefix: Tensor, valid: Tensor) -> Tensor:
        """z_vla (B, d_vl) from final prefix hidden states (B, N, d_vl) and their valid mask (B, N)."""
        bsize, length, _ = prefix.shape
        if length != self.config.max_len:
            raise ValueError(
                f"prefix length {length} != token encoder max_len {self.config.max_len} (trained for "
                "another camera count or tokenizer_max_length)"
            )
        tokens = torch.cat([self.in_proj(prefix.float()), self.special_token.expand(bsize, 1, -1)], dim=1)
        tokens = tokens + self.positions.unsqueeze(0)
        keep = torch.cat([valid, torch.ones_like(valid[:, :1])], dim=1)
        encoded = self.encoder(tokens, src_key_padding_mask=~keep)
        return self.out_proj(self.norm(encoded[:, -1]))

    def reconstruction_loss(self, prefix: Tensor, valid: Tensor) -> Tensor:
        """Masked MSE between the decoded and the (stop-gradient) prefix hidden states."""
        target = prefix.detach().float()
        z_vla = self.encode(target, valid)
        recon = self.decoder(z_vla.unsqueeze(1) + self.decoder_queries.unsqueeze(0))
        weights = valid.to(recon.dtype).unsqueeze(-1)
        return (((recon - target) ** 2) * weights).sum() / (weights.sum() * target.shape[-1]).clamp(min=1.0)

    def freeze(self) -> "VLATokenEncoder":
        self.eval()
        for p in self.parameters():
            p.requires_grad_(False)
        return self

    def save(self, directory: str | Path) -> Path:
        from safetensors.torch import save_file

        from lerobot_torl.data.io import staged_output

        directory = Path(directory)
        with staged_output(directory, overwrite=True) as staging:
            staging.mkdir()
            save_file(
                {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()},
                str(staging / WEIGHTS_FILE),
            )
            (staging / CONFIG_FILE).write_text(json.dumps(asdict(self.config), indent=2) + "\n")
        return directory

    @classmethod
    def load(cls, directory: str | Path, device: str | torch.device = "cpu") -> "VLATokenEncoder":
        """Load a trained encoder, frozen (Stage II never updates it)."""
        from safetensors.torch import load_file

        directory = Path(directory)
        for name in (CONFIG_FILE, WEIGHTS_FILE):
            if not (directory / name).is_file():
                raise FileNotFoundError(f"token encoder directory {directory} has no {name}")
        encoder = cls(TokenEncoderConfig(**json.loads((directory / CONFIG_FILE).read_text())))
        encoder.load_state_dict(load_file(str(directory / WEIGHTS_FILE)), strict=True)
        return encoder.to(device).freeze()
