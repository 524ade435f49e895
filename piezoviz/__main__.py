"""``python -m piezoviz`` is the ``piezoviz`` command."""

from __future__ import annotations

import sys

from piezoviz.cli import main

sys.exit(main())
