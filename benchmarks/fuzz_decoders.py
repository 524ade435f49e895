"""A longer fuzzing run of every decoder of the wire: zenoh payloads and CAN frames.

``python benchmarks/fuzz_decoders.py [--seconds S] [--engine atheris|hypothesis]``

* **atheris** (coverage-guided libFuzzer, the default where it is installed): each input's
  first byte picks the decoder: the msgpack codec (:mod:`transports.codec`), the zenoh
  receiver's decode-and-key check, or a stream of CAN frames into a
  :class:`~transports.canframes.FrameDecoder` (3 bytes a frame header: id, flags and
  length, then the data).  The corpus starts from valid encodings of random messages.
* **hypothesis**: the generators of the fuzz tests (``tests/fuzz_helpers.py``) with a
  budget of seconds instead of examples.

Any exception but a decoder's own refusal stops the run with the input that raised
(atheris writes it as ``crash-*``).  At the end it prints, per decoder, the cases tried,
the cases per second and the rejects counted, beside the rate at which the same
decoder takes valid inputs (measured in the same run).
"""

from __future__ import annotations

import argparse
import os
import random
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from fuzz_helpers import (
    CAN_NODE,
    Tally,
    can_frame_lists,
    fuzz_can_frames,
    fuzz_payloads,
    random_message,
    zenoh_inputs,
)

from transports.canframes import FrameDecoder, FrameEncoder
from transports.codec import CodecError, MessageCodec
from transports.messages import STREAMS

DECODERS = ("codec payloads", "zenoh receiver payloads", "CAN frames")
SUFFIXES = ("step", "ack", "telemetry", "board")


class Harness:
    """The decoders and their tallies; :meth:`one_input` is atheris's entry point."""

    def __init__(self) -> None:
        self.codec = MessageCodec()
        self.decoder = FrameDecoder(None)
        self.tally = Tally()
        self.t0 = time.monotonic()
        self.inputs = 0
        #: (monotonic deadline, baseline): stop there and report (libFuzzer's own stop
        #: ends the process without running Python's exit hooks)
        self.stop_at: tuple[float, dict[str, float]] | None = None
        self.corpus: Path | None = None  # removed at the end

    def one_input(self, data: bytes) -> None:
        self.inputs += 1
        if self.stop_at is not None and self.inputs % 4096 == 0:
            deadline, baseline = self.stop_at
            if time.monotonic() >= deadline:
                self.report(baseline)
                sys.stdout.flush()
                if self.corpus is not None:
                    shutil.rmtree(self.corpus, ignore_errors=True)
                os._exit(0)
        if not data:
            return
        target, body = data[0] % 3, data[1:]
        if target == 0:
            fuzz_payloads(self.codec, [body], self.tally, DECODERS[0])
        elif target == 1:
            suffix = SUFFIXES[body[0] % len(SUFFIXES)] if body else "step"
            ok = self._receiver(suffix, body[1:])
            self.tally.add(DECODERS[1], 1, 0 if ok else 1)
        else:
            fuzz_can_frames(self.decoder, frames_of(body), self.tally, DECODERS[2])

    def _receiver(self, suffix: str, payload: bytes) -> bool:
        """What ZenohTransport._recv_internal does with a sample: decode, check the key."""
        try:
            msg = self.codec.decode(payload)
        except CodecError:
            return False
        return STREAMS.get(type(msg)) == suffix

    def report(self, baseline: dict[str, float]) -> None:
        elapsed = time.monotonic() - self.t0
        print(f"\nfuzzed for {elapsed:.1f} s")
        for what in DECODERS:
            cases = self.tally.cases[what]
            rate = cases / elapsed if elapsed > 0 else 0.0
            print(
                f"  {what:24s} {cases:>11,} cases  {rate:>10,.0f} cases/s  "
                f"{self.tally.rejects[what]:>11,} rejected (counted)  "
                f"[valid inputs alone: {baseline.get(what, float('nan')):,.0f}/s]"
            )


def frames_of(body: bytes) -> list[tuple[int, bytes, bool]]:
    """CAN frames from bytes: per frame 2 bytes of id, 1 of flags/length, then the data."""
    frames, i = [], 0
    while i + 3 <= len(body):
        ident = int.from_bytes(body[i : i + 2], "little")
        flags = body[i + 2]
        extended = bool(flags & 0x80)
        length = (flags & 0x0F) % 9
        data = body[i + 3 : i + 3 + length]
        frames.append(((ident << 13 | ident) & 0x1FFFFFFF if extended else ident & 0x7FF,
                       data, extended))  # fmt: skip
        i += 3 + length
    return frames


def encode_frames(frames: list[tuple[int, bytes]]) -> bytes:
    """The inverse of :func:`frames_of` for standard frames."""
    return b"".join(a.to_bytes(2, "little") + bytes([len(d)]) + bytes(d) for a, d in frames)


def seed_corpus(directory: Path, n: int, seed: int) -> None:
    """Valid encodings of ``n`` random messages, for each decoder."""
    rng, codec, encoder = random.Random(seed), MessageCodec(), FrameEncoder(CAN_NODE)
    for k in range(n):
        msg = random_message(rng)
        payload = codec.encode(msg)
        suffix = SUFFIXES.index(STREAMS[type(msg)])
        (directory / f"codec-{k}").write_bytes(b"\x00" + payload)
        (directory / f"zenoh-{k}").write_bytes(b"\x01" + bytes([suffix]) + payload)
        (directory / f"can-{k}").write_bytes(b"\x02" + encode_frames(encoder.encode(msg)))


def valid_rates(seconds: float = 0.5) -> dict[str, float]:
    """Valid inputs per second through each decoder: the baseline of the fuzzing rate."""
    rng, codec, encoder = random.Random(1), MessageCodec(), FrameEncoder(CAN_NODE)
    msgs = [random_message(rng) for _ in range(500)]
    payloads = [codec.encode(m) for m in msgs]
    frames = [f for m in msgs for f in encoder.encode(m)]

    def rate(work: Callable[[], int]) -> float:
        done, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            done += work()
        return done / (time.perf_counter() - t0)

    def decode_all() -> int:
        for p in payloads:
            codec.decode(p)
        return len(payloads)

    def feed_all() -> int:
        decoder = FrameDecoder(None)
        for a, d in frames:
            decoder.feed(a, d)
        return len(frames)

    codec_rate = rate(decode_all)
    return {DECODERS[0]: codec_rate, DECODERS[1]: codec_rate, DECODERS[2]: rate(feed_all)}


def run_atheris(seconds: float, seed: int) -> Harness:
    import atheris

    harness = Harness()
    baseline = valid_rates()
    corpus = Path(tempfile.mkdtemp(prefix="piezoviz-fuzz-"))
    seed_corpus(corpus, 200, seed)
    harness.corpus = corpus
    argv = [sys.argv[0], f"-max_total_time={round(seconds) + 30}", f"-seed={seed}",
            "-max_len=512", str(corpus)]  # fmt: skip
    atheris.instrument_all()  # coverage guidance over the decoders (and everything loaded)
    atheris.Setup(argv, harness.one_input)
    harness.t0 = time.monotonic()
    harness.stop_at = (harness.t0 + seconds, baseline)
    atheris.Fuzz()
    return harness  # not reached: atheris exits


def run_hypothesis(seconds: float) -> Harness:
    from hypothesis import HealthCheck, given, settings

    harness = Harness()
    baseline = valid_rates()
    harness.t0 = time.monotonic()
    deadline = harness.t0 + seconds
    codec = harness.codec
    tally = harness.tally
    budget = settings(
        max_examples=300,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )

    @given(inputs=zenoh_inputs())
    @budget
    def zenoh(inputs: list[tuple[str, bytes]]) -> None:
        fuzz_payloads(codec, [p for _, p in inputs], tally, DECODERS[0])
        for suffix, payload in inputs:
            tally.add(DECODERS[1], 1, 0 if harness._receiver(suffix, payload) else 1)

    @given(frames=can_frame_lists())
    @budget
    def can(frames: list[tuple[int, bytes, bool]]) -> None:
        fuzz_can_frames(FrameDecoder(None), frames, tally, DECODERS[2])

    while time.monotonic() < deadline:
        zenoh()
        can()
    harness.report(baseline)
    return harness


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="how long (default 60)")
    parser.add_argument("--engine", choices=("atheris", "hypothesis"), default=None,
                        help="default: atheris if installed, else hypothesis")  # fmt: skip
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    engine = args.engine
    if engine is None:
        try:
            import atheris  # noqa: F401
        except ImportError:
            engine = "hypothesis"
        else:
            engine = "atheris"
    print(f"fuzzing the decoders with {engine} for {args.seconds:g} s", flush=True)
    if engine == "atheris":
        run_atheris(args.seconds, args.seed)
    else:
        run_hypothesis(args.seconds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
