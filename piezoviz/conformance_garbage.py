"""Garbage for the conformance kit's ``garbage-survived`` check, one maker per wire.

Each maker returns a :data:`~piezoviz.conformance.Garbage`: a function that puts
on the bench's wire a burst of frames or payloads that are not messages (and
can never begin a run or move the robot), and says in a few words what it put.
"""

from __future__ import annotations

from typing import Any

from piezoviz.conformance import GARBAGE_RUN, Garbage, Settings, probe_steps
from transports.messages import Ack, Steps, Stop

__all__ = ["can_garbage", "zenoh_garbage"]


def can_garbage(transport: Any, *, count: int = 200, seed: int = 1) -> Garbage:
    """Garbage frames on ``transport``'s bus (a :class:`~transports.can.CanTransport`):
    frames of its node with every length but the right one, unknown function ids,
    extended and remote frames, a STEP with no BATCH before it, a BATCH whose
    steps never come, an error frame; a start batch of :data:`GARBAGE_RUN` with a
    STEP of another batch (of the same seq) in it, first, and the batch cut short
    before its end, last.  None of them can begin a run."""
    import random

    import can

    from transports.canframes import NODE_MASK, FrameEncoder, load_database

    node: int = transport.node
    db = load_database()
    ids = {m.name: m.frame_id | node for m in db.messages}
    used = {m.frame_id for m in db.messages}
    unknown = [f << 6 | node for f in range(32) if f << 6 not in used]
    encoder = FrameEncoder(node)
    batch = encoder.encode(Steps(GARBAGE_RUN, probe_steps(Settings(), 0, 3)))
    other = encoder.encode(Steps(GARBAGE_RUN, probe_steps(Settings(turn_deg=10.0), 0, 3)))
    steps = [i for i, (frame_id, _) in enumerate(batch) if frame_id == ids["STEP"]]
    foreign = [*batch[: steps[1]], other[steps[1]], *batch[steps[1] + 1 :]]
    half = batch[: steps[-1]]

    def put() -> str:
        rng = random.Random(seed)

        def frames_of(raw: list[tuple[int, bytes]]) -> list[can.Message]:
            return [can.Message(arbitration_id=i, data=d, is_extended_id=False) for i, d in raw]

        frames = [
            *frames_of(foreign),
            can.Message(arbitration_id=ids["STEP"], data=bytes(8), is_extended_id=False),
            can.Message(
                arbitration_id=ids["BATCH"],
                data=(0xDEAD).to_bytes(4, "little") + (3).to_bytes(2, "little") + bytes(2),
                is_extended_id=False,
            ),
            can.Message(arbitration_id=ids["PLAN_POSE"], data=bytes(8), is_extended_id=False),
            can.Message(arbitration_id=ids["STEP"], data=bytes(8), is_extended_id=True),
            can.Message(
                arbitration_id=ids["BATCH"], is_remote_frame=True, dlc=8, is_extended_id=False
            ),
            can.Message(is_error_frame=True, arbitration_id=0, dlc=0),
        ]
        ours = sorted(ids.values())
        for _ in range(count):
            frame_id = rng.choice(ours + unknown) & ~NODE_MASK | node
            length = rng.randrange(8) if frame_id in ours else rng.randrange(9)
            data = rng.randbytes(length)
            frames.append(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False))
        frames += frames_of(half)
        for frame in frames:
            transport.bus.send(frame)
        return f"{len(frames)} garbage frames on node {node}"

    return put


def zenoh_garbage(session: Any, bench: str, *, count: int = 200, seed: int = 1) -> Garbage:
    """Garbage payloads on the bench's step and stop keys of an open zenoh ``session``:
    empty, random bytes, msgpack that is no message, a truncated batch, a 1 MB payload,
    board messages where steps belong and steps where a Stop belongs."""
    import random

    import zenoh

    from transports.codec import MessageCodec
    from transports.messages import Sync
    from transports.protocol import Stream, stream_key

    key, stop_key = stream_key(bench, Stream.STEP), stream_key(bench, Stream.STOP)
    codec = MessageCodec()

    def put() -> str:
        rng = random.Random(seed)
        steps = codec.encode(Steps(GARBAGE_RUN, probe_steps(Settings(), 0, 3)))
        payloads = [
            b"",
            b"\xc1",  # never valid msgpack
            codec.encode(Ack(GARBAGE_RUN, 3, 0.0, 0.0, 0.0)),  # a board message on the step key
            steps[: len(steps) // 2],
            b"\x92\xa5bogus\x01",  # ["bogus", 1]
            codec.encode(Sync(GARBAGE_RUN, 0, 0.0, 0.0, 0.0))[:-3],
            rng.randbytes(1 << 20),
        ]
        payloads += [rng.randbytes(rng.randrange(64)) for _ in range(count)]
        block = zenoh.CongestionControl.BLOCK  # as the bench's own puts: none dropped
        for payload in payloads:
            session.put(key, payload, congestion_control=block)
        on_stop = [b"", b"\xc1", steps, codec.encode(Stop(0))[:-1], rng.randbytes(9)]
        for payload in on_stop:
            session.put(stop_key, payload, congestion_control=block)
        return f"{len(payloads)} garbage payloads on {key}, {len(on_stop)} on {stop_key}"

    return put
