"""The bench's DBC with one node's frame ids, for CAN tools that load a DBC without a mask.

``transports/piezo.dbc`` defines every frame at node 0 (frame id =
``function << 6 | node``), so a tool has to ignore the node bits
(``cantools decode --frame-id-mask 0x7C0``) to decode a bench's capture.
Vector, Kvaser, SavvyCAN and a plain ``cantools decode`` match whole ids
instead: :func:`node_dbc` gives them the same file with the node of one bench
in every id, so its capture decodes as is.  Everything but the ids (signals,
scaling, ranges, value tables, comments) is the original text, byte for byte.
"""

from __future__ import annotations

import re
from importlib import resources
from typing import Final

import cantools

from transports.canframes import MAX_NODE, NODE_MASK

__all__ = ["base_dbc", "node_dbc"]

#: Lines that name a message by its frame id: the id is the number after the keyword.
_ID_LINE: Final = re.compile(
    r"^(?P<head>(?:BO_|CM_ BO_|CM_ SG_|VAL_|BO_TX_BU_|SIG_VALTYPE_|BA_ \"[^\"]*\" (?:BO_|SG_)) )"
    r"(?P<id>\d+)(?P<tail>\b.*)$",
    re.MULTILINE,
)
#: The database's own comment (``CM_ "...";`` with no object).
_DB_COMMENT: Final = re.compile(r'^CM_ "(?:[^"\\]|\\.)*";', re.MULTILINE)


def base_dbc() -> str:
    """The text of ``transports/piezo.dbc`` (every frame at node 0)."""
    return resources.files("transports").joinpath("piezo.dbc").read_text(encoding="utf-8")


def node_dbc(node: int, bench: str | None = None) -> str:
    """The DBC of ``node`` (0..63): every frame id ``| node``, the rest unchanged.

    ``bench`` only names the bench in the file's comment.  The result is parsed
    back with cantools and checked: every message at its base id ``| node``.
    """
    if not 0 <= node <= MAX_NODE:
        raise ValueError(f"CAN node must be 0..{MAX_NODE}, not {node}")
    text = base_dbc()

    def with_node(found: re.Match[str]) -> str:
        base = int(found["id"])
        if base & NODE_MASK:
            raise ValueError(f"piezo.dbc: frame id {base:#x} is not at node 0")
        return f"{found['head']}{base | node}{found['tail']}"

    out = _ID_LINE.sub(with_node, text)
    who = f"node {node} (bench {bench})" if bench is not None else f"node {node}"
    comment = (
        f"piezoviz bench frames of {who}: frame id = function << 6 | {node} in this file, "
        "for tools that match whole ids (transports/piezo.dbc has every frame at node 0; "
        "piezoviz dbc writes this file for any node)."
    )
    out = _DB_COMMENT.sub(f'CM_ "{comment}";', out, count=1)
    _check(text, out, node)
    return out


def _check(base_text: str, text: str, node: int) -> None:
    """Refuse to hand out a file whose frames are not the base frames at ``node``."""
    base = cantools.database.load_string(base_text, database_format="dbc")
    ours = cantools.database.load_string(text, database_format="dbc")
    assert isinstance(base, cantools.database.can.Database)
    assert isinstance(ours, cantools.database.can.Database)
    want = {m.name: (m.frame_id | node, [s.name for s in m.signals]) for m in base.messages}
    got = {m.name: (m.frame_id, [s.name for s in m.signals]) for m in ours.messages}
    if got != want:
        raise AssertionError(f"node_dbc({node}): frames differ from piezo.dbc's at that node")
