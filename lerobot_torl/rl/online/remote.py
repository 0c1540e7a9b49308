"""Two-process mode: the collector (robot side, 20 Hz control) and the learner (usually a GPU machine) as
separate processes, connected through LeRobot's gRPC transport (``lerobot.transport``, as HIL-SERL).

The learner serves ``LearnerService``: the collector streams finished episodes in (``SendTransitions``;
one safetensors blob of chunk rows per episode) plus their episode statistics (``SendInteractions``), and
receives actor snapshots (``StreamParameters``; actor weights + normaliser, whenever the learner publishes
one, i.e. every ``snapshot_every`` learner steps). Each side is an ``OnlineRunner``: the collector keeps a
local copy of what it sent, the learner owns the training replay, checkpoints and resume.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from concurrent import futures

import numpy as np
from safetensors.numpy import load as load_numpy
from safetensors.numpy import save as save_numpy
from safetensors.torch import load as load_torch
from safetensors.torch import save as save_torch

from lerobot_torl.rl.online.episode_log import EpisodeStats
from lerobot_torl.rl.online.runner import OnlineRunner
from lerobot_torl.rl.refiner.context import CONTEXT_FIELDS, ReferenceQuery
from lerobot_torl.rl.refiner.replay import ChunkRecord

logger = logging.getLogger(__name__)
WIRE_FORMAT = "torl-chunks-1"


def _transport():
    try:
        from lerobot.transport import services_pb2, services_pb2_grpc
        from lerobot.transport.utils import (
            grpc_channel_options,
            receive_bytes_in_chunks,
            send_bytes_in_chunks,
        )
    except ImportError as exc:
        raise ImportError(
            f"the two-process mode needs LeRobot's gRPC transport: pip install 'lerobot[grpcio-dep]' ({exc})"
        ) from exc
    return (
        services_pb2,
        services_pb2_grpc,
        grpc_channel_options,
        receive_bytes_in_chunks,
        send_bytes_in_chunks,
    )


def encode_episode(runner: OnlineRunner, episode: int) -> bytes:
    rows = runner.replay.episodes()[episode]
    data = runner.replay.rows(rows)
    tensors = {name: np.ascontiguousarray(data[name]) for name in runner.replay.specs}
    return save_numpy(tensors, metadata={"format": WIRE_FORMAT})


def decode_episode(blob: bytes, episode: int) -> list[ChunkRecord]:
    data = load_numpy(blob)
    records = []
    n_rows = len(data["episode"])
    for i in range(n_rows):
        n = int(data["step_valid"][i].sum())
        ctx = ReferenceQuery(**{name: data[name][i] for name in CONTEXT_FIELDS})
        nxt = ReferenceQuery(**{name: data["next_" + name][i] for name in CONTEXT_FIELDS})
        records.append(
            ChunkRecord(
                context=ctx,
                a_data=data["a_data"][i, :n],
                a_policy=data["a_policy"][i, :n],
                step_is_human=data["step_is_human"][i, :n],
                step_reward=data["step_reward"][i, :n],
                step_terminated=data["step_terminated"][i, :n].astype(bool),
                next_context=nxt,
                episode=episode,
                stage=int(data["stage"][i]),
                actor_version=int(data["actor_version"][i]),
                episode_end=i == n_rows - 1 and not bool(data["segment_end"][i]),
                segment_end=bool(data["segment_end"][i]),
            )
        )
    return records


def encode_parameters(runner: OnlineRunner, state: dict, version: int) -> bytes:
    tensors = {f"actor.{k}": v.contiguous() for k, v in state.items()}
    tensors.update(
        {
            f"normalizer.{k}": v.detach().cpu().contiguous()
            for k, v in runner.learner.normalizer.state_dict().items()
        }
    )
    return save_torch(tensors, metadata={"format": WIRE_FORMAT, "version": str(version)})


def apply_parameters(runner: OnlineRunner, blob: bytes) -> int:
    tensors = load_torch(blob)
    version = int(_metadata(blob)["version"])
    runner.snapshot.normalizer.load_state_dict(
        {k[len("normalizer.") :]: v for k, v in tensors.items() if k.startswith("normalizer.")}
    )
    runner.snapshot.publish_state(
        {k[len("actor.") :]: v for k, v in tensors.items() if k.startswith("actor.")}, version
    )
    return version


def _metadata(blob: bytes) -> dict:
    header_len = int.from_bytes(blob[:8], "little")
    return json.loads(blob[8 : 8 + header_len])["__metadata__"]


def serve_learner(runner: OnlineRunner, port: int, *, actor_timeout_s: float = 30.0) -> int:
    """Run the learner side until the online budget is learned; returns the bound port."""
    pb2, pb2_grpc, channel_options, receive, send = _transport()
    import grpc

    shutdown = threading.Event()
    finished = threading.Event()
    actor_done = threading.Event()

    class Service(pb2_grpc.LearnerServiceServicer):
        def Ready(self, request, context):  # noqa: N802 - gRPC method names
            return pb2.Empty()

        def SendTransitions(self, request_iterator, context):  # noqa: N802
            blob = receive(request_iterator, None, shutdown, "[learner] transitions")
            if blob:
                episode = runner.replay.next_episode_index
                for record in decode_episode(blob, episode):
                    runner.replay.add(record)
                runner.replay.end_episode(
                    episode
                )  # a whole episode arrives: one that ended outside the window too
                runner.replay.flush()
                with runner.data_ready:
                    runner.data_ready.notify_all()
            return pb2.Empty()

        def SendInteractions(self, request_iterator, context):  # noqa: N802
            blob = receive(request_iterator, None, shutdown, "[learner] interactions")
            message = json.loads(blob)
            if message.get("done"):
                actor_done.set()
            else:
                runner._log_episode(EpisodeStats(**message))  # noqa: SLF001 - the runner's own log
            return pb2.Empty()

        def StreamParameters(self, request, context):  # noqa: N802
            sent = None
            while not shutdown.is_set() and context.is_active():
                latest = runner.snapshot.latest()
                if latest is not None and latest[1] != sent:
                    yield from send(
                        encode_parameters(runner, *latest), pb2.Parameters, "[learner] parameters"
                    )
                    sent = latest[1]
                elif finished.is_set():
                    return
                time.sleep(0.02)

    server = grpc.server(futures.ThreadPoolExecutor(max_workers=4), options=channel_options())
    pb2_grpc.add_LearnerServiceServicer_to_server(Service(), server)
    bound = server.add_insecure_port(f"[::]:{port}")
    server.start()
    logger.info("learner listening on port %d", bound)
    try:
        s = runner.schedule
        while runner.warmup_chunks() < s.warmup_chunks and not runner.learner.normalizer.fitted:
            with runner.data_ready:
                runner.data_ready.wait(timeout=0.1)
        runner.warmup_updates()
        while runner.online_chunks() < s.total_chunks or runner._owed() > 0:  # noqa: SLF001
            if runner._owed() > 0:  # noqa: SLF001
                runner.learner_step()
            else:
                with runner.data_ready:
                    runner.data_ready.wait(timeout=0.05)
        runner.snapshot.publish(runner.learner.actor, runner.learner.step_count)
        runner.save_checkpoint()
        finished.set()
        actor_done.wait(timeout=actor_timeout_s)
    finally:
        shutdown.set()
        server.stop(grace=1.0)
    return bound


def run_actor(runner: OnlineRunner, address: str, *, connect_timeout_s: float = 60.0) -> None:
    """Run the collector side against a learner at ``address`` (host:port) until the online budget is sent."""
    pb2, pb2_grpc, channel_options, receive, send = _transport()
    import grpc

    channel = grpc.insecure_channel(address, options=channel_options())
    grpc.channel_ready_future(channel).result(timeout=connect_timeout_s)
    stub = pb2_grpc.LearnerServiceStub(channel)
    stub.Ready(pb2.Empty())
    shutdown = threading.Event()
    first_snapshot = threading.Event()
    inbox: queue.Queue = queue.Queue()

    def receive_parameters():
        try:
            receive(stub.StreamParameters(pb2.Empty()), inbox, shutdown, "[actor] parameters")
        except grpc.RpcError as exc:
            if not shutdown.is_set():
                logger.warning("parameter stream ended: %s", exc)

    def apply_loop():
        while not shutdown.is_set():
            try:
                blob = inbox.get(timeout=0.05)
            except queue.Empty:
                continue
            apply_parameters(runner, blob)
            first_snapshot.set()

    threads = [
        threading.Thread(target=receive_parameters, daemon=True),
        threading.Thread(target=apply_loop, daemon=True),
    ]
    for t in threads:
        t.start()

    idle = 0

    def ship(stats: EpisodeStats) -> None:
        nonlocal idle
        idle = runner._check_window_opens(stats, idle)  # noqa: SLF001 - same guard as single-process mode
        if stats.episode >= 0:
            stub.SendTransitions(
                send(encode_episode(runner, stats.episode), pb2.Transition, "[actor] transitions")
            )
        stub.SendInteractions(
            send(json.dumps(stats.__dict__).encode(), pb2.InteractionMessage, "[actor] interactions")
        )

    try:
        s = runner.schedule
        while runner.warmup_chunks() < s.warmup_chunks:
            ship(runner.run_episode("warmup", use_actor=False))
        while not first_snapshot.wait(timeout=0.1):
            pass  # the robot idles between episodes while the learner runs its warmup updates
        while runner.online_chunks() < s.total_chunks:
            ship(runner.run_episode("online", use_actor=True))
        stub.SendInteractions(
            send(json.dumps({"done": True}).encode(), pb2.InteractionMessage, "[actor] done")
        )
    finally:
        shutdown.set()
        channel.close()


__all__ = ["serve_learner", "run_actor", "encode_episode", "decode_episode"]
