"""``torl-dataset from-state``: convert a stock ``lerobot-record`` dataset into the project schema.

Stock LeRobot concatenates every float a robot reports into ``observation.state`` (by name, in order),
so a ``piper_pika`` recording holds the joints, the gripper *and* the 12 wrench floats there. This
splits them into ``observation.state`` (7) and ``observation.wrench`` (12), adds the control-source,
stage, reward and done columns the schema needs, and writes a new dataset; the input is never touched.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dataset_tools.rewrite import column_numpy, rewrite_dataset, set_column, vector_array
from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetError, read_info

# Columns stock recorders use for the control source, in order of preference.
INTERVENTION_SOURCES = (schema.IS_INTERVENTION, "intervention", "complementary_info.intervention")


def converted_features(src_features: dict, stage_labels: tuple[str, ...]) -> dict:
    cameras = []
    for key in src_features:
        if key.startswith(schema.IMAGE_PREFIX):
            camera = key.removeprefix(schema.IMAGE_PREFIX)
            if camera not in schema.CAMERAS:
                raise DatasetError(
                    f"column {key}: camera '{camera}' is not a schema camera {list(schema.CAMERAS)}; "
                    "record with cameras named global/fisheye/wrist"
                )
            cameras.append(camera)
    image_shapes = {tuple(src_features[schema.image_key(c)]["shape"]) for c in cameras}
    if len(image_shapes) > 1:
        raise DatasetError(
            f"cameras have different image shapes {sorted(image_shapes)}; the schema expects one"
        )
    options = schema.SchemaOptions(
        cameras=tuple(c for c in schema.CAMERAS if c in cameras),
        image_shape=image_shapes.pop() if image_shapes else (96, 128, 3),
        include_taxels=all(schema.tactile_key(p) in src_features for p in schema.PADS),
        stage_labels=stage_labels,
    )
    features = schema.make_features(options)
    for camera in options.cameras:  # keep the recorded storage (video/image) and its encoding info
        features[schema.image_key(camera)] = dict(src_features[schema.image_key(camera)])
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        features[key] = dict(src_features[key])
    return features


def from_state(
    src: str | Path, out: str | Path, stage_labels=schema.DEFAULT_STAGE_LABELS, overwrite: bool = False
) -> Path:
    src, out = Path(src).resolve(), Path(out).resolve()
    if src == out:
        raise DatasetError(
            f"--output_dir must differ from the input ({src}): from-state never modifies its input"
        )
    info = read_info(src)
    features = info["features"]
    state = features.get(schema.STATE)
    if state is None:
        raise DatasetError(f"{src}: no '{schema.STATE}' column to split")
    names = list(state.get("names") or [])
    if isinstance(state.get("names"), dict):  # some recorders nest names under a group key
        names = [n for group in state["names"].values() for n in group]
    missing = [n for n in (*schema.STATE_NAMES, *schema.WRENCH_NAMES) if n not in names]
    if missing:
        raise DatasetError(
            f"{src}: column {schema.STATE} has names {names}; expected the joint/gripper names "
            f"{list(schema.STATE_NAMES)} and the wrench names {list(schema.WRENCH_NAMES)} (missing {missing})"
        )
    if schema.WRENCH in features:
        raise DatasetError(
            f"{src}: already has '{schema.WRENCH}'; it is in the project schema, nothing to convert"
        )
    state_cols = [names.index(n) for n in schema.STATE_NAMES]
    wrench_cols = [names.index(n) for n in schema.WRENCH_NAMES]
    new_features = converted_features(features, tuple(stage_labels))
    source_column = next((c for c in INTERVENTION_SOURCES if c in features), None)

    declared = tuple(state.get("shape") or ())

    def transform(table, path):
        # column_numpy checks every row's length; the split below indexes by name, so the width must be the names'.
        merged = column_numpy(table, schema.STATE, path=path, expected=declared)
        n = table.num_rows
        if merged.shape != (n, len(names)):
            raise DatasetError(
                f"{path}: column {schema.STATE}: rows have shape {merged.shape[1:]}, but its "
                f"{len(names)} names in meta/info.json need ({len(names)},)"
            )
        table = set_column(table, schema.STATE, vector_array(merged[:, state_cols]))
        table = set_column(table, schema.WRENCH, vector_array(merged[:, wrench_cols]))
        human = np.zeros(n, np.float32)
        if source_column is not None:
            human = (column_numpy(table, source_column).reshape(n) > 0.5).astype(np.float32)
        table = set_column(table, schema.IS_INTERVENTION, human)
        if schema.STAGE not in table.column_names:
            table = set_column(table, schema.STAGE, np.zeros(n, np.int64))
        if schema.REWARD not in table.column_names:
            table = set_column(table, schema.REWARD, np.zeros(n, np.float32))
        if schema.DONE not in table.column_names:
            episode = column_numpy(table, "episode_index").reshape(n)
            frame = column_numpy(table, "frame_index").reshape(n)
            last = np.r_[episode[1:] != episode[:-1], True]
            # A file boundary may split an episode: only the true last frame of an episode is done.
            lengths = _episode_lengths(src)
            done = last & (frame == np.array([lengths.get(int(e), -1) for e in episode]) - 1)
            table = set_column(table, schema.DONE, done)
        return table

    rewrite_dataset(src, out, new_features, transform, overwrite=overwrite)
    return out


def _episode_lengths(root: Path) -> dict[int, int]:
    import pyarrow.parquet as pq

    lengths = {}
    for path in sorted((root / "meta" / "episodes").glob("**/*.parquet")):
        table = pq.read_table(path, columns=["episode_index", "length"])
        lengths.update(
            zip(table.column("episode_index").to_pylist(), table.column("length").to_pylist(), strict=True)
        )
    return lengths
