"""Test helper: read an MCAP file with a reader that is not ours (Foxglove's TypeScript one).

``@mcap/core`` with ``@mcap/support`` (its zstd and lz4) from the npm registry, in
node: installed once into a cache directory (``PIEZOVIZ_MCAP_JS``, else
``~/.cache/piezoviz/mcap-js``); a test that needs it skips, saying why, when node,
npm or the registry cannot be had.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any, Final

import pytest

HERE: Final = Path(__file__).resolve().parent
PACKAGES: Final = ("@mcap/core@2", "@mcap/support@1")


def _cache() -> Path:
    return Path(os.environ.get("PIEZOVIZ_MCAP_JS", Path.home() / ".cache" / "piezoviz" / "mcap-js"))


def mcap_js() -> Path | str:
    """The check script beside its node modules, or why it cannot be had."""
    if shutil.which("node") is None:
        return "no node on PATH (the TypeScript MCAP reader runs in node)"
    cache = _cache()
    modules = cache / "node_modules" / "@mcap"
    cache.mkdir(parents=True, exist_ok=True)
    with (cache / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one install, whatever the number of test processes
        if not ((modules / "core").is_dir() and (modules / "support").is_dir()):
            npm = shutil.which("npm")
            if npm is None:
                return "no npm on PATH to install @mcap/core and @mcap/support"
            (cache / "package.json").write_text('{"private": true}\n')
            try:
                done = subprocess.run(
                    [npm, "install", "--no-audit", "--no-fund", "--prefix", str(cache), *PACKAGES],
                    capture_output=True,
                    text=True,
                    timeout=300,
                    check=False,
                )
            except subprocess.TimeoutExpired:
                return "npm install of @mcap/core and @mcap/support took over 300 s"
            if done.returncode != 0:
                last = (done.stderr.strip().splitlines() or ["?"])[-1]
                return f"npm install of @mcap/core and @mcap/support failed: {last}"
        script = cache / "check.mjs"  # beside node_modules: ES modules resolve from there
        shutil.copyfile(HERE / "mcap_check.mjs", script)
    return script


def read_with_mcap_js(path: Path) -> dict[str, Any]:
    """What Foxglove's reader finds in ``path`` (skips the test if it cannot be had)."""
    script = mcap_js()
    if isinstance(script, str):
        pytest.skip(script)
    done = subprocess.run(
        ["node", str(script), str(path)], capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, f"@mcap/core refused {path}: {done.stderr[-2000:]}"
    found: dict[str, Any] = json.loads(done.stdout)
    return found
