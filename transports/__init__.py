"""The bench's wire: step events over zenoh or a CAN bus (and in-process, for tests)."""

from __future__ import annotations

from transports.base import BACKENDS, Transport, TransportError, backend_class, open_transport

__all__ = ["BACKENDS", "Transport", "TransportError", "backend_class", "open_transport"]
