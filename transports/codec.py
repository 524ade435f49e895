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


def kind_of(payload: bytes) -> str | None:
    """The tag of the message in ``payload`` (a :class:`~transports.protocol.MessageKind`'s
    value), read from its first bytes without decoding the rest; None if it does not begin
    as a message does (a tagged array)."""
    head = payload[:1]
    if not head:
        return None
    if 0x90 <= head[0] <= 0x9F:  # fixarray
        at = 1
    elif head[0] in (0xDC, 0xDD):  # array 16, array 32
        at = 3 if head[0] == 0xDC else 5
    else:
        return None
    if len(payload) <= at or not 0xA0 <= payload[at] <= 0xBF:  # fixstr: every tag is short
        return None
    size = payload[at] & 0x1F
    tag = payload[at + 1 : at + 1 + size]
    return tag.decode("utf-8", "replace") if len(tag) == size else None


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
