"""``torl-online --env.type=real_robot --env.robot.type=piper_pika --env.teleop.type=piper_pika_teleop``: the real
rig as the online loop's ``ChunkEnv`` + ``ReferenceSide`` (``build_robot``, called by ``RealRobotEnvConfig.build``).

* ``PiperPikaChunkEnv`` (``lerobot_torl.rl.online.robot_env``, torch-free) runs each chunk at 20 Hz, keeps the
  0.2 s-spaced wrench history, takes interventions from the teleop's takeover toggle and the episode's
  verdict from the operator's keys.
* ``TorlReferenceSide`` (the sim's adapter, unchanged) queries the trained ``torl_reference`` on the packed
  observation (state, wrench, history, camera frames resized to the reference's input size).
* ``EstimatorRoutedReference`` (with ``--env.estimator_path``) runs the stage estimator + route gate on every
  query and marks the observation in or out of the stage's window.
"""

from __future__ import annotations

import logging

from lerobot_torl.rl.config import ContextDims
from lerobot_torl.rl.stage.routing import EstimatorRoutedReference, make_stage_router

logger = logging.getLogger(__name__)


class _HardwareFree:
    """The learner process of the two-process mode only needs the context shapes: no robot is opened."""

    stage = ""

    def close(self) -> None:
        pass


def reference_image_shapes(policy) -> dict[str, tuple[int, int]]:
    """Camera -> (H, W) of the reference's image inputs (``observation.images.<cam>``, CHW)."""
    from lerobot_torl.data import schema

    shapes = {}
    for cam in schema.CAMERAS:
        feature = policy.config.input_features.get(schema.image_key(cam))
        if feature is not None:
            shapes[cam] = (int(feature.shape[-2]), int(feature.shape[-1]))
    return shapes


def build_robot(cfg, stage: str, *, device: str = "cpu", connect: bool = True):
    """(ChunkEnv, ReferenceSide, ContextDims) for ``--env.type=real_robot`` (``cfg``: its ``RealRobotEnvConfig``,
    with ``--env.robot.type`` + ``--env.teleop.type``); the reference runs on ``device`` (torl-online's
    ``--device``). ``connect=False`` (the learner process of the two-process mode) opens no robot."""
    from lerobot_torl.rl.reference import TorlReferenceSide, token_encoder_width

    if cfg.reference_path is None:
        raise ValueError(
            "on a robot torl-online needs the trained reference: --env.reference_path=<torl_reference checkpoint> "
            "--env.token_encoder_path=<dir> (there is no scripted stand-in reference outside the sim)"
        )
    dims = ContextDims(z_vla=token_encoder_width(cfg.token_encoder_path, flag_prefix="--env."))
    if not connect:
        return _HardwareFree(), None, dims
    if not cfg.task:
        raise ValueError(
            'on a robot torl-online needs --env.task="<language instruction>", the one the reference was trained '
            "with (torl-record's --dataset.single_task)"
        )
    from lerobot.robots import make_robot_from_config
    from lerobot.teleoperators import make_teleoperator_from_config

    from lerobot_torl.rl.online.robot_env import PiperPikaChunkEnv

    router = None
    labels = tuple(cfg.stage_labels)
    window = cfg.stage_window or ("estimator" if cfg.estimator_path else "episode")
    if window == "estimator":
        if not cfg.estimator_path:
            raise ValueError("--env.stage_window=estimator needs --env.estimator_path=<torl-stage output>")
        router = make_stage_router(cfg.estimator_path, stage, dims.z_vla, "--env.estimator_path")
        labels = router.model.cfg.stage_labels
    reference = TorlReferenceSide(cfg.reference_path, dims, cfg.task, cfg.token_encoder_path, device=device)
    shapes = reference_image_shapes(reference.policy)
    robot = make_robot_from_config(cfg.robot)
    teleop = make_teleoperator_from_config(cfg.teleop)
    if not hasattr(robot, "driver") or not hasattr(teleop, "get_teleop_events"):
        raise ValueError(
            f"torl-online needs --env.robot.type=piper_pika (got {cfg.robot.type}) and a HIL teleoperator with "
            f"get_teleop_events, e.g. --env.teleop.type=piper_pika_teleop (got {cfg.teleop.type})"
        )
    missing = [cam for cam in shapes if cam not in robot.config.cameras]
    if missing:
        raise ValueError(
            f"the reference was trained with cameras {sorted(shapes)}; --env.robot.cameras lacks {missing}"
        )
    env = PiperPikaChunkEnv(
        robot,
        teleop,
        stage,
        fps=cfg.fps,
        max_episode_steps=int(round(cfg.episode_time_s * cfg.fps)),
        window=window,
        stage_labels=labels,
        image_shapes=shapes,
        wait_for_operator=cfg.operator_reset,
        history_len=dims.history,
    )
    try:
        if cfg.tare_s > 0:
            robot.driver.tare(cfg.tare_s)
    except BaseException:
        env.close()
        raise
    logger.info(
        "torl-online on %s: stage %s, window %s, %d Hz, %d-step episodes",
        robot,
        stage,
        window,
        cfg.fps,
        env.max_episode_steps,
    )
    side = reference if router is None else EstimatorRoutedReference(reference, router, stage)
    return env, side, dims
