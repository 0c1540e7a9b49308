"""from-state, label-stages, stats, info, plot and push (dry run) on real datasets on disk."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dataset_tools.cli import main
from lerobot_torl.data import schema
from lerobot_torl.data.io import load_columns
from tests.helpers.torl_testing import expected_stage, expected_wrench, tree_digest

STOCK_STATE_NAMES = [
    *schema.STATE_NAMES[:3],
    *schema.WRENCH_NAMES[:6],
    *schema.STATE_NAMES[3:],
    *schema.WRENCH_NAMES[6:],
]


def write_stock_recording(root, episodes=2, length=12):
    """What stock `lerobot-record --robot.type=piper_pika` writes: every float in observation.state."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.images.wrist": {
            "dtype": "image",
            "shape": (8, 10, 3),
            "names": ["height", "width", "channels"],
        },
        schema.STATE: {"dtype": "float32", "shape": (len(STOCK_STATE_NAMES),), "names": STOCK_STATE_NAMES},
        schema.ACTION: {"dtype": "float32", "shape": (7,), "names": list(schema.ACTION_NAMES)},
        "intervention": {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create("local/stock", fps=20, features=features, root=root, use_videos=False)
    for ep in range(episodes):
        for f in range(length):
            values = dict.fromkeys(STOCK_STATE_NAMES, 0.0)
            values.update(dict(zip(schema.WRENCH_NAMES, expected_wrench(ep, f), strict=True)))
            values.update({n: 0.1 * i + 0.01 * f for i, n in enumerate(schema.STATE_NAMES)})
            ds.add_frame(
                {
                    "observation.images.wrist": np.full((8, 10, 3), f, np.uint8),
                    schema.STATE: np.array([values[n] for n in STOCK_STATE_NAMES], np.float32),
                    schema.ACTION: np.full(7, f, np.float32),
                    "intervention": np.array([f >= 8], bool),
                    "task": "cup",
                }
            )
        ds.save_episode()
    ds.finalize()
    return root


def test_from_state_splits_wrench_out_of_state_and_validates(tmp_path, capsys):
    src = write_stock_recording(tmp_path / "stock")
    before = tree_digest(src)
    out = tmp_path / "converted"
    assert main(["from-state", f"--dataset.root={src}", f"--output_dir={out}"]) == 0
    assert tree_digest(src) == before, "from-state must never modify its input"
    capsys.readouterr()
    assert main(["validate", f"--dataset.root={out}"]) == 0, capsys.readouterr().out
    cols = load_columns(
        out,
        [
            "episode_index",
            "frame_index",
            schema.STATE,
            schema.WRENCH,
            schema.IS_INTERVENTION,
            schema.STAGE,
            schema.DONE,
        ],
    )
    ep, f = cols["episode_index"], cols["frame_index"]
    np.testing.assert_allclose(
        cols[schema.WRENCH], np.stack([expected_wrench(e, i) for e, i in zip(ep, f, strict=True)]), atol=1e-6
    )
    np.testing.assert_allclose(
        cols[schema.STATE], np.stack([0.1 * np.arange(7) + 0.01 * i for i in f]), atol=1e-6
    )
    np.testing.assert_array_equal(cols[schema.IS_INTERVENTION], (f >= 8).astype(np.float32))
    np.testing.assert_array_equal(cols[schema.STAGE], 0)
    np.testing.assert_array_equal(cols[schema.DONE], f == 11)
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    item = LeRobotDataset("local/converted", root=out)[5]  # images, video-free, still readable by LeRobot
    assert item["observation.images.wrist"].shape == (3, 8, 10)
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert len(stats[schema.WRENCH]["mean"]) == 12 and len(stats[schema.STATE]["mean"]) == 7


def test_from_state_rejects_missing_wrench_names_and_same_output(tmp_path, synthetic_dataset, capsys):
    assert (
        main(["from-state", f"--dataset.root={synthetic_dataset}", f"--output_dir={synthetic_dataset}"]) == 1
    )
    assert "never modifies its input" in capsys.readouterr().err
    assert main(["from-state", f"--dataset.root={synthetic_dataset}", f"--output_dir={tmp_path / 'o'}"]) == 1
    assert "expected the joint/gripper names" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_label_stages_writes_ranges_and_rejects_bad_ranges(dataset_copy, tmp_path, capsys):
    good = tmp_path / "ranges.csv"
    good.write_text("episode,start,end,stage\n0,2,6,cup_insert\n1,10,30,egg_place\n")
    assert main(["label-stages", f"--dataset.root={dataset_copy}", f"--ranges={good}"]) == 0
    cols = load_columns(dataset_copy, ["episode_index", "frame_index", schema.STAGE])
    want = np.zeros(60, np.int64)
    want[2:6] = 1
    want[30 + 10 : 60] = 4
    np.testing.assert_array_equal(cols[schema.STAGE], want)
    capsys.readouterr()
    assert main(["validate", f"--dataset.root={dataset_copy}"]) == 0

    before = tree_digest(dataset_copy)
    cases = {
        "0,2,10,base\n0,8,12,latch_lock\n": "overlaps",
        "0,25,31,base\n": "exceeds episode 0's 30 frames",
        "7,0,3,base\n": "episode 7 is not in the dataset",
        "0,0,3,squeeze\n": "stage 'squeeze' is not one of",
        "0,5,5,base\n": "is empty",
    }
    for body, message in cases.items():
        bad = tmp_path / "bad.csv"
        bad.write_text("episode,start,end,stage\n" + body)
        assert main(["label-stages", f"--dataset.root={dataset_copy}", f"--ranges={bad}"]) == 1
        assert message in capsys.readouterr().err
    assert tree_digest(dataset_copy) == before


def test_label_stages_accepts_json_and_writes_to_a_new_dataset(synthetic_dataset, tmp_path):
    ranges = tmp_path / "r.json"
    ranges.write_text(json.dumps([{"episode": 1, "start": 0, "end": 3, "stage": 3}]))
    out = tmp_path / "labelled"
    before = tree_digest(synthetic_dataset)
    assert (
        main(
            [
                "label-stages",
                f"--dataset.root={synthetic_dataset}",
                f"--ranges={ranges}",
                f"--output_dir={out}",
            ]
        )
        == 0
    )
    assert tree_digest(synthetic_dataset) == before
    stage = load_columns(out, [schema.STAGE])[schema.STAGE]
    assert list(stage[30:34]) == [3, 3, 3, 0] and stage[:30].sum() == 0


def test_stats_recomputes_numeric_columns_like_numpy(dataset_copy):
    (dataset_copy / "meta" / "stats.json").write_text(json.dumps({}))
    assert main(["stats", f"--dataset.root={dataset_copy}"]) == 0
    stats = json.loads((dataset_copy / "meta" / "stats.json").read_text())
    wrench = np.stack([expected_wrench(e, f) for e in range(2) for f in range(30)])
    np.testing.assert_allclose(stats[schema.WRENCH]["mean"], wrench.mean(0), rtol=1e-5)
    np.testing.assert_allclose(stats[schema.WRENCH]["std"], wrench.std(0), rtol=1e-4)
    np.testing.assert_allclose(stats[schema.WRENCH]["max"], wrench.max(0))
    stage = np.array([expected_stage(f, 30) for _ in range(2) for f in range(30)])
    np.testing.assert_allclose(stats[schema.STAGE]["mean"], [stage.mean()])


def test_info_reports_counts_ratio_and_stage_histogram(synthetic_dataset, capsys):
    assert main(["info", f"--dataset.root={synthetic_dataset}", "--json=true"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["episodes"] == 2 and summary["frames"] == 60
    assert summary["intervention_ratio"] == pytest.approx(10 / 60)
    assert summary["stage_histogram"] == {"base": 30, "latch_lock": 30}
    assert summary["wrench_range"]["left.fx"] == pytest.approx(
        [0.0, float(expected_wrench(1, 29)[0])], abs=1e-5
    )
    assert set(summary["cameras"]) == set(schema.CAMERAS)
    assert main(["info", f"--dataset.root={synthetic_dataset}"]) == 0
    assert "robot piper_pika (real rig:" in capsys.readouterr().out


def test_info_tells_a_sim_recording_from_the_real_rig():
    from dataset_tools.info import robot_description
    from lerobot_torl.envs.ids import SIM_ROBOT_TYPE

    assert robot_description(SIM_ROBOT_TYPE) == "piper_pika_sim (MuJoCo sim twin of the rig, torl-sim record)"
    assert "real rig" not in robot_description(SIM_ROBOT_TYPE)
    assert robot_description("so100") == "so100" and robot_description(None) == "not recorded"


def test_plot_writes_a_png_figure(synthetic_dataset, tmp_path):
    from PIL import Image

    out = tmp_path / "ep1.png"
    assert (
        main(["plot", f"--dataset.root={synthetic_dataset}", "--episode_index=1", f"--output_path={out}"])
        == 0
    )
    image = Image.open(out)
    assert image.format == "PNG" and image.size[0] > 800 and image.size[1] > 800
    pixels = np.asarray(image.convert("RGB"))
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50, "figure should contain traces, bands and text"
    assert (
        main(
            [
                "plot",
                f"--dataset.root={synthetic_dataset}",
                "--episode_index=9",
                f"--output_path={tmp_path / 'x.png'}",
            ]
        )
        == 1
    )


def test_plot_layout_band_own_gripper_axis_outside_legends_and_taxels(tmp_path, monkeypatch):
    import dataset_tools.plot as plot
    from tests.helpers.torl_testing import expected_action, expected_human, write_synthetic_dataset

    root = write_synthetic_dataset(
        tmp_path / "taxels", episodes=1, length=30, cameras=("global",), include_taxels=True
    )
    figures = []
    monkeypatch.setattr(plot, "save_figure", lambda fig, out, dpi: figures.append(fig) or out)

    def axis(fig, ylabel):
        return next(ax for ax in fig.axes if ax.get_ylabel() == ylabel)

    assert (
        main(["plot", f"--dataset.root={root}", "--episode_index=0", f"--output_path={tmp_path / 'p.png'}"])
        == 0
    )
    fig = figures[-1]
    fig.canvas.draw()
    human = np.array([expected_human(f, 30) for f in range(30)])
    assert not any(patch.get_hatch() for ax in fig.axes for patch in ax.patches), "no hatch over the traces"
    band = axis(fig, "control")
    assert len(band.patches) == 3  # policy, human, policy: one thin band, not a span on every panel
    switch_lines = [line for line in axis(fig, "left force [N]").lines if line.get_linestyle() == "--"]
    assert len(switch_lines) == int(np.abs(np.diff(human.astype(int))).sum()) == 2
    gripper, joints = axis(fig, "gripper [mm]"), axis(fig, "joint targets [rad]")
    np.testing.assert_allclose(
        gripper.lines[0].get_ydata(), [1000 * expected_action(0, f)[6] for f in range(30)], rtol=1e-5
    )
    assert len(joints.get_legend().get_texts()) == 6 and "gripper.pos" not in [
        t.get_text() for t in joints.get_legend().get_texts()
    ]
    for ax in fig.axes:  # every legend of a trace sits right of its axes, not over the traces
        if ax.get_legend() is not None:
            assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1
    # Taxel heat-maps at the peak-force frame (the synthetic wrench grows every frame: the last one).
    images = [ax.images[0].get_array() for ax in fig.axes if ax.images]
    assert len(images) == 2 and images[0].shape == schema.TAXEL_SHAPE[:2]
    np.testing.assert_allclose([images[0][0, 0], images[1][0, 0]], [0.29, 1.29], rtol=1e-5)
    assert (
        main(
            [
                "plot",
                f"--dataset.root={root}",
                "--episode_index=0",
                "--frame=3",
                f"--output_path={tmp_path / 'p.png'}",
            ]
        )
        == 0
    )
    np.testing.assert_allclose(
        [ax.images[0].get_array()[0, 0] for ax in figures[-1].axes if ax.images], [0.03, 1.03], rtol=1e-5
    )
    assert (
        main(
            [
                "plot",
                f"--dataset.root={root}",
                "--episode_index=0",
                "--frame=30",
                f"--output_path={tmp_path / 'p.png'}",
            ]
        )
        == 1
    )


def test_viz_logs_wrench_taxels_stage_and_control_source_beside_lerobots_entities(tmp_path):
    import warnings

    from rerun.recording import load_recording

    from tests.helpers.torl_testing import write_synthetic_dataset

    root = write_synthetic_dataset(
        tmp_path / "taxels", episodes=2, length=30, cameras=("global",), include_taxels=True
    )
    out = tmp_path / "viz" / "ep1.rrd"
    assert main(["viz", f"--dataset.root={root}", "--episode_index=1", f"--output_path={out}"]) == 0
    assert out.is_file() and not list(out.parent.glob(".*.tmp"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        recording = load_recording(str(out))
    chunks = list(recording.chunks())
    paths = {c.entity_path for c in chunks}
    lerobots = {"/observation.images.global", "/action", "/state", "/next.done", "/next.reward"}
    ours = {f"/wrench/{p}/{part}" for p in schema.PADS for part in ("force", "torque")}
    ours |= {f"/tactile/{p}" for p in schema.PADS} | {f"/tactile/{p}/normal" for p in schema.PADS}
    ours |= {"/stage/index", "/control_source/human", "/events"}
    assert lerobots | ours <= paths, sorted(lerobots | ours - paths)
    events = [
        t
        for c in chunks
        if c.entity_path == "/events"
        for t in c.to_record_batch().column("TextLog:text").to_pylist()
    ]
    # synthetic episode: base then latch_lock; policy, 5 human steps, policy
    assert [e[0] for e in events] == [
        "stage -> base",
        "control -> policy",
        "stage -> latch_lock",
        "control -> human",
        "control -> policy",
    ]
    assert main(["viz", f"--dataset.root={root}", "--episode_index=5", f"--output_path={out}"]) == 1


def test_viz_without_rerun_says_which_extra_to_install(synthetic_dataset, monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_rerun(name, *args, **kwargs):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rerun)
    assert main(["viz", f"--dataset.root={synthetic_dataset}", "--output_path=x.rrd"]) == 1
    assert "pip install 'lerobot_policy_torl[viz]'" in capsys.readouterr().err


def test_push_dry_run_lists_files_and_prints_the_tactile_card(synthetic_dataset, capsys):
    assert (
        main(
            [
                "push",
                f"--dataset.root={synthetic_dataset}",
                "--dataset.repo_id=someone/latchbox",
                "--dry_run=true",
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "meta/info.json" in out and "data/chunk-000/file-000.parquet" in out
    assert (
        "observation.wrench" in out and "left.fx" in out and "force applied by the object on the pad" in out
    )
    assert "- tactile" in out
    paper = next(line for line in out.splitlines() if line.startswith("- **Paper:**"))
    assert "https://arxiv.org/abs/2606.09337" in paper and "TORL-VLA" in paper
    assert "arXiv:2606.09337" in out.split("## Citation", 1)[1]
    assert "[More Information Needed]" not in paper


def test_flags_are_lerobots_and_a_bad_one_is_one_error_line(synthetic_dataset, tmp_path, monkeypatch, capsys):
    """The dataset is --dataset.root (or --dataset.repo_id under $HF_LEROBOT_HOME), never positional; a missing
    or bad flag is one ``error:`` line naming it, exit 2; each command lists its own flags."""
    cases = {
        ("validate",): "--dataset.root is required",
        ("validate", f"--dataset.root={synthetic_dataset}", "--max_per_check=-1"): "--max_per_check must be",
        ("from-state", f"--dataset.root={synthetic_dataset}"): "--output_dir is required",
        ("label-stages", f"--dataset.root={synthetic_dataset}"): "--ranges is required",
        ("push", f"--dataset.root={synthetic_dataset}"): "--dataset.repo_id is required",
        ("plot", f"--dataset.root={synthetic_dataset}", "--episode_index=one"): "episode_index",
    }
    for argv, message in cases.items():
        with pytest.raises(SystemExit) as exit_info:
            main(list(argv))
        err = capsys.readouterr().err.strip()
        assert exit_info.value.code == 2 and len(err.splitlines()) == 1 and message in err, (argv, err)
    with pytest.raises(SystemExit) as exit_info:
        main(["validate", str(synthetic_dataset)])  # the old positional path
    assert exit_info.value.code == 2 and "unrecognized arguments" in capsys.readouterr().err

    home = tmp_path / "home"
    (home / "someone").mkdir(parents=True)
    (home / "someone" / "latchbox").symlink_to(synthetic_dataset)
    monkeypatch.setenv("HF_LEROBOT_HOME", str(home))
    assert main(["info", "--dataset.repo_id=someone/latchbox", "--json=true"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 2
    assert main(["validate", f"--dataset.root={tmp_path / 'missing'}"]) == 2
    assert "--dataset.root=" in capsys.readouterr().err

    with pytest.raises(SystemExit) as exit_info:
        main(["plot", "--help"])
    assert exit_info.value.code == 0
    help_text = capsys.readouterr().out
    assert "--episode_index int" in help_text and "PNG path (default: episode_<N>_wrench.png)" in help_text


def test_defaults_match_the_old_cli():
    from dataset_tools import cli
    from lerobot_torl.config_errors import parse_subcommand_or_exit

    def parse(*argv):
        return parse_subcommand_or_exit(cli.COMMANDS, list(argv), "torl-dataset")[1]

    cfg = parse("validate", "--dataset.root=d")
    assert (cfg.fps, cfg.max_per_check, cfg.json) == (None, 10, False)
    cfg = parse("from-state", "--dataset.root=d", "--output_dir=o")
    assert cfg.stage_labels == list(schema.DEFAULT_STAGE_LABELS) and not cfg.overwrite
    cfg = parse("from-state", "--dataset.root=d", "--output_dir=o", "--stage_labels=[base,cup_insert]")
    assert cfg.stage_labels == ["base", "cup_insert"]
    cfg = parse("label-stages", "--dataset.root=d", "--ranges=r.csv")
    assert (cfg.output_dir, cfg.stage_labels, cfg.default, cfg.overwrite) == (None, None, "base", False)
    cfg = parse("plot", "--dataset.root=d")
    assert (cfg.episode_index, cfg.frame, cfg.output_path) == (0, None, None)
    cfg = parse("viz", "--dataset.root=d")
    assert (cfg.episode_index, cfg.output_path) == (0, None)
    cfg = parse("push", "--dataset.root=d", "--dataset.repo_id=a/b")
    assert (cfg.dry_run, cfg.dataset.private, cfg.push_videos) == (False, None, True)
