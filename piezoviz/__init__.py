"""piezoviz: the bench around the rotating mobile piezorobot planner.

The planner (:mod:`planner`) makes plans; the transports (:mod:`transports`)
carry their step events; this package holds the virtual driver board, the
rerun visualisation and the ``piezoviz`` command.
"""

from __future__ import annotations

__version__ = "0.1.0"
