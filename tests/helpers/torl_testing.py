"""Test helpers shared by every test folder: real LeRobot v3 datasets in the project schema with values a
test can predict, and a digest to prove an input was not touched."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lerobot_torl.data import schema


def data_file(root: Path) -> Path:
    """The (first) parquet data file of a dataset."""
    return sorted((root / "data").rglob("*.parquet"))[0]


def edit_column(root: Path, column: str, edit) -> None:
    """Replace one parquet column with ``edit(numpy values)``, keeping the file's HF schema metadata."""
    path = data_file(root)
    table = pq.read_table(path)
    field = table.schema.field(column)
    values = table.column(column).combine_chunks()
    if pa.types.is_fixed_size_list(field.type):
        flat = (
            values.flatten().to_numpy(zero_copy_only=False).reshape(len(values), field.type.list_size).copy()
        )
        new = pa.FixedSizeListArray.from_arrays(
            pa.array(edit(flat).reshape(-1), type=field.type.value_type), field.type.list_size
        )
    else:
        new = pa.array(edit(values.to_numpy(zero_copy_only=False).copy()), type=field.type)
    table = table.set_column(table.schema.get_field_index(column), field, new)
    pq.write_table(table, path)


def expected_wrench(episode: int, frame: int) -> np.ndarray:
    """Wrench of a synthetic frame: distinct per channel, episode and frame, within physical bounds."""
    channel = np.arange(schema.WRENCH_DIM, dtype=np.float32)
    return (0.5 * channel + 0.1 * frame + 10.0 * episode).astype(np.float32) * np.where(
        channel % 6 < 3, 1.0, 0.01
    ).astype(np.float32)


def expected_state(episode: int, frame: int) -> np.ndarray:
    return (np.arange(schema.STATE_DIM, dtype=np.float32) * 0.01 + 0.001 * frame + 0.1 * episode).astype(
        np.float32
    )


def expected_action(episode: int, frame: int) -> np.ndarray:
    return expected_state(episode, frame + 1)


def expected_stage(frame: int, length: int) -> int:
    return 0 if frame < length // 2 else 2  # base, then latch_lock


def expected_human(frame: int, length: int) -> bool:
    return length // 2 + 3 <= frame < length // 2 + 8


def expected_image(camera_index: int, episode: int, frame: int, shape) -> np.ndarray:
    image = np.zeros(shape, dtype=np.uint8)
    image[..., camera_index % 3] = (40 * episode + 3 * frame) % 256
    image[: shape[0] // 2, :, (camera_index + 1) % 3] = 200
    return image


def write_synthetic_dataset(
    root: Path,
    episodes: int = 2,
    length: int = 30,
    fps: int = schema.FPS,
    cameras: tuple[str, ...] = schema.CAMERAS,
    image_shape=(16, 20, 3),
    use_videos: bool = False,
    include_taxels: bool = False,
    repo_id: str = "local/synthetic",
) -> Path:
    from lerobot_torl.data.io import DatasetWriter

    options = schema.SchemaOptions(
        cameras=cameras,
        image_shape=image_shape,
        use_videos=use_videos,
        include_taxels=include_taxels,
        fps=fps,
    )
    with DatasetWriter(root, repo_id, options) as writer:
        for ep in range(episodes):
            for f in range(length):
                taxels = None
                if include_taxels:
                    taxels = {
                        pad: np.full(schema.TAXEL_SHAPE, 0.01 * f + i, np.float32)
                        for i, pad in enumerate(schema.PADS)
                    }
                writer.add_frame(
                    schema.Frame(
                        state=expected_state(ep, f),
                        wrench=expected_wrench(ep, f),
                        action=expected_action(ep, f),
                        images={c: expected_image(i, ep, f, image_shape) for i, c in enumerate(cameras)},
                        taxels=taxels,
                        is_intervention=expected_human(f, length),
                        stage=expected_stage(f, length),
                        reward=1.0 if f == length - 1 else 0.0,
                        done=f == length - 1,
                    ),
                    task="flip the latch and press it locked",
                )
            writer.save_episode()
    return root


def tree_digest(root: Path) -> str:
    """Hash of every file's path and bytes under ``root``: equal digests = untouched input."""
    h = hashlib.sha256()
    for path in sorted(p for p in Path(root).rglob("*") if p.is_file()):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def wait_until(predicate, timeout_s: float = 3.0) -> bool:
    """Poll ``predicate`` every 5 ms until it holds or ``timeout_s`` passes (for background threads)."""
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return bool(predicate())
