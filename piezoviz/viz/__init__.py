"""rerun visualisation of a bench: recording (:class:`Recorder`), layout, review, sinks.

The names below are loaded on first use, so that importing a light module of
this package (:mod:`piezoviz.viz.sinks`, :mod:`piezoviz.viz.scene`) does not
import rerun (~0.6 s); :class:`Recorder` and the review do.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from piezoviz.viz.blueprint import default_blueprint
    from piezoviz.viz.recorder import Recorder
    from piezoviz.viz.summary import BenchSummary, RecordingSummary, RunSummary, read_recording

_HOMES = {
    "BenchSummary": "piezoviz.viz.summary",
    "Recorder": "piezoviz.viz.recorder",
    "RecordingSummary": "piezoviz.viz.summary",
    "RunSummary": "piezoviz.viz.summary",
    "default_blueprint": "piezoviz.viz.blueprint",
    "read_recording": "piezoviz.viz.summary",
}

__all__ = [
    "BenchSummary",
    "Recorder",
    "RecordingSummary",
    "RunSummary",
    "default_blueprint",
    "read_recording",
]


def __getattr__(name: str) -> object:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(home), name)
