"""One live run logged twice: everything to a file, what its views draw to a viewer.

rerun sends every sink of a stream the same; a viewer beside ``--save`` would then be sent
the file's every record and line, in more chunks than it takes in a second.  So the file
and the viewer each get a stream (:class:`~piezoviz.viz.sinks.OpenSink`'s ``split_viewer``)
and a :class:`~piezoviz.viz.recorder.Recorder` of their own: the file's as when it records
alone, the viewer's as when it watches alone.  A :class:`RecorderTee` hands both every
message and note of the run.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from piezoviz.viz.recorder import Recorder
    from transports.messages import Message


class RecorderTee:
    """The recorders of a file (:attr:`file`) and of a viewer (:attr:`viewer`) of one run,
    given the same messages, notes and resends (a run's observer, as a recorder is)."""

    def __init__(self, file: Recorder, viewer: Recorder) -> None:
        self.file = file
        self.viewer = viewer

    def observe(self, msg: Message) -> None:
        """Take one bench message (the bench's observer callback)."""
        self.file.observe(msg)
        self.viewer.observe(msg)

    __call__ = observe

    def note(self, text: str, level: str = "INFO", *, seq: int | None = None) -> None:
        """A line of both event logs."""
        self.file.note(text, level, seq=seq)
        self.viewer.note(text, level, seq=seq)

    def count_resends(self, steps: int) -> None:
        """``steps`` more steps were sent again (the planner's resend counter)."""
        self.file.count_resends(steps)
        self.viewer.count_resends(steps)

    def record_resent(self, first: int, end: int) -> None:
        """The planner sent steps ``first`` .. ``end − 1`` again (``stream_plan``'s
        ``on_resend``)."""
        self.file.record_resent(first, end)
        self.viewer.record_resent(first, end)

    @property
    def resent(self) -> int:
        """Steps recorded as sent again (the file's count; the viewer's is the same)."""
        return self.file.resent

    def close(self) -> None:
        """Close both (the viewer's first: the file's footer last)."""
        try:
            self.viewer.close()
        finally:
            self.file.close()

    def __enter__(self) -> RecorderTee:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
