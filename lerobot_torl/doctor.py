"""``torl-doctor``: import every lerobot_torl registration and say what LeRobot can now see; check that LeRobot's
video decoder (torchcodec on FFmpeg's libraries, else PyAV) reads an MP4 as LeRobot records it, and say how to fix it;
check that MuJoCo is the release the twin's scores were measured with."""

from __future__ import annotations

import argparse
import importlib.metadata
import sys
import time
from pathlib import Path


def _registered_choices() -> dict[str, list[str]]:
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.configs import EnvConfig
    from lerobot.processor.pipeline import ProcessorStepRegistry
    from lerobot.robots.config import RobotConfig
    from lerobot.teleoperators.config import TeleoperatorConfig

    return {
        "policy": sorted(PreTrainedConfig.get_known_choices()),
        "env": sorted(EnvConfig.get_known_choices()),
        "robot": sorted(RobotConfig.get_known_choices()),
        "teleop": sorted(TeleoperatorConfig.get_known_choices()),
        "processor step": sorted(ProcessorStepRegistry.list()),
    }


# What to install when torchcodec cannot load FFmpeg (it supports FFmpeg 4-8; Debian 12 ships 5.1).
FFMPEG_FIX = (
    "install FFmpeg's shared libraries: `scripts/bootstrap.sh` does it as root with apt, or "
    "`sudo apt-get install libavcodec59 libavformat59 libavutil57 libavfilter8 libavdevice59 libswscale6 "
    "libswresample4` (Debian 12; `ffmpeg` pulls them too, `conda install -c conda-forge 'ffmpeg<8'` elsewhere); "
    "until then LeRobot decodes with PyAV (slower), after a ~100-line torchcodec traceback in every process that "
    "loads a dataset"
)


def check_video_decoding(workdir: Path | None = None) -> list[tuple[str, str, str]]:
    """(status, what, detail) rows: torchcodec loads FFmpeg, and an AV1 MP4 as LeRobot writes it decodes.

    ``status`` is "ok", "WARN" (LeRobot falls back to PyAV: works, slower, prints a traceback per process) or
    "FAIL" (no decoder can read the dataset videos).
    """
    import tempfile

    rows: list[tuple[str, str, str]] = []
    torchcodec_ok = False
    try:
        import torchcodec
        from torchcodec import _core

        versions = _core.get_ffmpeg_library_versions()
        rows.append(
            (
                "ok",
                f"torchcodec {torchcodec.__version__} loads FFmpeg {versions.get('ffmpeg_version', '?')}",
                "",
            )
        )
        torchcodec_ok = True
    except Exception as exc:  # noqa: BLE001 - torchcodec raises RuntimeError/OSError/ImportError
        # torchcodec's message is a page of tracebacks, one per FFmpeg major version; the loader's own lines
        # ("libavutil.so.57: cannot open shared object file") say what is missing.
        causes = [
            line.removeprefix("OSError: ")
            for line in str(exc).splitlines()
            if line.startswith("OSError:") and "Could not load this library" not in line
        ]
        detail = (
            "; ".join(dict.fromkeys(causes)) or (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        )
        rows.append(
            (
                "WARN",
                "torchcodec cannot load FFmpeg's shared libraries",
                f"{detail}\n       fix: {FFMPEG_FIX}",
            )
        )
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        video = Path(tmp) / "probe.mp4"
        try:
            _write_probe_video(video)
        except Exception as exc:  # noqa: BLE001 - PyAV/encoder errors come in several types
            rows.append(("FAIL", "encoding an AV1 MP4 with PyAV (libsvtav1, as LeRobot records)", f"{exc}"))
            return rows
        backends = ["torchcodec", "pyav"] if torchcodec_ok else ["pyav"]
        for backend in backends:
            try:
                shape = _decode_probe_video(video, backend)
                rows.append(("ok", f"video decoding with {backend}: 4 frames of {shape}", ""))
            except Exception as exc:  # noqa: BLE001
                rows.append(
                    (
                        "FAIL" if backend == "pyav" else "WARN",
                        f"video decoding with {backend}",
                        f"{exc}\n       fix: {FFMPEG_FIX}",
                    )
                )
    return rows


def _write_probe_video(path: Path) -> None:
    from fractions import Fraction

    import av
    import numpy as np

    from lerobot_torl.data.io import quiet_video_encoding

    quiet_video_encoding()
    with av.open(str(path), "w") as container:
        stream = container.add_stream("libsvtav1", 20, options={"g": "2", "crf": "30", "preset": "12"})
        stream.pix_fmt, stream.width, stream.height, stream.time_base = "yuv420p", 64, 48, Fraction(1, 20)
        for i in range(4):
            frame = av.VideoFrame.from_ndarray(np.full((48, 64, 3), 40 * i, np.uint8), format="rgb24")
            frame.pts = i
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def _decode_probe_video(path: Path, backend: str) -> tuple[int, ...]:
    from lerobot.datasets.video_utils import decode_video_frames

    frames = decode_video_frames(path, [0.0, 0.05, 0.1, 0.15], tolerance_s=1e-3, backend=backend)
    if tuple(frames.shape) != (4, 3, 48, 64):
        raise RuntimeError(f"decoded frames have shape {tuple(frames.shape)}, expected (4, 3, 48, 64)")
    return tuple(frames.shape[1:])


def check_mujoco_version() -> tuple[str, str, str]:
    """(status, what, how to fix) for the installed MuJoCo against the release ``pyproject.toml`` pins: the twin's
    scores belong to one release (docs/sim.md, "The MuJoCo version")."""
    import mujoco

    requires = importlib.metadata.requires("lerobot_policy_torl") or []
    pinned = next(
        (r.split("==", 1)[1].split(";")[0].strip() for r in requires if r.startswith("mujoco==")), None
    )
    what = f"mujoco {mujoco.__version__}"
    if pinned is None or mujoco.__version__ == pinned:
        return "ok", what, ""
    return (
        "WARN",
        f"{what}, but the twin's scores were measured with mujoco {pinned}",
        f"pip install 'mujoco=={pinned}' (docs/sim.md, 'The MuJoCo version': the shipped policies score differently on another release)",
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="torl-doctor",
        description="Import every lerobot_torl registration, print what is registered with LeRobot and why anything is not.",
    )
    parser.add_argument("--no-video", action="store_true", help="skip the torchcodec / video decoding check")
    args = parser.parse_args(argv)
    from lerobot_torl.registry import register_all

    try:
        dist = importlib.metadata.distribution("lerobot_policy_torl")
        print(f"distribution: {dist.metadata['Name']} {dist.version} (LeRobot imports plugins by this name)")
    except importlib.metadata.PackageNotFoundError:
        print(
            "distribution lerobot_policy_torl is NOT installed: LeRobot CLIs will not see this plugin. Run `make setup`."
        )
    try:
        print(f"lerobot: {importlib.metadata.version('lerobot')}")
    except importlib.metadata.PackageNotFoundError:
        print("lerobot is not installed")
        return 1

    start = time.perf_counter()
    results = register_all()
    elapsed = time.perf_counter() - start
    failed = [r for r in results if not r.ok]
    for r in results:
        status = "ok  " if r.ok else "FAIL"
        print(f"[{status}] {r.module}: {r.what}")
        if r.error:
            print(f"       {r.error}")
    print(f"registration took {elapsed:.2f} s")
    ours = ("torl", "piper", "latchbox", "tacta", "pika")
    for kind, names in _registered_choices().items():
        mine = [n for n in names if any(tag in n for tag in ours)]
        print(f"{kind}: {', '.join(mine) if mine else '(none from lerobot_torl)'}")
    status, what, detail = check_mujoco_version()
    print(f"[{status:<4}] {what}")
    if detail:
        print(f"       {detail}")
    video_failed = False
    if not args.no_video:
        for status, what, detail in check_video_decoding():
            print(f"[{status:<4}] {what}")
            if detail:
                print(f"       {detail}")
            video_failed |= status == "FAIL"
    return 1 if failed or video_failed else 0


if __name__ == "__main__":
    sys.exit(main())
