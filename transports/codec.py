"""The msgpack form of the bench's messages (zenoh payloads, files, anything byte-based).

One :class:`MessageCodec` per endpoint: msgspec's encoder and decoder are built
once and reused, so that a message costs only its encoding.  Messages are tagged
arrays (``["steps", run, [[seq, kind, ...], ...]]``), so a step costs ~40 bytes on
the wire.  A payload that is not a
valid message is a :class:`CodecError`, which the transports count as
``rejected`` instead of raising.
"""

from __future__ import annotations

from typing import Final

import msgspec

from transports.messages import Message

#: Media type of the payloads (zenoh has no predefined msgpack encoding).
MEDIA_TYPE: Final = "application/msgpack"
#: Names the schema, so that a reader can tell which message set it holds.
SCHEMA: Final = "piezoviz.messages/1"


class CodecError(ValueError):
    """A payload that is not one of the bench's messages."""


class MessageCodec:
    """msgpack encoder/decoder of the :data:`~transports.messages.Message` union."""

    def __init__(self) -> None:
        self._encoder = msgspec.msgpack.Encoder()
        self._decoder = msgspec.msgpack.Decoder(Message)

    def encode(self, msg: Message) -> bytes:
        """The payload of ``msg``."""
        return self._encoder.encode(msg)

    def decode(self, payload: bytes | bytearray | memoryview) -> Message:
        """The message in ``payload``; :class:`CodecError` if it is not one."""
        try:
            return self._decoder.decode(payload)
        except msgspec.MsgspecError as exc:
            raise CodecError(f"not a piezoviz message: {exc}") from None
