"""Saving matplotlib figures the way every writer in the project saves files: temp path, then rename."""

from __future__ import annotations

from pathlib import Path


def save_figure(fig, path: str | Path, dpi: int = 100) -> Path:
    """Write ``fig`` to ``path`` (PNG) atomically and close it; parent folders are created."""
    import matplotlib.pyplot as plt

    from lerobot_torl.data.io import atomic_path

    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
    finally:
        plt.close(fig)
    return path
