"""A counting sink: ``piezoviz`` run with every message its rerun streams send counted.

``python benchmarks/viewer_feed.py OUT.json piezoviz-args...``

Runs the ``piezoviz`` command (``python -m piezoviz piezoviz-args...``) in this process with
rerun's :class:`~rerun.RecordingStream` calls wrapped, so that what a viewer would be sent
is counted as it goes, by the second of the wall clock since the first: chunks of columns
(``send_columns``: one chunk each), rows logged (``log``: static or temporal; rerun's
batcher may merge a few of one entity), properties, and layouts (``send_blueprint``: each a
blueprint recording of its own, counted in chunks and bytes by saving it to a file and
reading it back).  Columns are counted in bytes (their arrow arrays).  At exit the counts
go to ``OUT.json``: ``seconds`` (second -> kind -> [chunks, bytes]), ``entities`` (kind and
entity -> [chunks, bytes]) and ``calls`` (each: seconds, kind, entity, chunks, bytes).

Used by ``bench_live_chunks.py --benches N`` (a monitor of ``'*'``); no viewer is needed:
what the streams are given is what every sink of theirs is sent.
"""

from __future__ import annotations

import atexit
import json
import runpy
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path
from typing import Any


def _nbytes(batches: Any) -> int:
    total = 0
    for batch in batches:
        with_arrow = getattr(batch, "as_arrow_array", None)
        if with_arrow is not None:
            total += int(with_arrow().nbytes)
    return total


def blueprint_size(blueprint: Any) -> tuple[int, int]:
    """(chunks, bytes) of ``blueprint`` as a viewer is sent it (a saved ``.rbl``)."""
    from rerun.chunk import RrdReader

    with tempfile.TemporaryDirectory(prefix="piezoviz-feed-") as tmp:
        path = Path(tmp) / "layout.rbl"
        blueprint.save("piezoviz-feed", str(path))
        reader = RrdReader(path)
        chunks = sum(1 for entry in reader.blueprints() for _ in reader.stream(store=entry))
        return chunks, path.stat().st_size


class Feed:
    """The counts of what the streams of this process send (see the module doc)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.began: float | None = None
        self.seconds: dict[int, dict[str, list[int]]] = defaultdict(
            lambda: defaultdict(lambda: [0, 0])
        )
        self.entities: dict[str, list[int]] = defaultdict(lambda: [0, 0])
        self.calls: list[tuple[float, str, str, int, int]] = []
        # In a layout's own logging (saving it, sending it): counted as the layout only.
        self._inside = threading.local()

    def count(self, kind: str, entity: str, nbytes: int, chunks: int = 1) -> None:
        if getattr(self._inside, "layout", False):
            return
        now = time.monotonic()
        with self.lock:
            self.began = now if self.began is None else self.began
            cell = self.seconds[int(now - self.began)][kind]
            cell[0] += chunks
            cell[1] += nbytes
            per = self.entities[f"{kind} {entity}"]
            per[0] += chunks
            per[1] += nbytes
            self.calls.append((round(now - self.began, 3), kind, entity, chunks, nbytes))

    def layout(self, blueprint: Any, send: Any) -> Any:
        """Count ``blueprint`` and ``send()`` it, its own logging not counted."""
        self._inside.layout = True
        try:
            chunks, nbytes = blueprint_size(blueprint)
            self._inside.layout = False
            self.count("blueprint", "(layout)", nbytes, chunks)
            self._inside.layout = True
            return send()
        finally:
            self._inside.layout = False

    def write(self, out: Path) -> None:
        with self.lock:
            data = {
                "seconds": {str(k): dict(v) for k, v in sorted(self.seconds.items())},
                "entities": dict(self.entities),
                "calls": self.calls,
            }
        out.write_text(json.dumps(data))


def install(out: Path) -> Feed:
    """Wrap :class:`rerun.RecordingStream`'s sending calls; write the counts at exit (a
    SIGTERM'd command exits through its own handler, ``sys.exit``: atexit runs)."""
    import rerun as rr

    feed = Feed()
    cls = rr.RecordingStream
    names = ("send_columns", "log", "send_blueprint", "send_property")
    original: dict[str, Any] = {name: getattr(cls, name) for name in names}
    send_columns, log = original["send_columns"], original["log"]
    send_blueprint, send_property = original["send_blueprint"], original["send_property"]

    def counted_columns(self: Any, entity_path: str, indexes: Any, columns: Any, **kw: Any) -> Any:
        feed.count("columns", entity_path, _nbytes(columns) + _nbytes(indexes))
        return send_columns(self, entity_path, indexes, columns, **kw)

    def counted_log(self: Any, entity_path: str, entity: Any, *extra: Any, **kw: Any) -> Any:
        batches: Any = getattr(entity, "as_component_batches", list)()
        feed.count("static" if kw.get("static") else "log", entity_path, _nbytes(batches))
        return log(self, entity_path, entity, *extra, **kw)

    def counted_blueprint(self: Any, blueprint: Any, **kw: Any) -> Any:
        return feed.layout(blueprint, lambda: send_blueprint(self, blueprint, **kw))

    def counted_property(self: Any, name: str, values: Any, **kw: Any) -> Any:
        feed.count("property", name, 0)
        return send_property(self, name, values, **kw)

    counted = (counted_columns, counted_log, counted_blueprint, counted_property)
    for name, wrapper in zip(names, counted, strict=True):
        setattr(cls, name, wrapper)
    atexit.register(feed.write, out)
    return feed


def main() -> None:
    """Count, then run ``python -m piezoviz`` with the remaining arguments (it exits)."""
    install(Path(sys.argv[1]))
    sys.argv = ["piezoviz", *sys.argv[2:]]
    runpy.run_module("piezoviz", run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main()
