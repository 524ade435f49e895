"""Debian's Chromium for the browser tests, driven through Playwright: where it is, the
flags it runs with (headless, no sandbox, no GPU, no background networking) and the
fixture that skips a test without it."""

from __future__ import annotations

from pathlib import Path
from typing import Final

import pytest

CHROMIUM: Final = Path("/usr/bin/chromium")
FLAGS: Final = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]


@pytest.fixture(scope="session")
def chromium() -> Path:
    """Debian's Chromium (installed by ``.ci/system-packages``, never by a test)."""
    if not CHROMIUM.exists():
        pytest.skip(f"needs {CHROMIUM}: apt-get install chromium (.ci/system-packages)")
    return CHROMIUM
