"""What to tell someone whom no board answers: start one, or why the wire hears no one."""

from __future__ import annotations

from transports.base import Transport

__all__ = ["no_board_hint"]


def no_board_hint(transport: Transport) -> str:
    """The end of a "no board answered" line: the wire's own reason when it sees one
    (:meth:`~transports.base.Transport.why_unheard`, e.g. a TLS endpoint written
    ``tcp/``), else to check that ``piezoviz board`` runs."""
    why = transport.why_unheard()
    return why if why else "is `piezoviz board` running?"
