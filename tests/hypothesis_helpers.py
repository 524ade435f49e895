"""How many examples a property test runs, under the hypothesis profile loaded.

conftest.py registers two profiles: ``full`` (the default: the README's test command
and CI) and ``quick`` (the developer's loop: ``--hypothesis-profile=quick``).  A test
that asks for its own count asks through :func:`examples`, so that the quick profile
scales it down with the tests that take hypothesis's default.
"""

from __future__ import annotations

from hypothesis import settings

#: hypothesis's own default count: the ``full`` profile's.
FULL = 100


def examples(full: int) -> int:
    """``full`` under the full profile; the same share of it under a smaller one (at least 2)."""
    scale = settings().max_examples / FULL  # a fresh settings object: the loaded profile's
    return full if scale >= 1 else max(2, round(full * scale))
