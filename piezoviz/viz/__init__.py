"""rerun visualisation of a bench: recording (:class:`Recorder`), layout, review.

Importing this package imports rerun (~0.6 s): commands import it inside ``run``.
"""

from __future__ import annotations

from piezoviz.viz.blueprint import default_blueprint
from piezoviz.viz.recorder import Recorder
from piezoviz.viz.review import BenchSummary, RecordingSummary, RunSummary, read_recording

__all__ = [
    "BenchSummary",
    "Recorder",
    "RecordingSummary",
    "RunSummary",
    "default_blueprint",
    "read_recording",
]
