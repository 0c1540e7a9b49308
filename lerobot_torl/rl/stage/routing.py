"""Stage II routing as deployed: the stage estimator + route gate decide which chunks are the refiner's.

The same router the deployable ``torl`` policy builds (``OnlineStageRouter`` over a ``RouteGate`` whose
map sends ``stage`` to its refiner and every other label to base) runs on each reference query's
features, so collection and ``torl-online``'s scored trials route exactly as ``lerobot-eval`` of the
deployed policy does (paper App. A.3; docs/online.md). Shared by the sim twin and the robot.
"""

from __future__ import annotations

from typing import Any

from lerobot_torl.rl.refiner.context import ReferenceQuery

ROUTINGS = ("estimator", "ground_truth")
# Said by torl-online's config check and by building the twin's env, whichever meets a routing-less config first.
ROUTING_REQUIRED = (
    "--env.type=torl_latchbox routes the refiner by the stage estimator + route gate, as the deployed "
    "torl policy does: give --env.estimator_path=<torl-stage output>, or --env.routing=ground_truth "
    "to route by the twin's stage label (diagnosis only)"
)


class EstimatorRoutedReference:
    """A ``ReferenceSide`` that also routes: the estimator sees each query's features (no extra reference
    call) and the gate's route decides whether the env's next chunk is in ``stage``'s window."""

    def __init__(self, reference, router, stage: str):
        self.reference, self.router, self.stage = reference, router, stage
        self.labels = router.model.cfg.stage_labels
        self.use_vla_token = router.model.cfg.use_vla_token

    def reset(self) -> None:
        self.reference.reset()
        self.router.reset()

    def query(self, obs: dict[str, Any]) -> ReferenceQuery:
        query = self.reference.query(obs)
        route, label, confidence = self.router.route(
            query.proprio, query.wrench, query.wrench_history, query.z_vla if self.use_vla_token else None
        )
        obs["in_window"] = route == self.stage
        obs["stage_index"] = self.labels.index(label)
        obs["route_confidence"] = confidence
        return query


def make_stage_router(estimator_path: str, stage: str, z_vla_width: int, flag: str = "--estimator_path"):
    """``OnlineStageRouter`` for refining ``stage`` alone, with the estimator's own threshold and count."""
    from lerobot_torl.rl.stage.estimator import OnlineStageRouter, load_estimator
    from lerobot_torl.rl.stage.gate import RouteGate, default_route_map

    estimator = load_estimator(estimator_path)
    est = estimator.cfg
    if stage not in est.stage_labels:
        raise ValueError(
            f"--stage={stage} is not one of the labels of the estimator at {flag}={estimator_path}: {list(est.stage_labels)}"
        )
    if est.use_vla_token and est.dims.z_vla != z_vla_width:
        raise ValueError(
            f"the estimator at {flag}={estimator_path} reads z_vla of width {est.dims.z_vla}, the reference gives {z_vla_width}"
        )
    gate = RouteGate(
        default_route_map(est.stage_labels, (stage,)), est.confidence_threshold, est.consecutive_chunks
    )
    return OnlineStageRouter(estimator, gate)
