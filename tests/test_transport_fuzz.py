"""Fuzzing every decoder of the wire: zenoh payloads (msgpack) and CAN frames (``piezo.dbc``).

Hypothesis generates random bytes, truncated and extended valid encodings, valid
encodings with a mutated byte or field, wrong keys, wrong ids and lengths and
out-of-range signals, tens of thousands of them.  No exception may escape a decoder,
every reject is counted, and a valid message after the garbage still decodes.  The
number of cases tried is reported in the test output (pytest's warnings summary:
``FuzzCount``); ``PIEZOVIZ_FUZZ_EXAMPLES`` sets the budget (examples per test: 1,000, or
a tenth of that under the quick hypothesis profile).
``benchmarks/fuzz_decoders.py`` runs the same generators for longer.
"""

from __future__ import annotations

import os
import warnings

import can
import pytest
from fuzz_helpers import (
    CAN_NODE,
    Frame,
    Tally,
    can_frame_lists,
    can_streams_sent,
    certainly_rejected,
    fuzz_can_frames,
    fuzz_payloads,
    messages,
    random_message,
    zenoh_inputs,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis_helpers import examples
from transport_helpers import close_enough, on_can

from transports.can import CanTransport
from transports.canframes import FrameDecoder, FrameEncoder
from transports.codec import CodecError, MessageCodec
from transports.messages import STREAMS, Ack, Message, Steps
from transports.protocol import KEY_ROOT
from transports.zenoh import ZenohTransport

EXAMPLES = int(os.environ.get("PIEZOVIZ_FUZZ_EXAMPLES", examples(1000)))
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    database=None,
)


class FuzzCount(UserWarning):
    """How many generated inputs a fuzz test fed to a decoder (shown in the warnings summary)."""


def _report(tally: Tally, what: str) -> None:
    """Put the count in the output, and fail if the budget was not spent (>= 20 a example)."""
    warnings.warn(FuzzCount(f"{what}: {tally.line(what)}"), stacklevel=2)
    budget = 20 * EXAMPLES
    assert tally.cases[what] >= budget, f"only {tally.line(what)} (budget {budget})"


# -- zenoh payloads ----------------------------------------------------------------------


@pytest.mark.slow
def test_the_msgpack_codec_decodes_or_refuses_every_payload() -> None:
    codec, tally = MessageCodec(), Tally()

    @given(inputs=zenoh_inputs())
    @FUZZ
    def fuzz(inputs: list[tuple[str, bytes]]) -> None:
        fuzz_payloads(codec, [payload for _, payload in inputs], tally, "codec payloads")

    fuzz()
    _report(tally, "codec payloads")


@pytest.mark.slow
def test_the_zenoh_receiver_counts_every_payload_it_refuses() -> None:
    """Straight into the receiving queue (what zenoh's callback does), then ``recv``."""
    codec, tally = MessageCodec(), Tally()
    with ZenohTransport("fz", "monitor") as transport:

        @given(inputs=zenoh_inputs())
        @FUZZ
        def fuzz(inputs: list[tuple[str, bytes]]) -> None:
            received, rejected = transport.received, transport.rejected
            expected_ok = 0
            for suffix, payload in inputs:
                transport._inbox.put((f"{KEY_ROOT}/fz/{suffix}", payload))
                expected_ok += _belongs(codec, suffix, payload)
            got = [transport.recv(timeout=0) for _ in inputs]
            assert sum(m is not None for m in got) == expected_ok
            assert transport.received - received == expected_ok
            assert transport.rejected - rejected == len(inputs) - expected_ok  # every reject
            tally.add("zenoh receiver payloads", len(inputs), len(inputs) - expected_ok)

        fuzz()
    _report(tally, "zenoh receiver payloads")


def _belongs(codec: MessageCodec, suffix: str, payload: bytes) -> bool:
    try:
        msg = codec.decode(payload)
    except CodecError:
        return False
    return STREAMS.get(type(msg)) == suffix


# -- CAN frames ----------------------------------------------------------------------------


@pytest.mark.slow
def test_the_can_frame_decoder_survives_garbage_and_recovers() -> None:
    tally, encoder = Tally(), FrameEncoder(CAN_NODE)

    @given(stream=can_streams_sent(), valid=messages())
    @FUZZ
    def fuzz(stream: tuple[list[Frame], list[Message]], valid: Message) -> None:
        frames, sent = stream
        decoder = FrameDecoder(None)
        decoded = fuzz_can_frames(decoder, frames, tally, "CAN decoder frames")
        # A batch comes out whole and unchanged, or not at all (never damaged, never in part).
        batches = [on_can(m) for m in sent if isinstance(m, Steps)]
        for msg in decoded:
            if isinstance(msg, Steps):
                assert any(close_enough(msg, b, tol=1e-6) for b in batches), (msg, batches)
        # After the garbage, a valid message decodes whole (the decoder keeps working).
        out = []
        for arbitration_id, data in encoder.encode(valid):
            out += decoder.feed(arbitration_id, data)
        assert len(out) == 1
        assert out[0][0] == CAN_NODE
        assert close_enough(out[0][1], on_can(valid), tol=1e-6), (out, valid)

    fuzz()
    _report(tally, "CAN decoder frames")


@pytest.mark.slow
def test_the_can_transport_counts_error_frames_and_garbage_and_keeps_working() -> None:
    tally, encoder = Tally(), FrameEncoder(CAN_NODE)
    ack = Ack(5, 77, 1.5, -2.25, 90.0)
    with (
        CanTransport("*", "monitor", channel="fuzz", monitor_reader=False) as transport,
        can.Bus(interface="virtual", channel="fuzz") as raw,
    ):

        @given(frames=can_frame_lists(), errors=st.integers(0, 5))
        @FUZZ
        def fuzz(frames: list[Frame], errors: int) -> None:
            before = transport.counts()
            for i, (arbitration_id, data, extended) in enumerate(frames):
                if i < errors:
                    raw.send(can.Message(is_error_frame=True, arbitration_id=0, dlc=0))
                raw.send(
                    can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended)
                )
            while transport.recv(timeout=0) is not None:
                pass
            transport._give_up_partials()  # what a pause on the bus does (PARTIAL_TIMEOUT)
            while transport.recv(timeout=0) is not None:
                pass
            after = transport.counts()
            assert after["error_frames"] - before["error_frames"] == min(errors, len(frames))
            rejected = after["rejected"] - before["rejected"]
            assert rejected >= sum(map(certainly_rejected, frames))  # always counted
            for arbitration_id, data in encoder.encode(ack):
                raw.send(
                    can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
                )
            assert transport.recv(timeout=1.0) == ack
            tally.add("CAN transport frames", len(frames) + min(errors, len(frames)), rejected)

        fuzz()
    _report(tally, "CAN transport frames")


@pytest.mark.slow
def test_the_generated_messages_travel_both_wires_unchanged() -> None:
    """The variants start from valid messages: both codecs carry them (on CAN's grids)."""
    codec, encoder = MessageCodec(), FrameEncoder(CAN_NODE)

    @given(msg=st.one_of(messages(), st.randoms(use_true_random=False).map(random_message)))
    @settings(max_examples=examples(300), deadline=None, database=None)
    def check(msg: Message) -> None:
        assert codec.decode(codec.encode(msg)) == msg
        decoder = FrameDecoder(CAN_NODE)
        out = [m for a, d in encoder.encode(msg) for m in decoder.feed(a, d)]
        assert len(out) == 1
        assert close_enough(out[0][1], on_can(msg), tol=1e-6), (out, msg)

    check()
