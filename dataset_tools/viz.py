"""``torl-dataset viz``: one episode in the rerun viewer, with the tactile data ``lerobot-dataset-viz`` leaves out.

What LeRobot's viewer logs, under its entity paths (each camera key, ``action``, ``state``, ``next.done``,
``next.reward``), and beside it: the fingertip wrench per pad (``wrench/<pad>/force``, ``wrench/<pad>/torque``),
each pad's taxel grid (``tactile/<pad>``: an 8 x 6 x 3 tensor, and ``tactile/<pad>/normal``: the fz heat-map as
an image), the stage label and the control source, as series and as text lines where they change.
Needs rerun-sdk: ``pip install 'lerobot_policy_torl[viz]'`` (LeRobot's own ``[viz]`` extra).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lerobot_torl.data import schema
from lerobot_torl.data.io import DatasetError, read_info

INSTALL_HINT = (
    "torl-dataset viz needs rerun-sdk: pip install 'lerobot_policy_torl[viz]' (it pulls lerobot[viz])"
)


def _require_rerun():
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError as exc:
        raise DatasetError(f"{INSTALL_HINT} ({exc})") from None
    return rr, rrb


def heat_map(fz: np.ndarray, vmax: float) -> np.ndarray:
    """fz (rows x cols, N) as an RGB uint8 image on a fixed scale [0, vmax], so frames compare by colour."""
    import matplotlib

    scaled = np.clip(fz / max(vmax, 1e-6), 0.0, 1.0)
    return (matplotlib.colormaps["magma"](scaled)[..., :3] * 255).astype(np.uint8)


def blueprint(rrb, camera_keys: list[str], has_taxels: bool):
    views = [rrb.Spatial2DView(origin=key, name=key) for key in camera_keys]
    views += [rrb.TimeSeriesView(origin=f"wrench/{pad}", name=f"{pad} wrench") for pad in schema.PADS]
    if has_taxels:
        views += [
            rrb.Spatial2DView(origin=f"tactile/{pad}/normal", name=f"{pad} taxels fz") for pad in schema.PADS
        ]
    views += [
        rrb.TimeSeriesView(origin="action", name="action"),
        rrb.TimeSeriesView(origin="state", name="state"),
        rrb.TimeSeriesView(
            origin="stage", name="stage / control source", contents=["stage/index", "control_source/human"]
        ),
        rrb.TextLogView(origin="events", name="stage and control changes"),
    ]
    return rrb.Blueprint(rrb.Grid(*views))


def visualize_episode(
    root: str | Path, episode: int, save: str | Path | None = None, spawn: bool = True
) -> Path | None:
    """Log ``episode`` to rerun; with ``save`` write an .rrd file (temp name, then rename) instead of a viewer."""
    rr, rrb = _require_rerun()
    from lerobot.datasets.lerobot_dataset import LeRobotDataset
    from lerobot.scripts.lerobot_dataset_viz import to_hwc_uint8_numpy

    root = Path(root)
    info = read_info(root)
    features = info["features"]
    if episode < 0 or episode >= int(info.get("total_episodes", 0)):
        raise DatasetError(
            f"{root}: episode {episode} not found (episodes 0..{int(info.get('total_episodes', 0)) - 1})"
        )
    # pyav: the viewer decodes with FFmpeg's Python bindings, not torchcodec (which needs the system FFmpeg).
    dataset = LeRobotDataset(f"local/{root.name}", root=root, episodes=[episode], video_backend="pyav")
    camera_keys = list(dataset.meta.camera_keys)
    taxel_keys = {pad: schema.tactile_key(pad) for pad in schema.PADS if schema.tactile_key(pad) in features}
    labels = features.get(schema.STAGE, {}).get(schema.LABELS_KEY) or []
    rr.init(
        f"{dataset.repo_id}/episode_{episode}",
        spawn=spawn and save is None,
        default_blueprint=blueprint(rrb, camera_keys, bool(taxel_keys)),
    )
    recording = None
    if save is not None:
        save = Path(save)
        save.parent.mkdir(parents=True, exist_ok=True)
        recording = save.with_name(f".{save.name}.tmp")
        rr.save(recording)
    # Series names once (static), as LeRobot's viewer names its action/state lines.
    rr.log("action", rr.SeriesLines(names=list(schema.ACTION_NAMES)), static=True)
    rr.log("state", rr.SeriesLines(names=list(schema.STATE_NAMES)), static=True)
    for pad in schema.PADS:
        for part, axes in (("force", ("fx", "fy", "fz")), ("torque", ("tx", "ty", "tz"))):
            rr.log(f"wrench/{pad}/{part}", rr.SeriesLines(names=[f"{pad}.{a}" for a in axes]), static=True)
    # One colour scale for the whole episode: the peak taxel normal force.
    vmax = 1e-6
    if taxel_keys:
        episode_taxels = dataset.hf_dataset.with_format("numpy")
        vmax = max(float(np.max(np.asarray(episode_taxels[k][:])[..., 2])) for k in taxel_keys.values())
    previous_stage, previous_source = None, None
    first_index = None
    for item in dataset:
        index = int(item["index"])
        first_index = index if first_index is None else first_index
        rr.set_time("frame_index", sequence=index - first_index)
        rr.set_time("timestamp", timestamp=float(item["timestamp"]))
        for key in camera_keys:
            rr.log(key, rr.Image(to_hwc_uint8_numpy(item[key])))
        rr.log("action", rr.Scalars(item[schema.ACTION].numpy()))
        rr.log("state", rr.Scalars(item[schema.STATE].numpy()))
        for key in (schema.DONE, schema.REWARD):
            if key in item:
                rr.log(key, rr.Scalars(float(item[key])))
        wrench = item[schema.WRENCH].numpy().reshape(len(schema.PADS), 6)
        for k, pad in enumerate(schema.PADS):
            rr.log(f"wrench/{pad}/force", rr.Scalars(wrench[k, :3]))
            rr.log(f"wrench/{pad}/torque", rr.Scalars(wrench[k, 3:]))
        for pad, key in taxel_keys.items():
            grid = item[key].numpy().reshape(schema.TAXEL_SHAPE)
            rr.log(f"tactile/{pad}", rr.Tensor(grid, dim_names=["row", "col", "axis"]))
            rr.log(f"tactile/{pad}/normal", rr.Image(heat_map(grid[..., 2], vmax)))
        if schema.STAGE in item:
            stage = int(item[schema.STAGE])
            rr.log("stage/index", rr.Scalars(stage))
            if stage != previous_stage:
                name = labels[stage] if 0 <= stage < len(labels) else str(stage)
                rr.log("events", rr.TextLog(f"stage -> {name}"))
                previous_stage = stage
        if schema.IS_INTERVENTION in item:
            human = bool(float(item[schema.IS_INTERVENTION]) > 0.5)
            rr.log("control_source/human", rr.Scalars(float(human)))
            if human != previous_source:
                rr.log("events", rr.TextLog(f"control -> {schema.CONTROL_SOURCES[human]}"))
                previous_source = human
    if recording is not None:
        rr.disconnect()  # flushes and closes the file before the rename
        recording.replace(save)
        return save
    return None
